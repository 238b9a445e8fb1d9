"""The ``reprdice`` command line.

Every failure the user can fix (a bad file, an unknown task, a clashing run directory)
ends in one line on stderr and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

DEMO_STEPS = 3000


def _add_task(parser: argparse.ArgumentParser, required: bool = True) -> None:
    from reprdice import envs
    parser.add_argument("--task", required=required, choices=envs.names(), metavar="TASK",
                        help=f"task to use: {', '.join(envs.names())}")


def _add_dynamics(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dynamics", choices=("sim", "real"), default=None,
                        help="Go2 tasks: the nominal simulator (sim, default) or the shifted "
                             "'real robot' (real)")


def _env_options(args: argparse.Namespace) -> dict[str, Any]:
    """Environment options from the command line; --dynamics is for Go2 tasks only."""
    if getattr(args, "dynamics", None) is None:
        return {}
    from reprdice import envs
    if envs.get_spec(args.task).family != "go2":
        raise ValueError(f"--dynamics applies to the Go2 tasks, not {args.task}")
    return {"dynamics": args.dynamics}


class AtLeast:
    """An argparse ``type``: an integer no smaller than ``least``.

    argparse refuses a smaller value with one line naming the option, and the app's job
    forms, built from these parsers, read ``least`` to refuse it at submission (a 422).
    """

    def __init__(self, least: int) -> None:
        self.least = least
        self.__name__ = f"integer >= {least}"  # argparse's "invalid ... value" names it

    def __call__(self, text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < self.least:
            raise argparse.ArgumentTypeError(f"must be at least {self.least}, got {value}")
        return value


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line; the usage is one --help away."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


@dataclass(frozen=True)
class CommandExtension:
    """A subcommand that a package built on the library adds to ``reprdice`` (the app's
    ``serve``), so the library's CLI never imports the package that extends it."""

    name: str
    add_parser: Callable[[Any], None]
    """Adds the subcommand to the argparse subparsers object it is given."""
    run: Callable[[argparse.Namespace], None]


def build_parser(extensions: Sequence[CommandExtension] = ()) -> argparse.ArgumentParser:
    from reprdice.algos import ALGORITHMS, REPRESENTATION
    from reprdice.experts import POLICY_NAMES, QUALITIES

    parser = OneLineErrorParser(
        prog="reprdice",
        description="Offline imitation learning on pre-trained dynamics representations.")
    parser.add_argument("--threads", type=AtLeast(1), default=1,
                        help="torch CPU threads (default 1: these networks are small, and "
                             "several threads slow down badly when other processes are busy)")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    collect = commands.add_parser(
        "collect", help="generate a dataset from a shipped policy",
        description="Generate a dataset with a shipped policy, deterministically from a seed.")
    _add_task(collect)
    _add_dynamics(collect)
    collect.add_argument("--quality", required=True, choices=QUALITIES,
                         help="which policy acts: the expert (mean action; the stock "
                              "controller on Go2 tasks), the medium policy (sampled actions; "
                              "on Go2 the perturbed controller under random commands) or "
                              "uniform random actions")
    collect.add_argument("--episodes", type=AtLeast(1), default=None,
                         help="episodes to record (default: 40 expert, 160 medium, 40 random; "
                              "Go2: 17, 180, 20 episodes of up to 20 s)")
    collect.add_argument("--seed", type=AtLeast(0), default=0,
                         help="episode i starts from reset(seed=SEED+i); also seeds action noise")
    collect.add_argument("--actions", choices=("mean", "sampled"), default=None,
                         help="MuJoCo expert and medium policies: record the actor's mean "
                              "action or a sample of its Gaussian (default: mean for expert, "
                              "sampled for medium)")
    collect.add_argument("--out", type=Path, default=None,
                         help="output .npz (default: runs/datasets/TASK/QUALITY[_DYNAMICS]_Nep_seedS.npz)")

    imp = commands.add_parser(
        "import", help="convert a ValueDICE, D4RL or Minari dataset into reprdice's format",
        description="Convert a dataset in another format into reprdice's .npz format.")
    imp.add_argument("--format", required=True, choices=("valuedice", "d4rl", "minari"),
                     help="valuedice: npz with states, actions, next_states, dones; d4rl: "
                          "HDF5 with observations, actions, rewards, terminals, timeouts; "
                          "minari: a Minari dataset directory")
    imp.add_argument("src", type=Path, help="file or directory to read")
    _add_task(imp)
    imp.add_argument("--out", type=Path, required=True, help="output .npz")

    train = commands.add_parser(
        "train", help="train an imitation policy",
        description="Train an imitation policy; writes config.json, metrics.jsonl, "
                    "checkpoint.pt, policy.pt and summary.json into --out. Started again "
                    "on an unfinished run directory, it resumes from the checkpoint.")
    train.add_argument("--algo", required=True, choices=sorted(ALGORITHMS),
                       help="; ".join(f"{k}: {v.summary}" for k, v in ALGORITHMS.items()))
    _add_task(train)
    _add_dynamics(train)
    _add_run_options(train, steps=100_000, out="run directory",
                     config="the algorithm's config, e.g. --set lr=3e-4 (the fields: "
                            "reprdice algos ALGO)")
    train.add_argument("--aux-dataset", action="append", default=[], dest="aux_datasets",
                       help="auxiliary dataset .npz; repeat for several")
    train.add_argument("--representation", default=None,
                       help="pretrained representation directory to reuse")
    train.add_argument("--eval-every", type=AtLeast(0), default=10_000,
                       help="updates between evaluations, 0 for the end only (default 10000)")
    train.add_argument("--eval-episodes", type=AtLeast(1), default=20,
                       help="episodes per evaluation (default 20, the paper's protocol)")
    train.add_argument("--checkpoint-every", type=AtLeast(1), default=10_000,
                       help="updates between checkpoints, a multiple of --log-every (default 10000)")

    pre = commands.add_parser(
        "pretrain", help="pre-train a dynamics representation (phi, mu) artifact",
        description="Pre-train phi(s,a), mu(s') on the expert data plus any auxiliary data "
                    "and write a representation artifact (weights, normaliser, config, data "
                    "provenance, diagnostics) into --out, reusable by "
                    "'reprdice train --algo reprdice --representation DIR'.")
    _add_task(pre)
    pre.add_argument("--dataset", action="append", default=[], dest="datasets",
                     help="auxiliary dataset .npz (same dynamics, any policy); repeat for several")
    # --steps 0 writes the untrained phi, mu: the control of an ablation.
    _add_run_options(pre, steps=50_000, out="artifact directory",
                     config="the representation config, e.g. --set feature_dim=256 (the "
                            "fields: reprdice algos representation)",
                     least_steps=0)
    pre.add_argument("--eval-every", type=AtLeast(0), default=5000,
                     help="updates between held-out diagnostics (default 5000)")
    pre.add_argument("--checkpoint-every", type=AtLeast(1), default=10_000,
                     help="updates between checkpoints, a multiple of --log-every; an "
                          "interrupted pre-training resumes from its last one when run again "
                          "with the same --out (default 10000)")

    ev = commands.add_parser(
        "eval", help="evaluate a policy by the paper's protocol",
        description="Evaluate a policy: 20 episodes from random initial states, mean "
                    "action; prints raw and normalised return.")
    _add_task(ev)
    _add_dynamics(ev)
    source = ev.add_mutually_exclusive_group(required=True)
    source.add_argument("--policy", help=f"a shipped policy ({', '.join(POLICY_NAMES)}; stock "
                                         "is the Go2 controller), a run directory or a "
                                         "policy .pt file")
    ev.add_argument("--episodes", type=AtLeast(1), default=20, help="episodes (default 20)")
    ev.add_argument("--seed", type=AtLeast(0), default=0, help="evaluation seed (default 0)")
    ev.add_argument("--json", action="store_true", help="print JSON")
    ev.add_argument("--record", type=Path, default=None, metavar="DIR",
                    help="also record the first evaluation episode for playback (qpos per "
                         "step; foot contacts on Go2) as DIR/episode_0.npz")

    algos = commands.add_parser(
        "algos", help="list the algorithms and the config fields --set takes",
        description="Without NAME: the algorithms. With NAME: the fields of its config, "
                    "each with its default and what it does; 'reprdice train --algo NAME "
                    "--set FIELD=VALUE' changes one ('representation': the fields of "
                    "'reprdice pretrain --set').")
    algos.add_argument("name", nargs="?", default=None, metavar="NAME",
                       choices=[*ALGORITHMS, REPRESENTATION],
                       help=f"{', '.join(ALGORITHMS)} or {REPRESENTATION}")
    algos.add_argument("--json", action="store_true", help="print JSON")

    experts = commands.add_parser("experts", help="show the shipped experts' manifest",
                                  description="Expert, medium and random returns of every task.")
    experts.add_argument("--json", action="store_true", help="print the manifest as JSON")

    info = commands.add_parser("info", help="describe a dataset file",
                               description="Print a dataset's metadata and statistics.")
    info.add_argument("path", type=Path, help="dataset .npz")
    info.add_argument("--json", action="store_true", help="print JSON")

    demo = commands.add_parser(
        "demo", help="short end-to-end demo: BC on one Hopper demonstration",
        description="Generates the expert data if needed, trains BC on one expert "
                    "trajectory and prints its normalised score.")
    _add_task(demo, required=False)
    demo.add_argument("--steps", type=AtLeast(1), default=DEMO_STEPS, help=f"updates (default {DEMO_STEPS})")
    demo.add_argument("--out", default=None, help="run directory (default runs/demo-TASK-<time>)")

    for extension in extensions:
        extension.add_parser(commands)
    return parser


def _add_run_options(parser: argparse.ArgumentParser, steps: int, out: str, config: str,
                     least_steps: int = 1) -> None:
    """Options every training command shares (train, pretrain)."""
    parser.add_argument("--expert-episodes", type=AtLeast(1), default=1,
                        help="expert trajectories, the first ones of the expert dataset (default 1)")
    parser.add_argument("--expert-dataset", default=None,
                        help="expert dataset .npz (default: the shipped expert data of TASK)")
    parser.add_argument("--steps", type=AtLeast(least_steps), default=steps,
                        help=f"gradient updates (default {steps})")
    parser.add_argument("--seed", type=AtLeast(0), default=0, help="seed of everything random (default 0)")
    parser.add_argument("--out", required=True, help=out)
    parser.add_argument("--log-every", type=AtLeast(1), default=1000,
                        help="updates between metric records (default 1000)")
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"),
                        help="auto picks CUDA when present (default auto)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help=f"override a field of {config}")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_sets(items: list[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` strings (``--set``) as a dict of config overrides."""
    values = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects FIELD=VALUE, got {item!r}")
        values[key.strip()] = value.strip()
    return values


def cmd_collect(args: argparse.Namespace) -> None:
    from reprdice.data import save_dataset
    from reprdice.experts.collect import collect, default_dataset_path, default_episodes

    env_options = _env_options(args)
    episodes = default_episodes(args.task, args.quality) if args.episodes is None else args.episodes
    out = args.out or default_dataset_path(args.task, args.quality, episodes, args.seed,
                                           env_options.get("dynamics"), args.actions)
    dataset = collect(args.task, args.quality, episodes, args.seed, progress=True,
                      env_options=env_options, actions=args.actions)
    save_dataset(dataset, out)
    returns = dataset.episode_returns
    print(f"wrote {out}: {dataset.num_episodes} episodes, {dataset.num_transitions} steps, "
          f"return {returns.mean():.1f} +- {returns.std():.1f}")


def cmd_import(args: argparse.Namespace) -> None:
    from reprdice.data import save_dataset
    from reprdice.data.importers import import_dataset

    dataset = import_dataset(args.format, args.src, args.task)
    save_dataset(dataset, args.out)
    print(f"wrote {args.out}: {dataset.num_episodes} episodes, {dataset.num_transitions} steps "
          f"from {args.format} {args.src}")


def _run_training(config, quiet: bool = False) -> dict[str, Any]:
    from reprdice.training import train
    return train(config, progress=not quiet)


def cmd_train(args: argparse.Namespace) -> None:
    from reprdice.training import RunConfig

    config = RunConfig(
        algo=args.algo, task=args.task, out=args.out, expert_episodes=args.expert_episodes,
        steps=args.steps, seed=args.seed, expert_dataset=args.expert_dataset,
        aux_datasets=tuple(args.aux_datasets), representation=args.representation,
        eval_every=args.eval_every, eval_episodes=args.eval_episodes, log_every=args.log_every,
        checkpoint_every=args.checkpoint_every, device=args.device,
        algo_config=parse_sets(args.set), env_options=_env_options(args))
    summary = _run_training(config, quiet=args.quiet)
    score = summary["normalized_score"]
    print(f"{args.algo} on {args.task}: return {summary['return_mean']:.1f} +- "
          f"{summary['return_std']:.1f}" + (f", normalised score {score:.1f}" if score is not None else "")
          + f"  ({summary['wall_time_s']:.0f} s; {args.out}/summary.json)")


def cmd_pretrain(args: argparse.Namespace) -> None:
    from reprdice.algos.base import config_from_dict, load_imitation_data
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.algos.representation_artifact import META_FILE
    from reprdice.evaluation.ranking import action_ranking_text
    from reprdice.training import RunError
    from reprdice.training.loop import resolve_device
    from reprdice.training.pretraining import pretrain, pretraining_output

    out = Path(args.out)
    if (out / META_FILE).exists():
        raise RunError(f"{out} already holds a representation; choose another --out or delete it")
    if args.checkpoint_every % args.log_every:
        raise ValueError(f"--checkpoint-every ({args.checkpoint_every}) must be a multiple of "
                         f"--log-every ({args.log_every})")
    config = config_from_dict(RepresentationConfig, {**parse_sets(args.set), "steps": args.steps})
    data = load_imitation_data(args.task, args.expert_episodes, args.expert_dataset,
                               tuple(args.datasets), progress=not args.quiet)
    out.mkdir(parents=True, exist_ok=True)
    with pretraining_output(out, config.steps, "pre-training", not args.quiet) as (sink, on_step):
        representation = pretrain(data, config, seed=args.seed, device=resolve_device(args.device),
                                  sink=sink, out=out, log_every=args.log_every,
                                  eval_every=args.eval_every,
                                  checkpoint_every=args.checkpoint_every, on_step=on_step)
    diagnostics = representation.diagnostics
    print(f"wrote {out}: k={representation.feature_dim}, {data.provenance['expert_transitions']} "
          f"expert + {data.provenance['aux_transitions']} auxiliary transitions"
          + (f", ranking accuracy {diagnostics['repr/ranking_accuracy']:.3f}"
             if "repr/ranking_accuracy" in diagnostics else "")
          + action_ranking_text(diagnostics))


def load_any_policy(task: str, source: str):
    """A shipped policy name, a run directory (its policy.pt) or a policy file; a ValueError
    when a trained policy's sizes do not fit ``task``."""
    from reprdice import envs
    from reprdice.experts import POLICY_NAMES, load_policy
    from reprdice.policies import ActorPolicy

    if source in POLICY_NAMES:
        return load_policy(task, source)
    path = Path(source)
    if path.is_dir():
        path = path / "policy.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{source}: not a shipped policy name ({', '.join(POLICY_NAMES)}), "
                                f"run directory with policy.pt, or policy file")
    policy = ActorPolicy.load(path)
    spec = envs.get_spec(task)
    if (policy.obs_dim, policy.act_dim) != (spec.obs_dim, spec.act_dim):
        # e.g. a go2-trot policy from before that task's observation gained its gait clock
        raise ValueError(f"{source}: the policy reads {policy.obs_dim} observation features "
                         f"and writes {policy.act_dim} actions, but task {task} has "
                         f"{spec.obs_dim} and {spec.act_dim}")
    return policy


def cmd_eval(args: argparse.Namespace) -> None:
    from reprdice.evaluation.protocol import evaluate

    env_options = _env_options(args)
    policy = load_any_policy(args.task, args.policy)
    result = evaluate(policy, args.task, args.episodes, seed=args.seed,
                      deterministic=args.policy != "random", env_options=env_options)
    if args.record is not None:
        from reprdice.evaluation.protocol import EVAL_SEED_OFFSET
        from reprdice.evaluation.recording import record_rollout
        record_rollout(policy, args.task, seed=EVAL_SEED_OFFSET + args.seed,
                       deterministic=args.policy != "random",
                       env_options=env_options).save(args.record / "episode_0.npz")
    if args.json:
        print(json.dumps({"policy": args.policy, **env_options, **result.as_dict()}, indent=2))
        return
    score = result.normalized_score
    print(f"{args.task} {args.policy}: return {result.return_mean:.1f} +- {result.return_std:.1f} "
          f"over {result.episodes} episodes" + (f", normalised score {score:.1f}" if score is not None else ""))
    metrics = result.metrics or {}
    width = max(map(len, metrics), default=0)
    for name, value in metrics.items():
        print(f"  {name:{width}s} {value['mean']:8.3f} +- {value['std']:.3f}")


def cmd_algos(args: argparse.Namespace) -> None:
    import textwrap

    from reprdice.algos import catalogue as algorithm_catalogue

    catalogue = algorithm_catalogue(args.name)
    if args.json:
        print(json.dumps(catalogue[0] if args.name else catalogue, indent=2))
        return
    if args.name is None:
        width = max(len(e["name"]) for e in catalogue)
        for entry in catalogue:
            print(f"{entry['name']:{width}s}  {entry['summary']} ({len(entry['fields'])} fields)")
        print("\nthe fields of one, with defaults: reprdice algos NAME")
        return
    entry = catalogue[0]
    print(f"{entry['name']}: {entry['summary']}")
    print(f"change a field with {entry['command']} --set FIELD=VALUE; defaults shown\n")
    for field in entry["fields"]:
        default = field["default"]
        shown = ",".join(map(str, default)) if isinstance(default, list) else default
        kind = field["type"] + (": " + " | ".join(field["choices"]) if field["choices"] else "")
        print(f"{field['name']} = {shown}  ({kind})")
        for paragraph in (field["doc"] or "(undocumented)").split("\n\n"):
            print(textwrap.fill(" ".join(paragraph.split()), width=88, initial_indent="    ",
                                subsequent_indent="    "))


def cmd_experts(args: argparse.Namespace) -> None:
    from reprdice.evaluation.reference_returns import manifest

    data = manifest()
    if args.json:
        print(json.dumps(data, indent=2, sort_keys=True))
        return
    if not data:
        print("no experts shipped")
        return
    print(f"{'task':12s} {'expert':>18s} {'medium':>18s} {'random':>18s}")
    for task, entry in sorted(data.items()):
        cells = [f"{entry[q]['mean']:9.1f} +- {entry[q]['std']:5.1f}" if q in entry else "-"
                 for q in ("expert", "medium", "random")]
        print(f"{task:12s} " + " ".join(f"{c:>18s}" for c in cells))


def cmd_info(args: argparse.Namespace) -> None:
    from reprdice.data import load_dataset

    dataset = load_dataset(args.path)
    returns = dataset.episode_returns
    info = {
        "path": str(args.path), "episodes": dataset.num_episodes,
        "transitions": dataset.num_transitions, "obs_dim": dataset.obs_dim,
        "act_dim": dataset.act_dim, "terminated_episodes": int(dataset.terminated.sum()),
        "truncated_episodes": int(dataset.truncated.sum()),
        "return_mean": float(returns.mean()), "return_std": float(returns.std()),
        "metadata": {k: v for k, v in dataset.metadata.items() if k != "episode_returns"},
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return
    for key, value in info.items():
        if key != "metadata":
            print(f"{key:20s} {value}")
    for key, value in info["metadata"].items():
        print(f"{'meta.' + key:20s} {value}")


def cmd_demo(args: argparse.Namespace) -> None:
    import time

    from reprdice.paths import runs_dir
    from reprdice.training import RunConfig

    task = args.task or "hopper"
    out = args.out or str(runs_dir() / f"demo-{task}-{time.strftime('%Y%m%d-%H%M%S')}")
    print(f"reprdice demo: behaviour cloning on 1 expert trajectory of {task}, "
          f"{args.steps} updates -> {out}")
    config = RunConfig(algo="bc", task=task, out=out, expert_episodes=1, steps=args.steps,
                       seed=0, eval_every=0, log_every=min(500, args.steps),
                       checkpoint_every=max(min(500, args.steps), 500 * (args.steps // 500)) or 500)
    summary = _run_training(config)
    print(f"normalised score {summary['normalized_score']:.1f} "
          f"(return {summary['return_mean']:.1f} +- {summary['return_std']:.1f}; "
          f"100 = the shipped expert, 0 = uniform random)")


COMMANDS = {"collect": cmd_collect, "import": cmd_import, "pretrain": cmd_pretrain,
            "train": cmd_train, "eval": cmd_eval, "algos": cmd_algos, "experts": cmd_experts,
            "info": cmd_info, "demo": cmd_demo}


def main(argv: list[str] | None = None, extensions: Sequence[CommandExtension] = ()) -> int:
    parser = build_parser(extensions)
    commands = {**COMMANDS, **{e.name: e.run for e in extensions}}
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help (0) or a usage error (2), already printed
        return 0 if stop.code is None else stop.code if isinstance(stop.code, int) else 2
    from reprdice.data import DatasetError
    from reprdice.training import RunError

    import torch

    try:
        torch.set_num_threads(args.threads)
        commands[args.command](args)
    except (DatasetError, RunError, ValueError, FileNotFoundError) as error:
        print(f"reprdice {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"reprdice {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (reprdice algos --json | head): no traceback, and none from
        # the interpreter flushing stdout at exit either.
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The ``reprdice`` command line.

The options of ``collect``, ``pretrain``, ``train`` and ``eval`` are derived from their
declarations in :mod:`reprdice.training.options` (each field's type, default, bounds,
choices and help), the same ones the dashboard's job forms come from. Every failure the
user can fix (a bad value, a bad file, an unknown task, a clashing run directory) ends in
one line on stderr and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

DEMO_STEPS = 3000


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


def _count(text: str) -> int:
    """An argparse ``type``: a positive integer (the CLI's own flags, not job options)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _value_type(spec: Any) -> Callable[[str], Any]:
    """An argparse ``type`` that converts and checks one value as the option declares, so
    argparse refuses a bad one in one line naming the flag."""
    from reprdice.config import OptionError, check_value, convert

    def parse(text: str) -> Any:
        try:
            value = convert(spec, text)
            check_value(spec, value)
        except OptionError as error:
            raise argparse.ArgumentTypeError(error.message) from None
        return value

    parse.__name__ = spec.type  # argparse's "invalid ... value" names it
    return parse


def _help(spec: Any) -> str:
    text = " ".join(spec.doc.split())
    if spec.required or spec.default in (None, [], {}):
        return text
    default = ",".join(map(str, spec.default)) if isinstance(spec.default, list) else spec.default
    return f"{text} (default {default})"


def add_options(parser: argparse.ArgumentParser, cls: type,
                aliases: dict[str, tuple[str, ...]] | None = None,
                all_optional: bool = False) -> None:
    """Add one flag per option of the options dataclass ``cls`` (``steps`` -> ``--steps``,
    or the option's declared ``flag``). Defaults stay the dataclass's: a flag not given is
    not set, so :func:`options_from_args` leaves the default to the declaration.
    ``all_optional``: no flag is required (a sweep's axes may give the value)."""
    from reprdice.config import describe

    for spec in describe(cls):
        if spec.constraint.server_set:
            continue
        flags = ["--" + (spec.constraint.flag or spec.name.replace("_", "-")),
                 *(aliases or {}).get(spec.name, ())]
        kwargs: dict[str, Any] = {"dest": spec.name, "help": _help(spec),
                                  "default": argparse.SUPPRESS}
        origin = typing.get_origin(spec.annotation)
        if origin is dict:
            kwargs.update(action="append", metavar="FIELD=VALUE")
        elif origin is tuple:
            kwargs.update(action="append", metavar=spec.name.rstrip("s").upper())
        elif spec.annotation is bool:
            kwargs.update(action=argparse.BooleanOptionalAction)
        else:
            kwargs.update(type=_value_type(spec), required=spec.required and not all_optional)
            if spec.choices is not None:
                kwargs["choices"] = spec.choices
                if len(spec.choices) > 4:
                    kwargs["metavar"] = spec.name.upper()
                    kwargs["help"] += f": {', '.join(map(str, spec.choices))}"
        parser.add_argument(*flags, **kwargs)


def values_from_args(cls: type, args: argparse.Namespace) -> dict[str, Any]:
    """The options of ``cls`` the flags :func:`add_options` added give, as a dict (those
    not given are left out)."""
    from reprdice.config import convert, describe, parse_assignments

    values = {}
    for spec in describe(cls):
        if not hasattr(args, spec.name):
            continue
        value = getattr(args, spec.name)
        origin = typing.get_origin(spec.annotation)
        if origin is dict:
            value = parse_assignments(value, "--" + (spec.constraint.flag or spec.name))
        elif origin is tuple:
            value = convert(spec, list(value))
        values[spec.name] = value
    return values


def _flag_error(cls: type, error: Any, flags: dict[str, str] | None = None) -> ValueError:
    """An OptionError named as the user typed it: checkpoint_every -> --checkpoint-every,
    algo_config.lr -> --set lr."""
    from reprdice.config import describe

    head, _, rest = error.field.partition(".")
    spec = next((s for s in describe(cls) if s.name == head), None)
    name = (flags or {}).get(head) or (spec.constraint.flag if spec else None)
    flag = "--" + (name or head.replace("_", "-"))
    return ValueError(f"{flag}{' ' + rest if rest else ''}: {error.message}")


def options_from_args(cls: type, args: argparse.Namespace,
                      flags: dict[str, str] | None = None) -> Any:
    """The options dataclass ``cls`` from the flags :func:`add_options` added: those given,
    the declaration's defaults for the rest. A refused value is a ValueError naming its
    flag (``flags`` maps an option to the flag this command calls it by)."""
    from reprdice.config import OptionError, from_dict

    try:
        return from_dict(cls, values_from_args(cls, args))
    except OptionError as error:
        raise _flag_error(cls, error, flags) from None


def build_parser(extensions: Sequence[CommandExtension] = ()) -> argparse.ArgumentParser:
    from reprdice import envs
    from reprdice.algos import ALGORITHMS, REPRESENTATION
    from reprdice.training.options import (CollectOptions, EvaluateOptions, ImitateOptions,
                                           PretrainOptions)

    parser = OneLineErrorParser(
        prog="reprdice",
        description="Offline imitation learning on pre-trained dynamics representations.")
    parser.add_argument("--threads", type=_count, default=1, metavar="N",
                        help="torch CPU threads (default 1: these networks are small, and "
                             "several threads slow down badly when other processes are busy)")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, options: type | None, help: str, description: str | None = None,
                **kwargs: Any) -> argparse.ArgumentParser:
        # The options' docstring, less its "``reprdice NAME``: " lead.
        description = description or (" ".join((options.__doc__ or "").split())
                                       .split("``: ", 1)[-1] if options else help)
        sub = commands.add_parser(name, help=help, description=description)
        if options is not None:
            add_options(sub, options, **kwargs)
        return sub

    collect = command("collect", CollectOptions, "generate a dataset from a shipped policy")
    collect.add_argument("--out", type=Path, default=None,
                         help="output .npz (default: runs/datasets/TASK/QUALITY[_DYNAMICS]_Nep_seedS.npz)")

    imp = command("import", None, "convert a ValueDICE, D4RL or Minari dataset into reprdice's format")
    imp.add_argument("--format", required=True, choices=("valuedice", "d4rl", "minari"),
                     help="valuedice: npz with states, actions, next_states, dones; d4rl: "
                          "HDF5 with observations, actions, rewards, terminals, timeouts; "
                          "minari: a Minari dataset directory")
    imp.add_argument("src", type=Path, help="file or directory to read")
    imp.add_argument("--task", required=True, choices=envs.names(), metavar="TASK",
                     help=f"task the data was recorded on: {', '.join(envs.names())}")
    imp.add_argument("--out", type=Path, required=True, help="output .npz")

    train = command("train", ImitateOptions, "train an imitation policy")
    train.add_argument("--out", required=True,
                       help="run directory: config.json, metrics.jsonl, checkpoint.pt, "
                            "policy.pt and summary.json; started again on an unfinished run "
                            "directory, the run resumes from its checkpoint")
    train.add_argument("--quiet", action="store_true", help="no progress bar")

    # In `reprdice pretrain`, --set is the representation's (the only config it has).
    pre = command("pretrain", PretrainOptions,
                  "pre-train a dynamics representation (phi, mu) artifact",
                  aliases={"representation_config": ("--set",)})
    pre.add_argument("--out", required=True,
                     help="artifact directory (weights, normaliser, config, data provenance, "
                          "diagnostics), reusable by 'reprdice train --algo reprdice "
                          "--representation DIR'")
    pre.add_argument("--quiet", action="store_true", help="no progress bar")

    sweep = command(
        "sweep", ImitateOptions, "train an imitation policy for every combination of values",
        description="Train an imitation policy for every combination of the axes' values "
                    "(the cells), one after the other, and print the table of their scores "
                    "(end and late normalised score, mean +- std over the seeds). Every "
                    "option of 'reprdice train' sets what the cells share.",
        all_optional=True)
    sweep.add_argument("--axis", nargs="+", action="append", required=True,
                       metavar="FIELD VALUE",
                       help="a field and the values it takes, e.g. --axis seed 0 1 2 --axis "
                            "algo_config.lr 1e-4 3e-4 (a nested field with a dot; a tuple "
                            "value as 64,64); repeat for more axes")
    sweep.add_argument("--out", required=True,
                       help="sweep directory: sweep.json and a run directory per cell; run "
                            "again, it skips the finished cells and resumes an interrupted one")
    sweep.add_argument("--quiet", action="store_true", help="no progress bars")

    ev = command("eval", EvaluateOptions, "evaluate a policy by the paper's protocol")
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
    demo.add_argument("--task", default="hopper", choices=envs.names(), metavar="TASK",
                      help="task (default hopper)")
    demo.add_argument("--steps", type=_count, default=DEMO_STEPS, metavar="N",
                      help=f"updates (default {DEMO_STEPS})")
    demo.add_argument("--out", default=None, help="run directory (default runs/demo-TASK-<time>)")

    for extension in extensions:
        extension.add_parser(commands)
    return parser


def cmd_collect(args: argparse.Namespace) -> None:
    from reprdice.training.jobs import collect_dataset
    from reprdice.training.options import CollectOptions

    dataset, out = collect_dataset(options_from_args(CollectOptions, args), args.out,
                                   progress=True)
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


def _train(options: Any, out: str, quiet: bool = False) -> dict[str, Any]:
    from reprdice.training import train
    return train(options, out, progress=not quiet)


def cmd_train(args: argparse.Namespace) -> None:
    from reprdice.training.options import ImitateOptions

    options = options_from_args(ImitateOptions, args)
    summary = _train(options, args.out, quiet=args.quiet)
    score = summary["normalized_score"]
    print(f"{options.algo} on {options.task}: return {summary['return_mean']:.1f} +- "
          f"{summary['return_std']:.1f}" + (f", normalised score {score:.1f}" if score is not None else "")
          + f"  ({summary['wall_time_s']:.0f} s; {args.out}/summary.json)")


def cmd_pretrain(args: argparse.Namespace) -> None:
    from reprdice.evaluation.ranking import action_ranking_text
    from reprdice.training.jobs import pretrain_representation
    from reprdice.training.options import PretrainOptions

    options = options_from_args(PretrainOptions, args, flags={"representation_config": "set"})
    representation = pretrain_representation(options, args.out, progress=not args.quiet)
    diagnostics, provenance = representation.diagnostics, representation.provenance
    print(f"wrote {args.out}: k={representation.feature_dim}, "
          f"{provenance.get('expert_transitions')} expert + "
          f"{provenance.get('aux_transitions')} auxiliary transitions"
          + (f", ranking accuracy {diagnostics['repr/ranking_accuracy']:.3f}"
             if "repr/ranking_accuracy" in diagnostics else "")
          + action_ranking_text(diagnostics))


def cmd_sweep(args: argparse.Namespace) -> None:
    from reprdice.config import OptionError, convert, describe
    from reprdice.training.options import ImitateOptions
    from reprdice.training.sweeps import expand, format_table, run_sweep

    specs = {spec.name: spec for spec in describe(ImitateOptions)}
    axes: dict[str, list[Any]] = {}
    for field, *values in args.axis:
        if not values:
            raise ValueError(f"--axis {field}: give the values it takes after the field")
        spec = specs.get(field)
        # A top-level field's values are converted as its flag would; a nested one's by
        # the nested config when the cell is built.
        axes[field] = [convert(spec, value) for value in values] if spec else values
    try:
        cells = expand(ImitateOptions, values_from_args(ImitateOptions, args), axes)
    except OptionError as error:
        where, _, field = error.field.partition(".")
        if where == "base":
            raise _flag_error(ImitateOptions, OptionError(field, error.message)) from None
        raise ValueError(f"--axis {field}: {error.message}" if field else str(error)) from None
    print(f"reprdice sweep: {len(cells)} cells -> {args.out}")
    rows = run_sweep(cells, args.out, progress=not args.quiet)
    print(format_table(rows))


def cmd_eval(args: argparse.Namespace) -> None:
    from reprdice.training.jobs import evaluate_policy, summary_of
    from reprdice.training.options import EvaluateOptions

    options = options_from_args(EvaluateOptions, args)
    policy, result = evaluate_policy(options)
    if args.record is not None:
        from reprdice.evaluation.protocol import EVAL_SEED_OFFSET
        from reprdice.evaluation.recording import record_rollout
        record_rollout(policy, options.task, seed=EVAL_SEED_OFFSET + options.seed,
                       deterministic=options.policy != "random",
                       env_options=options.env_options).save(args.record / "episode_0.npz")
    if args.json:
        print(json.dumps(summary_of(result, options), indent=2))
        return
    score = result.normalized_score
    print(f"{options.task} {options.policy}: return {result.return_mean:.1f} +- "
          f"{result.return_std:.1f} over {result.episodes} episodes"
          + (f", normalised score {score:.1f}" if score is not None else ""))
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
    from reprdice.training.options import ImitateOptions

    out = args.out or str(runs_dir() / f"demo-{args.task}-{time.strftime('%Y%m%d-%H%M%S')}")
    print(f"reprdice demo: behaviour cloning on 1 expert trajectory of {args.task}, "
          f"{args.steps} updates -> {out}")
    log_every = min(500, args.steps)
    options = ImitateOptions(algo="bc", task=args.task, expert_episodes=1, steps=args.steps,
                             seed=0, eval_every=0, log_every=log_every,
                             checkpoint_every=max(log_every, 500 * (args.steps // 500)))
    summary = _train(options, out)
    print(f"normalised score {summary['normalized_score']:.1f} "
          f"(return {summary['return_mean']:.1f} +- {summary['return_std']:.1f}; "
          f"100 = the shipped expert, 0 = uniform random)")


COMMANDS = {"sweep": cmd_sweep, "collect": cmd_collect, "import": cmd_import, "pretrain": cmd_pretrain,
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

"""Go2 reproduction benchmark (paper Sec. 6.3, table "Gait behaviour comparison").

One command::

    python benchmarks/go2.py                       # the full setting
    python benchmarks/go2.py --quick               # a tiny budget, to check it runs

On the "real robot" dynamics, for each task (trot, walk, turn) and seed:

- **Stock**: the stock controller itself (the target);
- **ReprValueDICE** (``reprdice``): imitation on the "real" expert data, with the simulator's
  non-expert data as auxiliary data for the dynamics representation (or a pre-trained
  representation given with ``--representation``);
- **ValueDICE** (``valuedice``) and **BC** (``bc``): the "real" expert data only.

Both DICE learners run with this benchmark's ``DICE_SETTING`` (three dual steps, the
telescoped initial term, a Q slope of 0.1) unless ``--reference-dice`` is given; the
representation ReprValueDICE pre-trains inline has this benchmark's
``REPRESENTATION_SETTING`` (negatives from all states, 20k updates), changed field by field
with ``--set-representation FIELD=VALUE``.

Algorithms are taken from ``reprdice.algos.ALGORITHMS`` by name; one not registered is
skipped with a message. Data: 17 expert episodes of 20 s per task on "real" (1020 s over the
three tasks) and 180 non-expert episodes per task on the nominal simulator (the perturbed
controller under random commands), generated deterministically on first use and cached in
``runs/datasets``. Every policy is evaluated on ``--episodes`` episodes per seed with the
deterministic action; metrics are mean and std over all episodes of all seeds, per task and
averaged over the three tasks as the paper's table is, with a second table of how much each
gait signal varies within an episode. The target checks measure each gait gap against both
the stock controller's std between episodes and its spread within one.

``--table-from DIR ...`` runs nothing and prints the table and checks of earlier folders'
episodes together: seeds of one method from several calls, or each method from its own
folder (a method's seeds must share a setting).

Writes into ``--out`` (default ``runs/benchmarks/go2``): ``results.json`` (every episode's
metrics, run times, the command line), ``table.md`` (the printed table) and one SVG bar
chart per metric in ``plots/``, plus a playback rollout of each method (``rollouts/``).

Calls into one ``--out`` accumulate. A finished run in ``runs/`` is reused; one made with
other settings (updates, data, ``--reprdice-set``, ``--valuedice-set``,
``--set-representation``) stops the call before anything runs. The episodes of earlier
calls are merged seed by seed with this call's, which re-evaluates only the methods, tasks
and seeds it is given, so ``--seeds 3 4`` adds two seeds to a table of seeds 0-2. Results of
another setting (``--steps``, ``--episodes``, data sizes, the overrides) are refused: use
another ``--out``.

``--steps``, ``--episodes``, ``--expert-episodes``, ``--aux-episodes`` and
``--max-episode-steps`` set options of ``reprdice train``, ``eval`` and ``collect`` with this
benchmark's defaults; their values are checked against the library's declarations
(``DECLARED_FLAGS``) before anything runs.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from reprdice.config import (OptionError, check_value, from_dict, parse_assignments, spec_of,
                             to_dict)
from reprdice.envs.go2 import COMMANDS, DATA_EPISODES
from reprdice.envs.go2.metrics import METRICS, SPREADS
from reprdice.evaluation.protocol import summarize_episodes
from reprdice.paths import runs_dir
from reprdice.training import CollectOptions, EvaluateOptions, ImitateOptions

METHODS = {"stock": "Stock (target)", "reprdice": "ReprValueDICE", "valuedice": "ValueDICE",
           "bc": "BC"}
LABELS = {"base_height_cm": "base height (cm)", "air_time_pct": "foot air time (%)",
          "front_force_pct": "front-foot force share (%)", "lin_vel_error": "|v - v*| (m/s)",
          "yaw_rate_error": "|w - w*| (rad/s)", "heading_drift_deg": "heading drift (deg)",
          "fell": "falls / episode"}
GAIT = ("base_height_cm", "air_time_pct", "front_force_pct")
"""The gait metrics whose target is "within one stock standard deviation"."""
REAL = {"dynamics": "real"}
SIM = {"dynamics": "sim"}
DICE_SETTING = {"dual_steps": "3", "initial_states": "telescoped",
                "gradient_penalty_target": "0.1"}
"""Config fields this benchmark sets for both DICE learners (ValueDICE and ReprValueDICE) on
top of their own defaults, which are the ValueDICE reference's. ``--reprdice-set`` and
``--valuedice-set`` override them field by field; ``--reference-dice`` drops them.

Three dual steps per update, the telescoped initial term and a Q slope of 0.1 give the start
of each episode its share of the actor's step (``lab/critic_probe.py`` shows that share).
What they measured against the reference's defaults is on docs/results/go2.md."""
REPRESENTATION_SETTING = {"negatives": "all", "steps": 20_000}
"""Representation config fields (``reprdice algos representation``) this benchmark sets,
on top of their defaults, for the representation ReprValueDICE pre-trains inline when no
``--representation`` is given; ``--set-representation`` overrides them field by field.

Negatives from all states, not the paper's expert states: with expert negatives phi^T mu
has no bound at the simulator's next states off the expert states' support."""
EVAL_SEED_STRIDE = 1000
"""Evaluation seeds of different training seeds lie this far apart, so no initial state is
shared between them."""


DECLARED_FLAGS = {"--steps": (ImitateOptions, "steps"),
                  "--episodes": (EvaluateOptions, "episodes"),
                  "--expert-episodes": (CollectOptions, "episodes"),
                  "--aux-episodes": (CollectOptions, "episodes"),
                  "--max-episode-steps": (ImitateOptions, "max_episode_steps")}
"""This benchmark's flags that set a library option (``reprdice train``'s, ``eval``'s,
``collect``'s), with their own defaults: their values are checked against its declaration."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(COMMANDS), choices=list(COMMANDS),
                        help="Go2 tasks (default: all three)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS),
                        help="rows of the table (default: all)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                        help="training and evaluation seeds (default 0 1 2)")
    parser.add_argument("--steps", type=int, default=30_000,
                        help="gradient updates per imitation run (default 30000)")
    parser.add_argument("--episodes", type=int, default=20,
                        help="evaluation episodes per seed (default 20)")
    parser.add_argument("--expert-episodes", type=int, default=DATA_EPISODES["expert"],
                        help="expert episodes per task on 'real' (default 17: 340 s)")
    parser.add_argument("--aux-episodes", type=int, default=DATA_EPISODES["medium"],
                        help="non-expert episodes per task on 'sim' (default 180: about 3400 s)")
    parser.add_argument("--representation", default=None,
                        help="a pre-trained representation directory for ReprValueDICE; "
                             "{task} and {seed} in it stand for each run's task and seed, "
                             "e.g. runs/benchmarks/X-seed{seed}/runs/reprdice-{task}-seed{seed}"
                             "/representation (default: pre-train inline on the 'sim' data)")
    parser.add_argument("--set-representation", action="append", default=[],
                        metavar="FIELD=VALUE",
                        help="override a field of the representation ReprValueDICE "
                             "pre-trains inline (repeatable; the fields: reprdice algos "
                             "representation), e.g. negatives=expert; this benchmark sets "
                             + ", ".join(f"{k}={v}" for k, v in REPRESENTATION_SETTING.items()))
    parser.add_argument("--reprdice-set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a ReprValueDICE config field (repeatable), e.g. "
                             "normalizer=representation")
    parser.add_argument("--valuedice-set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a ValueDICE config field (repeatable), e.g. "
                             "gradient_penalty_target=0")
    parser.add_argument("--reference-dice", action="store_true",
                        help="ValueDICE and ReprValueDICE with their own defaults (the "
                             "ValueDICE reference's), without this benchmark's "
                             f"{', '.join(f'{k}={v}' for k, v in DICE_SETTING.items())}")
    parser.add_argument("--max-episode-steps", type=int, default=None,
                        help="shorten episodes (data and evaluation), for quick checks")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default runs/benchmarks/go2)")
    parser.add_argument("--table-from", type=Path, nargs="+", default=None, metavar="DIR",
                        help="run nothing: print the table and target checks of the episodes "
                             "in these earlier --out folders together (seeds of one method "
                             "from several calls, or several methods' folders)")
    parser.add_argument("--quick", action="store_true",
                        help="tiny budget: go2-walk, 1 seed, 2 expert / 4 auxiliary "
                             "episodes of 2 s, 200 updates, 2 evaluation episodes")
    args = parser.parse_args(argv)
    from reprdice.algos import make_config

    for flag, (cls, name) in DECLARED_FLAGS.items():
        value = getattr(args, flag.removeprefix("--").replace("-", "_"))
        try:  # the library's bounds, before the stock controller's episodes
            check_value(spec_of(cls, name), value)
        except OptionError as error:
            parser.error(f"{flag}: {error.message}")
    dice_setting = {} if args.reference_dice else DICE_SETTING
    try:  # checked here, not after the stock controller's episodes
        args.reprdice_overrides = {**dice_setting, **parse_assignments(args.reprdice_set)}
        make_config("reprdice", args.reprdice_overrides)
    except ValueError as error:
        parser.error(f"--reprdice-set: {error}")
    try:
        args.valuedice_overrides = {**dice_setting, **parse_assignments(args.valuedice_set)}
        make_config("valuedice", args.valuedice_overrides)
    except ValueError as error:
        parser.error(f"--valuedice-set: {error}")
    if args.set_representation and args.representation is not None:
        parser.error("--set-representation: applies to ReprValueDICE's inline pre-training, "
                     "not to a --representation given")
    try:
        args.representation_overrides = ({} if args.representation is not None else
                                         representation_overrides(args.set_representation))
    except ValueError as error:
        parser.error(f"--set-representation: {error}")
    if args.quick:
        args.tasks, args.seeds, args.steps, args.episodes = ["go2-walk"], [0], 200, 2
        args.expert_episodes, args.aux_episodes, args.max_episode_steps = 2, 4, 100
    args.out = args.out or runs_dir() / "benchmarks" / ("go2-quick" if args.quick else "go2")
    if args.representation is not None and "reprdice" in args.methods:
        problem = representation_problem(args)  # before the stock controller's episodes
        if problem:
            parser.error(f"--representation: {problem}")
    return args


def representation_overrides(assignments: list[str]) -> dict[str, Any]:
    """REPRESENTATION_SETTING with the ``FIELD=VALUE`` assignments over it, as the typed
    values they stand for; a ValueError naming the field the representation's config
    refuses."""
    from reprdice.algos.representation import RepresentationConfig

    given = {**REPRESENTATION_SETTING, **parse_assignments(assignments)}
    config = to_dict(from_dict(RepresentationConfig, given))
    return {name: config[name] for name in given}


def representation_path(args: argparse.Namespace, task: str, seed: int) -> str | None:
    """``--representation`` for the run of ``task`` at ``seed``: its placeholders filled in."""
    if args.representation is None:
        return None
    return args.representation.format(task=task, seed=seed)


def representation_problem(args: argparse.Namespace) -> str | None:
    """Why ``--representation`` cannot serve every ReprValueDICE run of this call (the first
    reason found), or None when it can."""
    from reprdice import envs
    from reprdice.algos.representation_artifact import Representation

    for task in args.tasks:
        spec = envs.get_spec(task)
        for seed in args.seeds:
            try:
                path = representation_path(args, task, seed)
            except (KeyError, IndexError, ValueError) as error:
                return (f"{args.representation!r} is not a path template ({error}); "
                        "only {task} and {seed} may stand in braces")
            try:
                Representation.load(path).check_fits(spec.obs_dim, spec.act_dim, f"{task}, {path}")
            except (FileNotFoundError, ValueError) as error:
                return str(error)
    return None


def _options(base: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    if args.max_episode_steps:
        return {**base, "max_episode_steps": args.max_episode_steps}
    return dict(base)


def ensure_data(task: str, args: argparse.Namespace) -> tuple[Path, Path]:
    """The task's expert data on 'real' and non-expert data on 'sim' (cached)."""
    from reprdice.data import save_dataset
    from reprdice.experts.collect import collect, ensure_dataset

    if not args.max_episode_steps:
        return (ensure_dataset(task, "expert", args.expert_episodes, progress=True,
                               env_options=REAL),
                ensure_dataset(task, "medium", args.aux_episodes, progress=True,
                               env_options=SIM))
    # Shortened episodes are not the default datasets: keep them in the output directory.
    paths = []
    for quality, count, options in (("expert", args.expert_episodes, REAL),
                                    ("medium", args.aux_episodes, SIM)):
        path = args.out / "data" / f"{task}_{quality}_{count}ep.npz"
        if not path.exists():
            save_dataset(collect(task, quality, count, seed=0, env_options=_options(options, args)),
                         path)
        paths.append(path)
    return paths[0], paths[1]


def evaluate_policy(policy: Any, task: str, seed: int, args: argparse.Namespace
                    ) -> list[dict[str, float]]:
    from reprdice.evaluation.protocol import evaluate

    result = evaluate(policy, task, args.episodes, seed=seed * EVAL_SEED_STRIDE,
                      env_options=_options(REAL, args))
    return result.episode_metrics or []


@dataclasses.dataclass(frozen=True)
class Run:
    """A ``reprdice train`` run: its options and its run directory."""

    options: ImitateOptions
    out: Path


def run_config(method: str, task: str, seed: int, data: tuple[Path, Path],
               args: argparse.Namespace) -> Run:
    """The ``reprdice train`` run of ``method`` on ``task`` at ``seed``."""
    from reprdice.data import load_dataset

    expert, auxiliary = data
    uses_auxiliary = method == "reprdice"
    representation = representation_path(args, task, seed) if uses_auxiliary else None
    return Run(out=args.out / "runs" / f"{method}-{task}-seed{seed}", options=ImitateOptions(
        algo=method, task=task,
        expert_episodes=load_dataset(expert).num_episodes, steps=args.steps, seed=seed,
        expert_dataset=str(expert),
        aux_datasets=(str(auxiliary),) if uses_auxiliary else (),
        representation=representation,
        # The benchmark evaluates on its own episodes; the run's own final check is short.
        eval_every=0, eval_episodes=1, log_every=min(1000, args.steps),
        checkpoint_every=min(1000, args.steps) * max(1, 10_000 // min(1000, args.steps)),
        **_options(REAL, args),
        algo_config={"reprdice": args.reprdice_overrides,
                     "valuedice": args.valuedice_overrides}.get(method, {}),
        representation_config=(args.representation_overrides
                               if uses_auxiliary and representation is None else {})))


RUN_FIELDS = ("algo", "task", "seed", "steps", "expert_episodes", "expert_dataset",
              "aux_datasets", "representation", "algo_config", "representation_config",
              "dynamics", "max_episode_steps")
"""The fields of a saved run that must equal the call's for the run to be reused."""


def _comparable(field: str, value: Any) -> Any:
    # Datasets by task folder and file name: a runs directory may be moved or shared.
    if field == "expert_dataset" and value:
        return Path(value).parent.name + "/" + Path(value).name
    if field == "aux_datasets":
        return [Path(v).parent.name + "/" + Path(v).name for v in value]
    if field == "algo_config":
        return {k: str(v) for k, v in value.items()}
    return value


def run_clash(run: Run) -> list[str]:
    """The fields in which the finished run at ``run.out`` differs from ``run``
    (empty when there is no finished run there, or it matches)."""
    saved_path = run.out / "config.json"
    if not (run.out / "summary.json").exists() or not saved_path.exists():
        return []
    saved = json.loads(saved_path.read_text())["run"]
    wanted = to_dict(run.options)
    return [f"{name} {saved.get(name)!r} (this call: {wanted[name]!r})" for name in RUN_FIELDS
            if _comparable(name, saved.get(name)) != _comparable(name, wanted[name])]


def train_policy(run: Run) -> tuple[Any, float]:
    """Train ``run`` (or reuse it, finished) and return its policy and its training wall
    time (s)."""
    from reprdice.policies import ActorPolicy
    from reprdice.training import train

    out = run.out
    if not (out / "summary.json").exists():
        train(run.options, out, progress=True)
    wall = json.loads((out / "summary.json").read_text())["wall_time_s"]
    return ActorPolicy.load(out / "policy.pt"), float(wall)


def aggregate(episodes: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """The table's metrics, mean and std over ``episodes``."""
    return summarize_episodes(episodes, METRICS)


def format_table(results: dict[str, dict[str, list[dict[str, float]]]],
                 tasks: list[str]) -> str:
    header = "| method | task | " + " | ".join(LABELS[k] for k in METRICS) + " |"
    lines = [header, "|" + "---|" * (len(METRICS) + 2)]
    for method, per_task in results.items():
        scopes = [(task, per_task[task]) for task in tasks if per_task.get(task)]
        if len(scopes) > 1:
            scopes.append(("all", [e for _, eps in scopes for e in eps]))
        for scope, episodes in scopes:
            stats = aggregate(episodes)
            cells = [f"{stats[k]['mean']:.2f} ± {stats[k]['std']:.2f}" for k in METRICS]
            lines.append(f"| {METHODS[method]} | {scope} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def trained_runs(results: dict[str, dict[str, list[dict[str, float]]]]
                 ) -> Iterator[tuple[str, str, list[dict[str, float]]]]:
    """(method, task, episodes) of every method but the stock controller."""
    for method, per_task in results.items():
        if method != "stock":
            for task, episodes in per_task.items():
                yield method, task, episodes


def target_checks(results: dict[str, dict[str, list[dict[str, float]]]]) -> list[str]:
    """The Go2 targets (no falls, each gait metric within one stock standard deviation,
    velocity and yaw-rate tracking errors at most 1.5x the stock controller's) checked for
    every trained method against the stock controller, task by task, over all seeds'
    episodes.

    Each gait gap is measured against two scales of the stock gait: its std between
    episodes (the table's), and, where the episodes carry it, its spread within an episode
    (:func:`within_episode_spread`); docs/results/go2.md says why both.

    Not pooled over tasks: the stock std over the three tasks is mostly the gap between
    them (their gaits differ), so a pooled check would pass a gait that misses on one task
    by several of that task's own standard deviations.
    """
    if "stock" not in results:
        return []
    notes = []
    for method, task, learned_episodes in trained_runs(results):
        if not results["stock"].get(task) or not learned_episodes:
            continue
        name = METHODS[method]
        stock, learned = aggregate(results["stock"][task]), aggregate(learned_episodes)
        notes.append(f"{task}: {name} falls per episode: {learned['fell']['mean']:.2f} "
                     "(target 0)")
        spreads = within_episode_spread(results["stock"][task])
        for k in GAIT:
            gap = abs(learned[k]["mean"] - stock[k]["mean"])
            within = (f"; {'<=' if gap <= spreads[k] else '>'} stock within-episode spread "
                      f"{spreads[k]:.3f} ({std_off(gap, spreads[k])} of it)"
                      if k in spreads else "")
            notes.append(f"{task}: {name} {LABELS[k]}: |{learned[k]['mean']:.3f} - "
                         f"{stock[k]['mean']:.3f}| = {gap:.3f} "
                         f"{'<=' if gap <= stock[k]['std'] else '>'} stock std "
                         f"{stock[k]['std']:.3f} ({std_off(gap, stock[k]['std'])} std){within}")
        for k in ("lin_vel_error", "yaw_rate_error"):
            ratio = learned[k]["mean"] / max(stock[k]["mean"], 1e-9)
            notes.append(f"{task}: {name} {LABELS[k]}: {ratio:.2f}x the stock controller's "
                         "(target <= 1.5x)")
    return notes


def within_episode_spread(episodes: list[dict[str, float]]) -> dict[str, float]:
    """Gait metric -> the mean over ``episodes`` of its spread within each episode
    (:data:`reprdice.envs.go2.metrics.SPREADS`), for the metrics every episode has it for
    (episodes recorded before the spreads were measured have none)."""
    return {k: float(np.mean([e[spread] for e in episodes])) for k, spread in SPREADS.items()
            if episodes and all(spread in e for e in episodes)}


def format_spread_table(results: dict[str, dict[str, list[dict[str, float]]]],
                        tasks: list[str]) -> str:
    """Each method's within-episode spread of the gait signals, mean over its episodes, per
    task: beside the between-episode std of the main table, the scale a gait visibly
    varies on. Empty when no episodes have it."""
    lines = []
    for method, per_task in results.items():
        for task in tasks:
            spreads = within_episode_spread(per_task.get(task, []))
            if len(spreads) == len(GAIT):
                lines.append(f"| {METHODS[method]} | {task} | "
                             + " | ".join(f"{spreads[k]:.2f}" for k in GAIT) + " |")
    if not lines:
        return ""
    header = ("| within-episode spread | task | " + " | ".join(LABELS[k] for k in GAIT)
              + " |")
    return "\n".join([header, "|" + "---|" * (len(GAIT) + 2), *lines])


def std_off(gap: float, std: float) -> str:
    return f"{gap / std:.2f}" if std > 0 else ("0.00" if gap == 0 else "inf")


def split_by_seed(episodes: list[dict[str, float]],
                  order: list[int]) -> dict[int, list[dict[str, float]]]:
    """Episodes stored seed after seed, in the order ``order``, as many per seed."""
    n = len(episodes) // len(order)
    return {seed: episodes[i * n:(i + 1) * n] for i, seed in enumerate(order)}


def falls_by_seed(results: dict[str, dict[str, list[dict[str, float]]]],
                  seeds: dict[str, dict[str, list[int]]]) -> list[str]:
    """Falls per episode of each trained method, task by task and seed by seed: a mean over
    seeds hides whether one seed falls often or every seed falls sometimes."""
    lines = []
    for method, task, eps in trained_runs(results):
        falls = {seed: np.mean([e["fell"] for e in seed_eps])
                 for seed, seed_eps in split_by_seed(eps, seeds[method][task]).items()}
        lines.append(f"{METHODS[method]} {task} falls per episode by seed: " + ", ".join(
            f"seed {seed} {fall:.2f}" for seed, fall in falls.items()))
    return lines


def gait_by_seed(results: dict[str, dict[str, list[dict[str, float]]]],
                 seeds: dict[str, dict[str, list[int]]]) -> list[str]:
    """How many stock standard deviations each trained method's gait is off, seed by seed,
    against the stock controller's episodes of the same evaluation seeds. Where the stock gait
    barely varies between episodes (go2-trot's height), one training seed can land beyond one
    std of it by chance; the seeds' spread says how much a pooled check rests on."""
    if "stock" not in results:
        return []
    lines = []
    for method, task, eps in trained_runs(results):
        if not results["stock"].get(task):
            continue
        stock = split_by_seed(results["stock"][task], seeds["stock"][task])
        cells = []
        for seed, seed_eps in split_by_seed(eps, seeds[method][task]).items():
            if seed not in stock:
                continue
            offs = []
            for k in GAIT:
                target = np.array([e[k] for e in stock[seed]])
                learned = np.mean([e[k] for e in seed_eps])
                offs.append(std_off(abs(learned - target.mean()), float(target.std())))
            cells.append(f"seed {seed} " + " / ".join(offs))
        if len(cells) > 1:  # one seed's line would repeat the pooled check
            lines.append(f"{METHODS[method]} {task} gait std off by seed (height / air time / "
                         "front-foot share): " + ", ".join(cells))
    return lines


def bar_chart_svg(metric: str, results: dict[str, dict[str, list[dict[str, float]]]],
                  tasks: list[str]) -> str:
    """A grouped bar chart (tasks x methods) with std error bars, as plain SVG."""
    width, height, left, bottom, top = 640, 380, 60, 40, 56
    methods = [m for m in results if any(results[m].get(t) for t in tasks)]
    stats = {(m, t): aggregate(results[m][t]) [metric] for m in methods for t in tasks
             if results[m].get(t)}
    peak = max([s["mean"] + s["std"] for s in stats.values()] + [1e-6])
    group = (width - left - 20) / max(len(tasks), 1)
    bar = group * 0.8 / max(len(methods), 1)
    colours = ["#1f5fbf", "#d9822b", "#3a9c4a", "#b33a3a", "#7a5cad"]
    scale = (height - bottom - top) / peak
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
             f'font-family="sans-serif" font-size="12">',
             f'<text x="{width / 2}" y="18" text-anchor="middle">{LABELS[metric]} '
             f'(real dynamics; mean ± std over episodes and seeds)</text>',
             f'<line x1="{left}" y1="{height - bottom}" x2="{width - 10}" '
             f'y2="{height - bottom}" stroke="black"/>']
    for tick in np.linspace(0, peak, 5):
        y = height - bottom - tick * scale
        parts.append(f'<text x="{left - 6}" y="{y + 4:.1f}" text-anchor="end">{tick:.2f}</text>')
    for ti, task in enumerate(tasks):
        x0 = left + ti * group + group * 0.1
        parts.append(f'<text x="{x0 + group * 0.4:.1f}" y="{height - bottom + 16}" '
                     f'text-anchor="middle">{task}</text>')
        for mi, method in enumerate(methods):
            if (method, task) not in stats:
                continue
            s = stats[(method, task)]
            x = x0 + mi * bar
            h = s["mean"] * scale
            y = height - bottom - h
            colour = colours[mi % len(colours)]
            parts.append(f'<rect x="{x:.1f}" y="{y:.1f}" width="{bar * 0.9:.1f}" '
                         f'height="{h:.1f}" fill="{colour}"/>')
            cx, lo, hi = x + bar * 0.45, y + s["std"] * scale, y - s["std"] * scale
            parts.append(f'<line x1="{cx:.1f}" y1="{lo:.1f}" x2="{cx:.1f}" y2="{hi:.1f}" '
                         f'stroke="black"/>')
    for mi, method in enumerate(methods):
        parts.append(f'<rect x="{left + 10 + mi * 130}" y="{top - 26}" width="10" height="10" '
                     f'fill="{colours[mi % len(colours)]}"/><text x="{left + 24 + mi * 130}" '
                     f'y="{top - 17}">{METHODS[method]}</text>')
    parts.append("</svg>")
    return "\n".join(parts)


def result_setting(args: argparse.Namespace) -> dict[str, Any]:
    """What an evaluated entry of ``results.json`` depends on besides its method, task and
    seed; entries are merged across calls only under an equal setting."""
    return {"steps": args.steps, "episodes": args.episodes,
            "expert_episodes": args.expert_episodes, "aux_episodes": args.aux_episodes,
            "max_episode_steps": args.max_episode_steps,
            "representation": None if args.representation is None else str(args.representation),
            "reprdice_overrides": {k: str(v) for k, v in args.reprdice_overrides.items()},
            # only when ReprValueDICE pre-trains inline, so that results made with a given
            # representation before the option still merge
            **({"representation_overrides": args.representation_overrides}
               if args.representation_overrides else {}),
            # only when given, so that results written before the option still merge
            **({"valuedice_overrides": {k: str(v) for k, v in args.valuedice_overrides.items()}}
               if args.valuedice_overrides else {})}


PerSeed = dict[str, dict[str, dict[int, list[dict[str, float]]]]]
"""Episodes by method, task and seed."""


def load_previous(out: Path, setting: dict[str, Any]) -> tuple[PerSeed, dict[str, float]]:
    """The episodes and timings of an earlier call into ``out``, to merge with this one's.

    An earlier ``results.json`` of another setting is an error (ValueError); one that
    predates the recorded setting is renamed aside (``results.before-merge.json``) and not
    merged, so nothing is lost."""
    path = out / "results.json"
    if not path.exists():
        return {}, {}
    previous = _read(path)
    if "setting" not in previous:
        aside = out / "results.before-merge.json"
        n = 1
        while aside.exists():
            n, aside = n + 1, out / f"results.before-merge.{n}.json"
        path.rename(aside)
        print(f"go2 benchmark: {path} predates merged results; kept as {aside.name}, "
              "not merged", file=sys.stderr)
        return {}, {}
    if previous["setting"] != setting:
        changed = [f"{k} {previous['setting'].get(k)!r} (this call: {v!r})"
                   for k, v in setting.items() if previous["setting"].get(k) != v]
        raise ValueError(f"{path} holds results made with other settings: "
                         f"{', '.join(changed)}; use those settings or another --out")
    return _by_seed(previous), dict(previous.get("timings_s", {}))


def _read(path: Path) -> dict[str, Any]:
    # A results.json, its setting read back from its args when it predates the record.
    previous = json.loads(path.read_text())
    if "setting" not in previous:
        previous.update(_legacy_setting(previous.get("args", {})) or {})
    return previous


def _by_seed(previous: dict[str, Any]) -> PerSeed:
    per_seed: PerSeed = {}
    for method, per_task in previous["episodes"].items():
        for task, episodes in per_task.items():
            seeds = (previous["seeds"][method][task] if "seeds" in previous
                     else previous["legacy_seeds"])
            n = len(episodes) // max(len(seeds), 1)
            per_seed.setdefault(method, {})[task] = {
                int(seed): episodes[i * n:(i + 1) * n] for i, seed in enumerate(seeds)}
    return per_seed


def method_setting(setting: dict[str, Any], method: str) -> dict[str, Any]:
    """The part of a folder's setting that ``method``'s episodes depend on."""
    keep = {"episodes", "max_episode_steps"}
    if method != "stock":
        keep |= {"steps", "expert_episodes"}
    if method == "reprdice":
        keep |= {"aux_episodes", "representation", "reprdice_overrides",
                 "representation_overrides"}
    if method == "valuedice":
        keep |= {"valuedice_overrides"}
    return {k: v for k, v in setting.items() if k in keep}


def pooled_results(folders: list[Path]) -> PerSeed:
    """The episodes of several ``--out`` folders by method, task and seed, to table together.

    A method's seeds may come from several folders only if they were made with the same
    setting (what that method depends on), else ValueError. A (method, task, seed) in two
    folders (the stock controller, evaluated in each) counts once, from the first; where
    the two differ, a line on stderr says by how much."""
    pooled: PerSeed = {}
    made_with: dict[str, tuple[Path, dict[str, Any]]] = {}  # method -> first folder, setting
    found_in: dict[tuple[str, str, int], Path] = {}
    for folder in folders:
        path = folder / "results.json" if folder.is_dir() else folder
        if not path.is_file():
            raise ValueError(f"{folder}: no results.json")
        previous = _read(path)
        if "setting" not in previous:
            raise ValueError(f"{path}: written before settings were recorded, and its args "
                             "do not say what they were")
        for method, per_task in _by_seed(previous).items():
            mine = method_setting(previous["setting"], method)
            first, theirs = made_with.setdefault(method, (path, mine))
            if theirs != mine:
                changed = ", ".join(f"{k} {theirs.get(k)!r} / {v!r}" for k, v in mine.items()
                                    if theirs.get(k) != v)
                raise ValueError(f"{METHODS.get(method, method)} in {first} and {path} was "
                                 f"made with other settings: {changed}")
            for task, by_seed in per_task.items():
                for seed, episodes in by_seed.items():
                    known = pooled.setdefault(method, {}).setdefault(task, {}).get(seed)
                    if known is None:
                        pooled[method][task][seed] = episodes
                        found_in[(method, task, seed)] = path
                    elif known != episodes:
                        # The same run evaluated twice (the stock controller in every
                        # folder): machines differ in the last bits, which a fall or a
                        # stumble can grow. Each seed counts once, from its first folder.
                        gap = max((abs(a[k] - b[k]) for a, b in zip(known, episodes)
                                   for k in a if k in b), default=float("nan"))
                        print(f"go2 benchmark: {METHODS.get(method, method)} {task} seed "
                              f"{seed} is in {found_in[(method, task, seed)]} and {path}, "
                              f"{len(known)} / {len(episodes)} episodes differing by up to "
                              f"{gap:.3g}; using the first", file=sys.stderr)
    return pooled


def _legacy_setting(args: dict[str, str]) -> dict[str, Any] | None:
    """The setting and seeds of a ``results.json`` written before they were recorded, read
    back from its ``args`` (one call's, as strings), or None if they cannot be."""
    def optional(name: str, kind: type) -> Any:
        return None if args[name] == "None" else kind(args[name])

    try:
        return {"legacy_seeds": [int(s) for s in ast.literal_eval(args["seeds"])],
                "setting": {"steps": int(args["steps"]), "episodes": int(args["episodes"]),
                            "expert_episodes": int(args["expert_episodes"]),
                            "aux_episodes": int(args["aux_episodes"]),
                            "max_episode_steps": optional("max_episode_steps", int),
                            "representation": optional("representation", str),
                            "reprdice_overrides": {k: str(v) for k, v in ast.literal_eval(
                                args["reprdice_overrides"]).items()}}}
    except (KeyError, ValueError, SyntaxError, AttributeError):
        return None


def flatten(per_seed: PerSeed) -> tuple[dict[str, dict[str, list[dict[str, float]]]],
                                        dict[str, dict[str, list[int]]]]:
    """Episodes by method and task, seed after seed in seed order (METHODS' row order),
    and the seeds behind each."""
    results: dict[str, dict[str, list[dict[str, float]]]] = {}
    seeds: dict[str, dict[str, list[int]]] = {}
    for method in (m for m in METHODS if m in per_seed):
        for task, by_seed in per_seed[method].items():
            order = sorted(by_seed)
            results.setdefault(method, {})[task] = [e for s in order for e in by_seed[s]]
            seeds.setdefault(method, {})[task] = order
    return results, seeds


def report(per_seed: PerSeed) -> tuple[dict[str, dict[str, list[dict[str, float]]]],
                                        dict[str, dict[str, list[int]]], list[str], str,
                                        list[str]]:
    """(episodes by method and task, the seeds behind them, tasks, the table, the target
    checks and per-seed lines) of ``per_seed``."""
    results, seeds = flatten(per_seed)
    tasks = [t for t in COMMANDS if any(t in per_task for per_task in results.values())]
    notes = (target_checks(results) + falls_by_seed(results, seeds)
             + gait_by_seed(results, seeds))
    table = format_table(results, tasks)
    spread_table = format_spread_table(results, tasks)
    return results, seeds, tasks, table + ("\n\n" + spread_table if spread_table else ""), notes


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.table_from:
        try:
            pooled = pooled_results(args.table_from)
        except ValueError as error:
            print(f"go2 benchmark: {error}", file=sys.stderr)
            return 2
        *_, table, notes = report(pooled)
        print(table)
        for note in notes:
            print(f"- {note}")
        return 0
    from reprdice.algos import ALGORITHMS
    from reprdice.data.io import atomic_write
    from reprdice.envs.go2.stock import stock_controller
    from reprdice.evaluation.recording import record_rollout

    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    methods = []
    for method in args.methods:
        if method != "stock" and method not in ALGORITHMS:
            print(f"go2 benchmark: skipping {METHODS[method]}: algorithm {method!r} is not "
                  f"registered (known: {', '.join(sorted(ALGORITHMS))})", file=sys.stderr)
            continue
        methods.append(method)
    setting = result_setting(args)
    try:
        per_seed, timings = load_previous(args.out, setting)
    except ValueError as error:
        print(f"go2 benchmark: {error}", file=sys.stderr)
        return 2
    data = {}
    for task in args.tasks:
        t0 = time.perf_counter()
        data[task] = ensure_data(task, args)
        timings[f"data/{task}"] = time.perf_counter() - t0
    configs = {(m, t, s): run_config(m, t, s, data[t], args)
               for t in args.tasks for m in methods if m != "stock" for s in args.seeds}
    clashes = [f"{c.out}: {'; '.join(diff)}" for c in configs.values() if (diff := run_clash(c))]
    if clashes:  # before anything runs: reusing such a run would mislabel its results
        print(f"go2 benchmark: {args.out} holds finished runs made with other settings; use "
              "another --out or move them away:\n  " + "\n  ".join(clashes), file=sys.stderr)
        return 2
    for task in args.tasks:
        for method in methods:
            for seed in args.seeds:
                t0 = time.perf_counter()
                if method == "stock":
                    policy = stock_controller(task)
                else:
                    policy, wall = train_policy(configs[(method, task, seed)])
                    timings[f"train/{method}/{task}/seed{seed}"] = wall
                episodes = evaluate_policy(policy, task, seed, args)
                per_seed.setdefault(method, {}).setdefault(task, {})[seed] = episodes
                timings[f"eval/{method}/{task}/seed{seed}"] = time.perf_counter() - t0
                if seed == args.seeds[0]:
                    record_rollout(policy, task, seed=seed * EVAL_SEED_STRIDE,
                                   env_options=_options(REAL, args)).save(
                        args.out / "rollouts" / f"{method}-{task}.npz")
            stats = aggregate([e for s in args.seeds for e in per_seed[method][task][s]])
            print(f"{METHODS[method]:14s} {task:9s} " + "  ".join(
                f"{k}={stats[k]['mean']:.3f}" for k in METRICS), flush=True)

    results, seeds, tasks, table, notes = report(per_seed)
    total = time.perf_counter() - started
    print()
    print(table)
    for note in notes:
        print(f"- {note}")
    print(f"\ntotal wall time {total:.0f} s; results in {args.out}")
    (args.out / "table.md").write_text(table + "\n\n" + "\n".join(f"- {n}" for n in notes)
                                       + f"\n\ntotal wall time of the last call {total:.0f} s\n")
    plots = args.out / "plots"
    plots.mkdir(exist_ok=True)
    for metric in METRICS:
        (plots / f"{metric}.svg").write_text(bar_chart_svg(metric, results, tasks))
    record = json.dumps({
        "command": sys.argv, "args": {k: str(v) for k, v in vars(args).items()},
        "setting": setting, "seeds": seeds, "episodes": results, "timings_s": timings,
        "total_wall_time_s": total, "targets": notes}, indent=1)
    # Earlier calls' episodes live only here: an interrupted write must not lose them.
    atomic_write(args.out / "results.json", lambda path: path.write_text(record))
    return 0


if __name__ == "__main__":
    sys.exit(main())

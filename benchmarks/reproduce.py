"""The paper's two MuJoCo experiments as a resumable grid; prints the table, writes curves.

    python benchmarks/reproduce.py --budget small --tasks hopper --seeds 3 --jobs 2
    python benchmarks/reproduce.py --budget full            # 4 tasks x 5 seeds, paper sizes
    python benchmarks/reproduce.py --table-only             # report what has finished
    python benchmarks/reproduce.py --algos bc --set bc.lr=1e-5 --out runs/ablation/bc-lr1e-5
    python benchmarks/reproduce.py --algos reprdice --experiments 1 --set representation.steps=0 \
        --out runs/ablation/untrained-representation   # phi, mu left at their initialisation

Experiment 1 (paper Fig. 3): expert data only, 1 trajectory (3 for Ant); BC, ValueDICE and
ReprValueDICE (representation pre-trained on the same expert data).
Experiment 2 (paper Fig. 4): the expert data plus 40x as many medium trajectories (120 for
Ant); ReprValueDICE (representation pre-trained on expert + medium with negatives from all
states, see SETTINGS; imitation on the expert data) against DemoDICE and DWBC (both given
the medium data), and ValueDICE on the expert data alone (the runs of experiment 1, drawn
dashed).

Every run is a reprdice run directory (``reprdice train``), every representation an artifact
(``reprdice pretrain``), under ``--out``. A finished run (summary.json) or representation
(representation.json) is skipped on the next call and an interrupted run resumes from its
checkpoint, so the grid accumulates over many calls; ``--max-runs`` bounds one call's work.
The tables are built from whatever has finished, with the number of seeds behind each
number: the normalised score at the end, its mean over the last 40% of each curve, and the
final policy's action MSE on expert episodes that no run imitates and on the ones it
imitates (STATISTICS).

Budgets (updates, evaluation every, episodes per evaluation, representation k and updates):
  tiny   smoke test: 200 updates, every 100, 2 episodes, k=32 (minutes)
  small  10k updates, every 1000, 10 episodes, k=256, 5k pre-training updates: one task and
         3 seeds of both experiments in about an hour on 2 idle cores with --jobs 2
  medium 50k updates, every 2500, 20 episodes (the paper's protocol), k=1024, 20k
         pre-training updates: long enough for the DICE methods (actor lr 1e-5) to converge,
         the reported budget; about 40 min per task and seed of experiment 1 on one idle core
  full   the paper: 100k updates, every 1000, 20 episodes, k=1024, 100k pre-training updates
         (many hours on 2 cores; meant for a bigger machine or a GPU)
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import multiprocessing as mp
import os
import shutil
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from reprdice.config import to_dict

TASKS = ("halfcheetah", "hopper", "walker2d", "ant")
REPRESENTATION = "representation"  # the --set prefix of the representation config
EXPERT_EPISODES = {"ant": 3}  # every other task: 1
MEDIUM_FACTOR = 40


@dataclass(frozen=True)
class Budget:
    steps: int
    eval_every: int
    eval_episodes: int
    repr_overrides: dict[str, Any] = field(default_factory=dict)
    algo_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)


BUDGETS = {
    "tiny": Budget(200, 100, 2, {"feature_dim": 32, "hidden": (64, 64), "steps": 100},
                   {name: {"batch_size": 64} for name in ("bc", "valuedice", "reprdice",
                                                          "demodice", "dwbc")}),
    "small": Budget(10_000, 1000, 10, {"feature_dim": 256, "steps": 5000}),
    "medium": Budget(50_000, 2500, 20, {"feature_dim": 1024, "steps": 20_000}),
    "full": Budget(100_000, 1000, 20, {"feature_dim": 1024, "steps": 100_000}),
}
# Representation settings: the data each is pre-trained on, and what it changes in the
# budget's representation config. With the medium data, negatives come from all states: the
# paper's expert-state negatives leave phi^T mu unbounded at the medium data's next states
# off the expert states' support (HalfCheetah, small budget: positive pairs' phi^T mu 1.0e11
# after 5k updates, held-out loss -2.3e11; the policy then never moved, 4.0 at every
# evaluation). On expert data alone the two choices are the same distribution.
SETTINGS: dict[str, dict[str, Any]] = {"expert": {}, "expert+medium": {"negatives": "all"}}
# (experiment, algorithm, uses the medium data, representation setting or None)
GRID = [
    ("1", "bc", False, None), ("1", "valuedice", False, None), ("1", "reprdice", False, "expert"),
    ("2", "reprdice", True, "expert+medium"), ("2", "demodice", True, None),
    ("2", "dwbc", True, None),
]


@dataclass(frozen=True)
class Job:
    kind: str  # "pretrain" or "train"
    task: str
    seed: int
    out: str
    algo: str = ""
    medium: str | None = None
    representation: str | None = None
    expert_dataset: str | None = None
    setting: str | None = None  # pretrain jobs: the representation setting
    overrides: tuple[tuple[str, str], ...] = ()  # train jobs: --set FIELD=VALUE of the algo
    expert_episodes: int = 1  # demonstrations imitated (and pre-trained on)


def representation_config(budget: Budget, setting: str) -> "RepresentationConfig":
    """The representation config of ``setting`` under ``budget``."""
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.config import from_dict

    return from_dict(RepresentationConfig, {**budget.repr_overrides, **SETTINGS[setting]})


def stale_representation(directory: Path, wanted: "RepresentationConfig") -> list[str]:
    """Config fields in which the finished representation in ``directory`` differs from
    ``wanted`` (empty when it matches or is not finished)."""
    from dataclasses import asdict

    from reprdice.algos.representation import RepresentationConfig
    from reprdice.config import from_dict

    meta = Path(directory) / "representation.json"
    if not meta.exists():
        return []
    # Read through the config, so that a field added since, absent from the file, takes
    # its default (which is what the representation was trained with).
    saved = json.loads(json.dumps(asdict(from_dict(RepresentationConfig,
                                                   json.loads(meta.read_text())["config"]))))
    current = json.loads(json.dumps(asdict(wanted)))
    return sorted(name for name, value in current.items() if saved.get(name, object()) != value)


def expert_episodes(task: str, override: int | None = None) -> int:
    """The paper's demonstration count of ``task`` (1, 3 for Ant), or ``override``."""
    return override or EXPERT_EPISODES.get(task, 1)


def medium_subset(task: str, root: Path, medium_dataset: str | None, experts: int,
                  counterfactuals: int = 0) -> str:
    """The first 40x-``experts`` medium episodes as a dataset file of their own (made once),
    with ``counterfactuals`` K counterfactual next states per step when K > 0 (the same
    episodes: recording them changes none)."""
    from reprdice.data import load_dataset, save_dataset
    from reprdice.experts.collect import ensure_dataset

    count = MEDIUM_FACTOR * experts
    variant = f"_cf{counterfactuals}" if counterfactuals else ""
    path = root / "data" / task / f"medium_{count}ep{variant}.npz"
    if not path.exists():
        source = load_dataset(medium_dataset or str(ensure_dataset(
            task, "medium", episodes=count if counterfactuals else None,
            counterfactuals=counterfactuals)))
        if source.num_episodes < count:
            raise ValueError(f"experiment 2 on {task} needs {count} medium episodes "
                             f"({MEDIUM_FACTOR} per demonstration), the medium data has "
                             f"{source.num_episodes}")
        save_dataset(source.take_episodes(count), path)
    return str(path)


def check_expert_count(task: str, experts: int, expert_dataset: str | None) -> None:
    """ValueError when the expert data of ``task`` has fewer than ``experts`` episodes."""
    from reprdice.data import read_metadata
    from reprdice.experts.collect import ensure_dataset

    # The count is in the file's metadata: no need to load its arrays.
    available = int(read_metadata(expert_dataset or ensure_dataset(task, "expert"))["num_episodes"])
    if available < experts:
        raise ValueError(f"--expert-episodes {experts}: the expert data of {task} has "
                         f"{available} episodes")


def stale_representations(root: Path, budget: Budget) -> dict[str, list[str]]:
    """Finished grid representations made with another config than ``budget`` makes for
    their setting: directory -> differing fields."""
    stale = {}
    for meta in sorted(root.glob("representations/*/*/seed*/representation.json")):
        setting = meta.parent.parent.name
        if setting in SETTINGS:
            changed = stale_representation(meta.parent, representation_config(budget, setting))
            if changed:
                stale[str(meta.parent)] = changed
    return stale


def plan(args: argparse.Namespace, root: Path) -> list[Job]:
    """Representations first (runs need them), then runs, seed by seed. A finished
    representation made with another config than the grid's is not reused: neither it nor
    a run that would reuse it is scheduled (:func:`stale_representations` lists them)."""
    from reprdice.experts.collect import ensure_dataset

    budget = with_representation_overrides(BUDGETS[args.budget], args.overrides)
    pretrains, trains = [], []
    for task in args.tasks:
        if args.expert_dataset is None:
            ensure_dataset(task, "expert")  # here, not raced by parallel workers
        experts = expert_episodes(task, args.expert_episodes)
        check_expert_count(task, experts, args.expert_dataset)
        medium = (medium_subset(task, root, args.medium_dataset, experts, args.counterfactuals)
                  if "2" in args.experiments else None)
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for experiment, algo, uses_medium, setting in GRID:
                if experiment not in args.experiments or (args.algos and algo not in args.algos):
                    continue
                representation = None
                if setting is not None:
                    representation = str(root / "representations" / task / setting / f"seed{seed}")
                    if stale_representation(Path(representation),
                                            representation_config(budget, setting)):
                        continue
                    pretrains.append(Job("pretrain", task, seed, representation,
                                         medium=medium if uses_medium else None,
                                         expert_dataset=args.expert_dataset, setting=setting,
                                         expert_episodes=experts))
                out = root / f"experiment{experiment}" / task / algo / f"seed{seed}"
                trains.append(Job("train", task, seed, str(out), algo,
                                  medium if uses_medium else None, representation,
                                  args.expert_dataset,
                                  overrides=tuple(sorted(args.overrides.get(algo, {}).items())),
                                  expert_episodes=experts))
    clashes = clashing_runs(trains, budget) + clashing_representations(pretrains)
    if clashes:
        raise ValueError("the grid holds runs made with other --set or --expert-episodes "
                         "values; use another --out:\n  " + "\n  ".join(clashes))
    done_pretrain = [j for j in pretrains if not Path(j.out, "representation.json").exists()]
    done_train = [j for j in trains if not Path(j.out, "summary.json").exists()
                  or (args.rerun_stale and run_is_stale(Path(j.out), budget))]
    return list(dict.fromkeys(done_pretrain)) + done_train


def run_is_stale(run: Path, budget: Budget) -> bool:
    return bool(stale_fields(run) or stale_run_representation(run, budget))


def set_aside(run: Path, root: Path) -> Path:
    """Move a finished run out of the grid, to ``root/stale/<its path in the grid>[.N]``,
    so the grid can run it again; nothing is deleted."""
    place = root / "stale" / run.relative_to(root)
    target, n = place, 1
    while target.exists():
        target, n = place.with_name(f"{place.name}.{n}"), n + 1
    target.parent.mkdir(parents=True, exist_ok=True)
    return Path(shutil.move(str(run), str(target)))


def run_config(job: Job, budget: Budget) -> "ImitateOptions":
    """The ``reprdice train`` options of a train job under ``budget`` (its run directory
    is ``job.out``)."""
    from reprdice.training import ImitateOptions

    aux = (job.medium,) if job.medium else ()
    return ImitateOptions(algo=job.algo, task=job.task,
                          expert_episodes=job.expert_episodes, steps=budget.steps,
                          seed=job.seed, expert_dataset=job.expert_dataset, aux_datasets=aux,
                          representation=job.representation, eval_every=budget.eval_every,
                          eval_episodes=budget.eval_episodes,
                          # Logs must divide checkpoints, which fall on evaluations.
                          log_every=math.gcd(1000, budget.eval_every),
                          checkpoint_every=budget.eval_every,
                          algo_config={**budget.algo_overrides.get(job.algo, {}),
                                       **dict(job.overrides)})


def pretrain_options(job: Job, budget: Budget) -> "PretrainOptions":
    """The ``reprdice pretrain`` options of a pretrain job under ``budget`` (its artifact
    directory is ``job.out``)."""
    from reprdice.training import PretrainOptions

    config = to_dict(representation_config(budget, job.setting))
    given = {**budget.repr_overrides, **SETTINGS[job.setting]}
    return PretrainOptions(task=job.task, seed=job.seed, expert_episodes=job.expert_episodes,
                           expert_dataset=job.expert_dataset,
                           datasets=(job.medium,) if job.medium else (),
                           steps=config["steps"],
                           # The grid pre-trains on the CPU; its runs take the default
                           # device (CUDA when present).
                           device="cpu",
                           representation_config={name: config[name] for name in given
                                                  if name != "steps"})


def parse_overrides(values: list[str]) -> dict[str, dict[str, str]]:
    """``ALGO.FIELD=VALUE`` strings -> {algo: {field: value}}, each checked against the
    algorithm's config (ValueError with the reason otherwise). ``representation.FIELD``
    overrides the config of the grid's pre-trained representations
    (:func:`with_representation_overrides`)."""
    from reprdice.algos import make_config
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.config import from_dict

    algos = sorted({algo for _, algo, _, _ in GRID} | {REPRESENTATION})
    overrides: dict[str, dict[str, str]] = {}
    for value in values:
        name, sep, setting = value.partition("=")
        algo, dot, field_name = name.partition(".")
        if not sep or not dot or not field_name:
            raise ValueError(f"--set {value}: expected ALGO.FIELD=VALUE, e.g. bc.lr=1e-5")
        if algo not in algos:
            raise ValueError(f"--set {value}: unknown algorithm {algo!r} "
                             f"(grid: {', '.join(algos)})")
        overrides.setdefault(algo, {})[field_name] = setting
    for algo, fields in overrides.items():
        # unknown field or bad value: ValueError naming it
        if algo == REPRESENTATION:
            from_dict(RepresentationConfig, fields)
        else:
            make_config(algo, fields)
    return overrides


def with_representation_overrides(budget: Budget, overrides: dict[str, dict[str, str]]
                                  ) -> Budget:
    """``budget`` with the ``representation.FIELD`` overrides in its representation config:
    the grid's representations are pre-trained with them, and one made without them counts
    as stale (:func:`stale_representation`)."""
    extra = overrides.get(REPRESENTATION, {})
    return replace(budget, repr_overrides={**budget.repr_overrides, **extra}) if extra else budget


def clashing_runs(jobs: list[Job], budget: Budget) -> list[str]:
    """Finished runs in the grid whose overrides are not the ones asked for now: the grid
    would otherwise table them as if they were."""
    clashes = []
    for job in jobs:
        if job.kind != "train" or not Path(job.out, "summary.json").exists():
            continue
        saved_run = json.loads(Path(job.out, "config.json").read_text())["run"]
        saved = saved_run.get("algo_config", {})
        if canonical_overrides(job.algo, saved) != run_config(job, budget).algo_config:
            clashes.append(f"{job.out} (made with {saved or 'no overrides'})")
        elif saved_run.get("expert_episodes", 1) != job.expert_episodes:
            clashes.append(f"{job.out} (made on {saved_run.get('expert_episodes', 1)} "
                           f"demonstration(s), not {job.expert_episodes})")
    return clashes


def canonical_overrides(algo: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` of ``algo``'s config as the typed values they stand for (``"1e-5"`` and
    ``1e-05`` alike), as a run's options hold them; as given when the config refuses them
    (a field since removed), so that they differ from any the grid asks for now."""
    from reprdice.algos import make_config

    try:
        values = to_dict(make_config(algo, overrides))
    except ValueError:
        return dict(overrides)
    return {name: values[name] for name in overrides}


def clashing_representations(jobs: list[Job]) -> list[str]:
    """Finished grid representations pre-trained on another number of demonstrations than
    ``jobs`` ask for (their config matches, so only the provenance tells them apart)."""
    clashes = []
    for job in dict.fromkeys(jobs):
        meta = Path(job.out) / "representation.json"
        if not meta.exists():
            continue
        saved = json.loads(meta.read_text()).get("provenance", {}).get("expert_episodes")
        if saved is not None and saved != job.expert_episodes:
            clashes.append(f"{job.out} (pre-trained on {saved} demonstration(s), "
                           f"not {job.expert_episodes})")
    return clashes


def execute(job: Job, budget: Budget) -> str:
    """Run one job in this process (a worker of the pool), on one torch thread: the job
    ``reprdice pretrain`` or ``reprdice train`` runs, resuming an interrupted one."""
    import torch

    from reprdice.training import train
    from reprdice.training.jobs import pretrain_representation

    torch.set_num_threads(1)
    started = time.perf_counter()
    if job.kind == "pretrain":
        pretrain_representation(pretrain_options(job, budget), job.out)
    else:
        train(run_config(job, budget), job.out)
    return f"{job.kind} {job.algo or ''} {job.task} seed {job.seed}: {time.perf_counter() - started:.0f} s"


def _normalizer_before_the_field(saved: dict[str, Any]) -> str:
    """What ReprValueDICE's ``normalizer`` was, in effect, for a run made before the field:
    the actor and f_xi used the representation's statistics. A representation pre-trained on
    expert data alone has the expert statistics (the same fit of the same states, bit for
    bit), which is what ``"expert"`` does now."""
    run = saved["run"]
    if run.get("representation"):
        meta = Path(run["representation"]) / "representation.json"
        if not meta.exists():
            return "representation"
        aux = json.loads(meta.read_text()).get("provenance", {}).get("aux_transitions")
        return "expert" if aux == 0 else "representation"
    return "representation" if run.get("aux_datasets") else "expert"


# Fields added after runs were made, with what the code did before them (a function of the
# saved config.json): a run that predates one of these behaves as if it had that value.
PREDATED_FIELDS: dict[str, Callable[[dict[str, Any]], Any]] = {
    "normalizer": _normalizer_before_the_field,
    # ValueDICE's and ReprValueDICE's actor was PyTorch-initialised with a clamped log-std
    "reference_actor": lambda saved: False,
    # BC had no weight decay
    "weight_decay": lambda saved: 0.0,
    # the DICE actors' learning rate was constant
    "actor_lr_decay_steps": lambda saved: 0,
    # the DICE gradient penalty pulled input-gradient norms towards 1
    "gradient_penalty_target": lambda saved: 1.0,
    # the DICE dual and policy stepped simultaneously
    "update_order": lambda saved: "simultaneous",
    # and the dual stepped once per update
    "dual_steps": lambda saved: 1,
    # and the policy was the actor's last iterate
    "actor_average": lambda saved: 0.0,
    # and the actor had no behaviour-cloning anchor
    "bc_weight": lambda saved: 0.0,
    # ReprValueDICE took the penalty between expert and policy pairs, ValueDICE as now
    "penalty_points": lambda saved: ("expert_policy" if saved["run"]["algo"] == "reprdice"
                                     else "reference"),
    # and f_xi saw (s, a)
    "f_input": lambda saved: "state_action"}


def stale_fields(run: Path) -> list[str]:
    """The algorithm config fields whose value in the run's config.json is not what the
    current code would use for the same overrides (a field the run predates counts too,
    unless PREDATED_FIELDS says what it did then): a finished run made before a default
    changed is not a result of the current code."""
    from dataclasses import asdict

    from reprdice.algos import make_config

    saved = json.loads((run / "config.json").read_text())
    current = json.loads(json.dumps(asdict(make_config(saved["run"]["algo"],
                                                       saved["run"]["algo_config"]))))

    def saved_value(name: str) -> Any:
        if name in saved["algo_config"]:
            return saved["algo_config"][name]
        return PREDATED_FIELDS[name](saved) if name in PREDATED_FIELDS else object()

    return sorted(name for name, value in current.items() if saved_value(name) != value)


def stale_run_representation(run: Path, budget: Budget) -> list[str]:
    """``representation.FIELD`` for each field in which the grid representation the run
    reused differs from the one ``budget`` makes for its setting (empty for runs without
    one, or with a representation from outside the grid)."""
    used = json.loads((run / "config.json").read_text())["run"].get("representation")
    if not used or Path(used).parent.name not in SETTINGS:
        return []
    wanted = representation_config(budget, Path(used).parent.name)
    return [f"representation.{name}" for name in stale_representation(Path(used), wanted)]


def collect_results(root: Path, stale: dict[str, list[str]] | None = None,
                    budget: Budget | None = None
                    ) -> dict[tuple[str, str, str], list[dict[str, Any]]]:
    """(experiment, task, algo) -> finished runs' summary and evaluation curve. Runs made
    with another config than the current code's, or (given the grid's ``budget``) on a
    representation made with another config than the grid's, go into ``stale``
    (run -> fields) instead."""
    results: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for summary_path in sorted(root.glob("experiment*/*/*/seed*/summary.json")):
        run = summary_path.parent
        changed = stale_fields(run)
        if budget is not None:
            changed += stale_run_representation(run, budget)
        if changed:
            if stale is not None:
                stale[str(run)] = changed
            continue
        experiment, task, algo = run.parts[-4][len("experiment"):], run.parts[-3], run.parts[-2]
        summary = json.loads(summary_path.read_text())
        curve = [(r["step"], r["eval/normalized_score"])
                 for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines())
                 if r.get("eval/normalized_score") is not None]
        if "action_mse_held_out" not in summary:
            summary["action_mse_held_out"] = held_out_action_error(run)
        results.setdefault((experiment, task, algo), []).append({**summary, "curve": curve})
    return results


@functools.lru_cache(maxsize=None)
def _held_out_rows(task: str, expert_dataset: str,
                   imitated: int) -> tuple[np.ndarray, np.ndarray] | None:
    from reprdice.algos.base import load_imitation_data
    from reprdice.training.loop import action_references

    references = action_references(load_imitation_data(task, imitated, expert_dataset))
    return references.get("eval/action_mse_held_out")


def held_out_action_error(run: Path) -> float | None:
    """The final policy's action MSE on the held-out expert episodes, as the training loop
    now logs it, for runs that finished before it did (None without held-out episodes)."""
    from reprdice.evaluation.protocol import action_error
    from reprdice.policies import ActorPolicy

    saved = json.loads((run / "config.json").read_text())
    data, task = saved.get("data", {}), saved["run"].get("task")
    if "expert_dataset" not in data or task is None or not (run / "policy.pt").exists():
        return None
    rows = _held_out_rows(task, data["expert_dataset"], int(data["expert_episodes"]))
    if rows is None:
        return None
    return action_error(ActorPolicy.load(run / "policy.pt"), *rows)


def rows_of(experiment: str) -> list[tuple[str, str, str]]:
    """(label, experiment the runs come from, algo) of each table row."""
    rows = [(algo, e, algo) for e, algo, _, _ in GRID if e == experiment]
    if experiment == "2":
        rows.append(("valuedice (expert only)", "1", "valuedice"))
    return rows


# The late-training level: evaluations from this fraction of a run's updates on. One final
# evaluation of 20 episodes swings by 10-20 points between neighbouring evaluations here; the
# mean of the last 40% of the curve (6k-10k at the small budget) is the steadier figure.
LATE_FROM = 0.6


def late_level(curve: list[tuple[int, float]]) -> float | None:
    """Mean normalised score of the evaluations at or after LATE_FROM of the last step."""
    if not curve:
        return None
    last = curve[-1][0]
    return float(np.mean([score for step, score in curve if step >= LATE_FROM * last]))


# name -> (table title, value of a run, cell format)
STATISTICS = {
    "end": ("normalised score at the end", lambda run: run["normalized_score"], ".1f"),
    "late": (f"mean normalised score from {LATE_FROM:.0%} of training on",
             lambda run: late_level(run["curve"]), ".1f"),
    # How far the final policy's mean action is from the expert's on expert episodes no
    # run imitates: the fit to the expert that the return, noisy and rewarding a standing
    # Ant, does not show.
    "held_out": ("action MSE on held-out expert episodes at the end (lower is closer)",
                 lambda run: run.get("action_mse_held_out"), ".4f"),
    # The same on the demonstrations the run imitates: near the held-out figure, the policy
    # underfits its own data (the DICE actors at their 1e-5 step and the small budget, as
    # BC does at 1e-5); far below it, it overfits them.
    "demos": ("action MSE on the imitated demonstrations at the end (against held-out: "
              "under- or overfitting)", lambda run: run.get("action_mse_demos"), ".4f"),
}


def print_table(results: dict, tasks: list[str], statistic: str = "end",
                experiments: tuple[str, ...] = ("1", "2")) -> None:
    title, value_of, form = STATISTICS[statistic]
    for experiment in experiments:
        print(f"\nExperiment {experiment}: {title}, mean +- std (seeds)")
        print(f"{'algorithm':26s}" + "".join(f"{t:>25s}" for t in tasks) + f"{'mean':>10s}")
        for label, source, algo in rows_of(experiment):
            cells, means = [], []
            for task in tasks:
                scores = [value for value in map(value_of, results.get((source, task, algo), []))
                          if value is not None]
                if scores:
                    means.append(float(np.mean(scores)))
                    cells.append(f"{np.mean(scores):8{form}} +- {np.std(scores):5{form}} "
                                 f"({len(scores)})")
                else:
                    cells.append("-")
            overall = (f"{np.mean(means):10{form}}" if len(means) == len(tasks)
                       else f"{'-':>10s}")
            print(f"{label:26s}" + "".join(f"{c:>25s}" for c in cells) + overall)


def print_run_time(results: dict) -> None:
    wall = sum(r["wall_time_s"] for runs in results.values() for r in runs)
    print(f"\n{sum(len(v) for v in results.values())} finished runs, {wall / 3600:.2f} h of run time")


def plot(results: dict, tasks: list[str], root: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for experiment in ("1", "2"):
        fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
        for ax, task in zip(axes[0], tasks):
            for label, source, algo in rows_of(experiment):
                runs = [r["curve"] for r in results.get((source, task, algo), []) if r["curve"]]
                if not runs:
                    continue
                length = min(len(c) for c in runs)
                steps = np.array([s for s, _ in runs[0][:length]])
                scores = np.array([[v for _, v in c[:length]] for c in runs])
                mean, std = scores.mean(0), scores.std(0)
                style = "--" if source != experiment else "-"
                ax.plot(steps, mean, style, label=f"{label} ({len(runs)})")
                ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
            ax.set_title(task)
            ax.set_xlabel("updates")
            ax.set_ylabel("normalised score")
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = root / f"experiment{experiment}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--budget", choices=sorted(BUDGETS), default="small")
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seeds", type=int, default=None,
                        help="how many seeds: default 3 (small, tiny), 5 (full)")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="seeds run from this one: --first-seed 5 --seeds 5 adds seeds "
                             "5-9, e.g. on a second machine")
    parser.add_argument("--experiments", nargs="+", choices=("1", "2"), default=["1", "2"])
    parser.add_argument("--algos", nargs="+", default=None, help="only these algorithms")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel, one thread each")
    parser.add_argument("--max-runs", type=int, default=None, help="stop after this many jobs")
    parser.add_argument("--out", type=Path, default=None,
                        help="grid directory (default runs/reproduce/BUDGET)")
    parser.add_argument("--expert-dataset", default=None,
                        help="expert data instead of the shipped one (one task only)")
    parser.add_argument("--medium-dataset", default=None,
                        help="medium data instead of the shipped one (one task only)")
    parser.add_argument("--counterfactuals", type=int, default=0, metavar="K",
                        help="collect experiment 2's medium data with K counterfactual next "
                             "states per step, for --set representation.counterfactual_weight "
                             "(needs --out)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="ALGO.FIELD=VALUE",
                        help="override a field of one algorithm's config in every run of the "
                             "grid, e.g. --set bc.lr=1e-5, or of the grid's representations, "
                             "e.g. --set representation.steps=0 (repeatable; needs --out)")
    parser.add_argument("--expert-episodes", type=int, default=None, metavar="N",
                        help="demonstrations to imitate on every task instead of the paper's "
                             "1 (3 for Ant); experiment 2 then adds 40N medium ones "
                             "(needs --out)")
    parser.add_argument("--table-only", action="store_true", help="run nothing, report")
    parser.add_argument("--rerun-stale", action="store_true",
                        help="run again the finished runs made with another config than the "
                             "current code's (they are moved to GRID/stale/, not deleted)")
    args = parser.parse_args(argv)
    from reprdice.paths import runs_dir

    args.seeds = args.seeds or (5 if args.budget == "full" else 3)
    if args.seeds < 1 or args.first_seed < 0:
        parser.error("--seeds must be at least 1 and --first-seed at least 0")
    try:
        args.overrides = parse_overrides(args.overrides)
    except ValueError as error:
        parser.error(str(error))
    if args.overrides and args.out is None:
        parser.error("--set needs --out: a grid with overrides lives apart from the default one")
    if args.expert_episodes is not None and (args.expert_episodes < 1 or args.out is None):
        parser.error("--expert-episodes needs a count of at least 1 and --out: a grid on "
                     "other demonstrations lives apart from the default one")
    if args.counterfactuals and (args.counterfactuals < 0 or args.out is None):
        parser.error("--counterfactuals needs a positive K and --out: a grid on other data "
                     "lives apart from the default one")
    if (args.expert_dataset or args.medium_dataset) and len(args.tasks) != 1:
        parser.error("--expert-dataset / --medium-dataset need exactly one --tasks")
    budget = with_representation_overrides(BUDGETS[args.budget], args.overrides)
    root = (args.out or runs_dir() / "reproduce" / args.budget).resolve()
    root.mkdir(parents=True, exist_ok=True)
    if not args.table_only:
        try:
            jobs = plan(args, root)[:args.max_runs]
        except ValueError as error:
            parser.error(str(error))
        print(f"{len(jobs)} job(s) to run in {root} (budget {args.budget})", flush=True)
        for job in jobs:
            if job.kind == "train" and Path(job.out, "summary.json").exists():
                print(f"  stale run moved to {set_aside(Path(job.out), root)}", flush=True)
        pretrains = [j for j in jobs if j.kind == "pretrain"]
        # spawn: workers start clean, whatever this process's torch has initialised.
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=mp.get_context("spawn")) as pool:
            # Representations before the runs that reuse them.
            for stage in (pretrains, [j for j in jobs if j.kind == "train"]):
                for message in pool.map(execute, stage, [budget] * len(stage)):
                    print(message, flush=True)
    stale: dict[str, list[str]] = {}
    results = collect_results(root, stale, budget)
    for statistic in STATISTICS:
        print_table(results, args.tasks, statistic, tuple(args.experiments))
    print_run_time(results)
    stale_reprs = stale_representations(root, budget)
    if stale_reprs:
        print(f"\n{len(stale_reprs)} representation(s) made with another config than "
              "the grid's; they and the runs that reuse them are not run (move them away to "
              "run them again):")
        for directory, changed in stale_reprs.items():
            print(f"  {directory}: {', '.join(changed)}")
    if stale:
        print(f"\n{len(stale)} finished run(s) left out: made with another config than the "
              "current code's (--rerun-stale runs them again):")
        for run, changed in stale.items():
            print(f"  {run}: {', '.join(changed)}")
    try:
        paths = plot(results, args.tasks, root)
    except ImportError:
        print("no plots: matplotlib is missing (pip install -e '.[bench]')")
        return 0
    for path in paths:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())

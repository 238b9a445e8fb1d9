"""ReprValueDICE with the gradient penalty on f_xi alone against f_xi + phi^T omega
(``penalize_features``), experiment 1 (one expert trajectory); prints the table.

    python benchmarks/penalty_ablation.py --tasks halfcheetah walker2d --seeds 2 --jobs 2
    python benchmarks/penalty_ablation.py --table-only

Every run reuses the seed-0 representation of the medium reproduction grid
(``runs/reproduce/medium/representations/TASK/expert/seed0``, pre-trained here when missing:
k=1024, 20k updates on the one trajectory), so seeds differ only in the imitation stage.
Runs: ``--steps`` updates (default 40k), evaluation every 2500 with 10 episodes, the medium
budget's settings otherwise. Runs live in ``runs/ablation/penalty/TASK/VARIANT/seedN`` and
finished ones are skipped, as in reproduce.py. A run directory that already holds a longer
run of the same variant (e.g. the medium grid's 50k-update ReprValueDICE) can be placed
there; the table reads every curve up to ``--steps`` only.

Columns: the score at ``--steps`` (mean +- std over seeds), the mean over the evaluations
from 10k updates on (the level a run holds, less noisy than one evaluation of 10 episodes),
the lowest of the last five evaluations, and omega's norm at the end.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reproduce  # noqa: E402  (the grid's budgets, jobs and executor)

VARIANTS = {"f": False, "f+phi": True}  # name -> penalize_features
HOLD_FROM = 10_000


def jobs(args: argparse.Namespace, root: Path) -> tuple[list, list]:
    from reprdice.paths import runs_dir

    grid = runs_dir() / "reproduce" / "medium"
    pretrains, trains = [], []
    for task in args.tasks:
        representation = grid / "representations" / task / "expert" / "seed0"
        if not (representation / "representation.json").exists():
            pretrains.append(reproduce.Job("pretrain", task, 0, str(representation)))
        for variant in args.variants:
            for seed in range(args.seeds):
                out = root / task / variant / f"seed{seed}"
                if not (out / "summary.json").exists():
                    trains.append((reproduce.Job("train", task, seed, str(out), "reprdice",
                                                 representation=str(representation)),
                                   variant, args.steps))
    return pretrains, trains


def execute_train(item: tuple) -> str:
    job, variant, steps = item
    budget = reproduce.BUDGETS["medium"]
    budget = replace(budget, steps=steps, algo_overrides={
        "reprdice": {"penalize_features": VARIANTS[variant]}})
    import torch

    from reprdice.training import train

    torch.set_num_threads(1)
    summary = train(reproduce.run_config(job, budget))
    return f"{job.task} {variant} seed {job.seed}: {summary['wall_time_s']:.0f} s"


def curve(run: Path, steps: int) -> tuple[list[tuple[int, float]], float | None]:
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    scores = [(r["step"], r["eval/normalized_score"]) for r in records
              if r.get("eval/normalized_score") is not None and r["step"] <= steps]
    omegas = [r["reprvaluedice/omega_norm"] for r in records
              if r.get("reprvaluedice/omega_norm") is not None and r["step"] <= steps]
    return scores, (omegas[-1] if omegas else None)


def print_table(root: Path, grid: Path, tasks: list[str], variants: list[str], steps: int) -> None:
    print(f"\nReprValueDICE, 1 expert trajectory, normalised score ({steps} updates, "
          f"10 episodes per evaluation); BC and ValueDICE from the medium grid for reference")
    header = (f"{'task':12s} {'run':22s} {'seeds':>5s} {'at end':>15s} "
              f"{'mean from 10k':>14s} {'min of last 5':>14s} {'|omega|':>8s}")
    print(header)
    print("-" * len(header))
    for task in tasks:
        groups = [(f"reprdice, GP on {v}", root / task / v) for v in variants]
        groups += [(algo, grid / "experiment1" / task / algo) for algo in ("valuedice", "bc")]
        for label, directory in groups:
            runs = sorted(p.parent for p in directory.glob("seed*/metrics.jsonl"))
            curves = [curve(run, steps) for run in runs]
            curves = [(c, o) for c, o in curves if c and c[-1][0] == steps]
            if not curves:
                print(f"{task:12s} {label:22s} {0:5d} {'-':>15s}")
                continue
            ends = [c[-1][1] for c, _ in curves]
            held = [np.mean([v for s, v in c if s >= HOLD_FROM]) for c, _ in curves]
            lows = [min(v for _, v in c[-5:]) for c, _ in curves]
            omegas = [o for _, o in curves if o is not None]
            omega = f"{np.mean(omegas):8.2f}" if omegas else f"{'-':>8s}"
            print(f"{task:12s} {label:22s} {len(curves):5d} "
                  f"{np.mean(ends):7.1f} +- {np.std(ends):4.1f} {np.mean(held):14.1f} "
                  f"{np.mean(lows):14.1f} {omega}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", choices=reproduce.TASKS,
                        default=["halfcheetah", "walker2d"])
    parser.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel, one thread each")
    parser.add_argument("--out", type=Path, default=None,
                        help="default runs/ablation/penalty")
    parser.add_argument("--table-only", action="store_true", help="run nothing, report")
    args = parser.parse_args(argv)
    if args.steps % reproduce.BUDGETS["medium"].eval_every:
        parser.error(f"--steps must be a multiple of {reproduce.BUDGETS['medium'].eval_every}")
    from reprdice.paths import runs_dir

    root = (args.out or runs_dir() / "ablation" / "penalty").resolve()
    if not args.table_only:
        pretrains, trains = jobs(args, root)
        print(f"{len(pretrains) + len(trains)} job(s) to run in {root}", flush=True)
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=mp.get_context("spawn")) as pool:
            for message in pool.map(reproduce.execute, pretrains, ["medium"] * len(pretrains)):
                print(message, flush=True)
            for message in pool.map(execute_train, trains):
                print(message, flush=True)
    print_table(root, runs_dir() / "reproduce" / "medium", args.tasks, args.variants, args.steps)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())

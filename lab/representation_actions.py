"""Question: which pre-training makes phi(s, a) tell actions apart, on the data of
experiment 2 (1 expert trajectory, 3 on Ant, plus 40 medium trajectories per
demonstration), without losing the next-state ranking?

    python lab/representation_actions.py --tasks hopper --setting paper= \
        --setting cf0.1=counterfactual_weight=0.1 --out runs/lab/representation-actions
    python lab/representation_actions.py --tasks hopper walker2d halfcheetah ant \
        --steps 15000 --setting cf0.1=counterfactual_weight=0.1

Each ``--setting NAME=FIELD=VALUE,FIELD=VALUE`` is a representation config (on top of the
small budget's k = 256, negatives from all states, ``--steps`` updates). The medium data is
collected once per task with ``--counterfactuals`` K next states per step under perturbed
actions (so every setting sees the same transitions; settings without
``counterfactual_weight`` ignore them). Every pre-training is a representation artifact
under ``--out`` and is reused on the next call.

Prints, per task and setting, the held-out diagnostics of :mod:`reprdice.evaluation.ranking`
on the auxiliary (medium) rows and on the expert rows: (c) next state against random
states, (a) the taken action against uniform actions and against the taken one plus 5 %,
20 % and 50 % noise, and (b) the swap test with the simulator's counterfactual next states.
The decision rules are on docs/results/representation.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

TASKS = ("hopper", "walker2d", "halfcheetah", "ant")
EXPERTS = {"ant": 3}
MEDIUM_FACTOR = 40
BASE = {"feature_dim": 256, "negatives": "all"}
COLUMNS = (("c", "ranking_accuracy"), ("a unif", "action_ranking_accuracy"),
           ("a 5%", "local_action_ranking_accuracy"), ("a 20%", "action_ranking_20"),
           ("a 50%", "action_ranking_50"), ("b", "swap_accuracy"))


def parse_setting(text: str) -> tuple[str, dict[str, str]]:
    name, _, rest = text.partition("=")
    if not name:
        raise ValueError(f"--setting {text!r}: give NAME=FIELD=VALUE,... (or NAME= for none)")
    fields = {}
    for item in filter(None, rest.split(",")):
        field, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--setting {text!r}: {item!r} is not FIELD=VALUE")
        fields[field] = value
    return name, fields


def pretrain_setting(task: str, fields: dict[str, str], steps: int, seed: int,
                     counterfactuals: int, directory: Path, medium_factor: int = MEDIUM_FACTOR,
                     expert_dataset: str | None = None):
    from reprdice.algos.base import load_imitation_data
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.config import from_dict
    from reprdice.data import load_dataset, save_dataset
    from reprdice.experts.collect import ensure_dataset
    from reprdice.training.pretraining import pretrain_into

    experts = EXPERTS.get(task, 1)
    episodes = medium_factor * experts
    medium = directory.parent.parent / "data" / f"{task}_medium_{episodes}ep_cf{counterfactuals}.npz"
    if not medium.exists():
        source = ensure_dataset(task, "medium", episodes=episodes, counterfactuals=counterfactuals)
        medium.parent.mkdir(parents=True, exist_ok=True)
        save_dataset(load_dataset(source), medium)
    data = load_imitation_data(task, experts, expert_dataset, aux_datasets=(str(medium),))
    config = from_dict(RepresentationConfig, {**BASE, "steps": steps, **fields})
    return pretrain_into(directory, data, config, seed, "cpu")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=["hopper"])
    parser.add_argument("--setting", action="append", default=[], metavar="NAME=FIELD=VALUE,...")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--counterfactuals", type=int, default=4)
    parser.add_argument("--medium-factor", type=int, default=MEDIUM_FACTOR,
                        help="medium trajectories per demonstration (the paper's 40)")
    parser.add_argument("--expert-dataset", default=None, help="default: the shipped expert's")
    parser.add_argument("--out", type=Path, default=Path("runs/lab/representation-actions"))
    args = parser.parse_args(argv)
    import torch
    torch.set_num_threads(1)
    try:
        settings = [parse_setting(s) for s in (args.setting or ["paper="])]
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    header = "| task | setting | rows | " + " | ".join(c for c, _ in COLUMNS) + " | s |"
    lines = [header, "|" + "---|" * (len(COLUMNS) + 4)]
    for task in args.tasks:
        for name, fields in settings:
            directory = args.out / task / f"{name}-{args.steps}-seed{args.seed}"
            started = time.perf_counter()
            representation = pretrain_setting(task, fields, args.steps, args.seed,
                                              args.counterfactuals, directory,
                                              args.medium_factor, args.expert_dataset)
            seconds = representation.provenance.get("wall_time_s", time.perf_counter() - started)
            diagnostics = representation.diagnostics
            for rows in ("auxiliary_", "expert_"):
                cells = [f"{diagnostics[f'repr/{rows}{key}']:.3f}"
                         if f"repr/{rows}{key}" in diagnostics else "-" for _, key in COLUMNS]
                lines.append(f"| {task} | {name} | {rows.rstrip('_')} | " + " | ".join(cells)
                             + f" | {seconds:.0f} |")
            print(lines[-2], lines[-1], sep="\n", flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

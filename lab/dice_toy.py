"""Question: how closely does each learner's action fit a known expert's, and how does a DICE
actor's fit move with its options (dual steps, update order, averaging), on a system small
enough to answer in minutes without a simulator?

    python lab/dice_toy.py                      # BC, ValueDICE and two of its options
    python lab/dice_toy.py valuedice valuedice:dual_steps=3:update_order=alternating
    python lab/dice_toy.py reprdice:representation.steps=2000:representation.feature_dim=256 \
        --steps 5000

The data is :mod:`reprdice.data.synthetic`'s noisy linear system (11 state and 3 action
dimensions, expert a = tanh(K s)): one expert episode of ``--expert-steps`` transitions to
imitate, like the MuJoCo experiments' one trajectory. Every ``--every`` updates the table
gets the mean squared error between the policy's mean action and the expert's on the
states of 5 held-out episodes, which no learner sees. Each run is ``ALGO`` or
``ALGO:FIELD=VALUE[:FIELD=VALUE...]`` with the algorithm's config fields, at their default
sizes otherwise; an algorithm that works on a representation (ReprValueDICE) pre-trains
one first, whose config fields are written ``representation.FIELD=VALUE``. Runs in
minutes on one thread.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

DEFAULT_RUNS = ("bc", "valuedice", "valuedice:dual_steps=5", "valuedice:actor_average=0.999")
HELD_OUT_EPISODES, HELD_OUT_STEPS = 5, 200
REPRESENTATION = "representation."  # the prefix of a representation config field in a run


@dataclass(frozen=True)
class RunSpec:
    label: str
    algo: str
    overrides: dict[str, str]
    representation_overrides: dict[str, str] = field(default_factory=dict)
    """Fields of the representation the learner pre-trains first (algorithms that use one)."""

    def representation_config(self) -> Any:
        from reprdice.algos.representation import RepresentationConfig
        from reprdice.config import from_dict

        return from_dict(RepresentationConfig, self.representation_overrides)


def parse_run(text: str) -> RunSpec:
    """``ALGO[:FIELD=VALUE:...]`` -> a RunSpec, checked against the algorithm's config and,
    for ``representation.FIELD``, the representation's (ValueError with the reason
    otherwise)."""
    from reprdice.algos import ALGORITHMS, get_algorithm, make_config

    algo, _, rest = text.partition(":")
    if algo not in ALGORITHMS:
        raise ValueError(f"{text}: unknown algorithm {algo!r} ({', '.join(ALGORITHMS)})")
    overrides, representation = {}, {}
    for item in filter(None, rest.split(":")):  # values may hold commas: hidden=32,32
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"{text}: expected FIELD=VALUE, got {item!r}")
        if name.startswith(REPRESENTATION):
            representation[name.removeprefix(REPRESENTATION)] = value
        else:
            overrides[name] = value
    if representation and not get_algorithm(algo).uses_representation:
        raise ValueError(f"{text}: {algo} pre-trains no representation")
    make_config(algo, overrides)  # unknown field or bad value: ValueError naming it
    spec = RunSpec(text, algo, overrides, representation)
    spec.representation_config()  # the same for the representation's fields
    return spec


def held_out_error(policy: Any, states: np.ndarray) -> float:
    from reprdice.data.synthetic import expert_action

    return float(np.mean((policy.act(states) - expert_action(states)) ** 2))


def run_one(spec: RunSpec, steps: int, every: int, seed: int, expert_steps: int
            ) -> tuple[list[float], float, float]:
    """(held-out MSE every ``every`` updates, the demonstrations' MSE at the end, seconds)."""
    import torch

    from reprdice.algos import make_config
    from reprdice.algos.base import ImitationData
    from reprdice.data.synthetic import linear_system_episodes
    from reprdice.training.loop import build_learner

    expert = linear_system_episodes(1, expert_steps, seed=seed, terminate_first=False)
    held_out = linear_system_episodes(HELD_OUT_EPISODES, HELD_OUT_STEPS, seed=seed + 1000,
                                      terminate_first=False)
    states = np.concatenate([held_out.episode(i)["observations"][:-1]
                             for i in range(held_out.num_episodes)])
    data = ImitationData("hopper", expert, None, {"expert_transitions": expert.num_transitions})
    learner = build_learner(spec.algo, data, make_config(spec.algo, spec.overrides), seed,
                            torch.device("cpu"),
                            representation_config=spec.representation_config())
    started = time.perf_counter()
    errors = []
    for step in range(1, steps + 1):
        learner.update(learner.next_batch())
        if step % every == 0:
            errors.append(held_out_error(learner.policy(), states))
    demos = held_out_error(learner.policy(), expert.episode(0)["observations"][:-1])
    return errors, demos, time.perf_counter() - started


def format_table(results: dict[str, tuple[list[float], float, float]], every: int) -> str:
    width = max(len(label) for label in results) + 2
    count = max(len(errors) for errors, _, _ in results.values())
    head = "run".ljust(width) + "".join(f"{(i + 1) * every:>9}" for i in range(count))
    lines = ["held-out action MSE against the expert, every "
             f"{every} updates (demonstrations' MSE at the end, seconds)", head, "-" * len(head)]
    for label, (errors, demos, seconds) in results.items():
        lines.append(label.ljust(width) + "".join(f"{e:>9.1e}" for e in errors)
                     + f"   ({demos:.1e}, {seconds:.0f} s)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="*", default=list(DEFAULT_RUNS),
                        help="ALGO or ALGO:FIELD=VALUE[:FIELD=VALUE] (default: "
                             + " ".join(DEFAULT_RUNS) + ")")
    parser.add_argument("--steps", type=int, default=10_000, help="updates per run")
    parser.add_argument("--every", type=int, default=1000, help="updates between measurements")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--expert-steps", type=int, default=1000,
                        help="transitions of the one expert episode")
    args = parser.parse_args(argv)
    if min(args.steps, args.every, args.expert_steps) < 1 or args.steps % args.every:
        parser.error("--steps, --every and --expert-steps must be positive, and --every "
                     "must divide --steps")
    try:
        specs = [parse_run(text) for text in args.runs]
    except ValueError as error:
        parser.error(str(error))
    import torch

    torch.set_num_threads(1)
    results = {}
    for spec in specs:
        results[spec.label] = run_one(spec, args.steps, args.every, args.seed, args.expert_steps)
        print(f"{spec.label}: {results[spec.label][0][-1]:.1e} after {args.steps} updates "
              f"({results[spec.label][2]:.0f} s)", flush=True)
    print()
    print(format_table(results, args.every))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())

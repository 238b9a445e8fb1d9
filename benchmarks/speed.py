"""Updates per second of pre-training, ReprValueDICE and ValueDICE at the paper's sizes
(k = 1024, hidden 256x2, batch 256), on 1 and 2 threads, against a float32 matmul measured in
the same run; then the seconds of the 20-episode evaluation of each MuJoCo task's shipped
expert, with the environments stepped as a batch against gymnasium's own per-environment
step in the same run.

    python benchmarks/speed.py [--threads 1 2] [--seconds 5] [--precision float32]
    python benchmarks/speed.py --algos --eval-tasks hopper ant --eval-rounds 3   # evaluation only

Data: one synthetic 1000-step episode shaped like Hopper (11 observation, 3 action
features); ReprValueDICE uses a random (untrained) representation, which costs the same.
FLOPs per update are counted, not estimated: every matrix product (forward, backward and the
gradient penalty's input gradient) is intercepted and its 2mnk added up.

Rows: the default configs; "pretrain (aux: ...)" is pre-training once auxiliary data is there
(expert negatives then need a pass of their own); "(s0 = next states)" rows use
``initial_states="next_states"`` (initial states from the batch's next states, reusing a');
the "reprdice (GP on ...)" row flips ``penalize_features`` (the default row penalises
what the config's default says); "(alternating)" rows use ``update_order="alternating"``
(the dual steps first, then the policy on a second pass); "(5 dual steps)" uses
``dual_steps=5`` (four dual-only steps on batches of their own before the joint one).
Under load, 2 threads collapse (each OpenMP barrier waits for a descheduled thread); the
2-thread rows only mean something on idle cores.

The columns:
  upd/s        wall-clock updates per second
  upd/cpu-s    updates per second of this process's CPU time divided by the thread count:
               what the run reaches on cores of its own. While other processes share the
               cores (other trainings, say), wall-clock rates are contaminated and this
               is the figure to compare
  GFLOP/upd    matrix-product FLOPs of one update
  GFLOP/s      GFLOP/upd x upd/cpu-s; 'matmul' is a float32 1024^3 matmul on the same clock,
               measured just before the row, and 'share' their ratio
  authors      the authors' PyTorch code, measured once on a 2-core CPU: updates per second
  x authors    upd/cpu-s over the authors' rate
  x norm.      the same ratio after scaling both by their matmul speed (ours measured here,
               theirs 120 / 200 GFLOP/s on 1 / 2 threads)
  3x needs     the share of 'matmul' that 3x the authors' rate would take at this row's
               FLOPs per update: above 100% no float32 code doing these products reaches it

The evaluation table (``--eval-tasks``; none with ``--eval-tasks`` alone): per task and
thread count, the median over ``--eval-rounds`` interleaved rounds of wall-clock and CPU
seconds (the whole process's CPU time, so the physics threads count) of the evaluation
protocol's episodes of the task's shipped expert (``reprdice.evaluation.protocol``'s seeds),
batched and through gymnasium's step ("gym step"), and the batched path's speed-up in CPU
seconds; both paths give the same returns, which it checks.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from reprdice.algos.base import ImitationData
from reprdice.algos.repr_valuedice import ReprValueDICE, ReprValueDICEConfig
from reprdice.algos.representation import RepresentationConfig, make_learner
from reprdice.algos.representation_artifact import Representation
from reprdice.algos.valuedice import ValueDICE, ValueDICEConfig
from reprdice.data import EpisodeDataset, Normalizer
from reprdice.evaluation.episodes import run_episodes
from reprdice.evaluation.protocol import EVAL_EPISODES, EVAL_SEED_OFFSET
from reprdice.experts import load_policy
from reprdice.nets import DynamicsRepresentation, flush_denormals

# The authors' code, measured once on a 2-core CPU at these sizes: updates/s on 1 and 2
# threads, and the float32 matmul speed of that machine (GFLOP/s), which "x norm." scales by.
AUTHORS = {"pretrain": {1: 36.5, 2: 50.0}, "reprdice": {1: 19.7, 2: 26.0},
           "valuedice": {1: 33.3, 2: 45.0}}
AUTHORS_MATMUL = {1: 120.0, 2: 200.0}
EVAL_TASKS = ("hopper", "walker2d", "halfcheetah", "ant")


class MatmulFlops(TorchDispatchMode):
    """Counts 2mnk for every matrix product dispatched while active (autograd included)."""

    def __init__(self) -> None:
        super().__init__()
        self.flops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.overloadpacket.__name__
        if name in ("mm", "addmm", "bmm", "baddbmm", "mv", "addmv", "dot"):
            a, b = args[-2], args[-1]
            if name in ("bmm", "baddbmm"):
                self.flops += 2 * a.shape[0] * a.shape[1] * a.shape[2] * b.shape[2]
            elif name in ("mv", "addmv"):
                self.flops += 2 * a.shape[0] * a.shape[1]
            elif name == "dot":
                self.flops += 2 * a.shape[0]
            else:
                self.flops += 2 * a.shape[0] * a.shape[1] * b.shape[1]
        return func(*args, **(kwargs or {}))


def matmul_gflops(size: int = 1024, repeats: int = 10) -> float:
    """float32 (size x size) @ (size x size) GFLOP per second of this process's CPU time,
    divided by the thread count: the same clock as upd/cpu-s."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    for _ in range(3):
        a @ b
    rates = []
    for _ in range(5):
        start = time.process_time()
        for _ in range(repeats):
            a @ b
        cpu = (time.process_time() - start) / torch.get_num_threads()
        rates.append(2 * size ** 3 * repeats / cpu / 1e9)
    return statistics.median(rates)


DEFAULT_PENALIZE = ReprValueDICEConfig().penalize_features
# The ReprValueDICE variant that is not the default: with or without phi^T omega in the
# gradient penalty.
FEATURE_PENALTY_ROW = ("reprdice (GP on f only)" if DEFAULT_PENALIZE
                       else "reprdice (GP on f + phi^T omega)")


def synthetic_data(steps: int = 1000, obs_dim: int = 11, act_dim: int = 3) -> ImitationData:
    rng = np.random.default_rng(0)
    episode = {"observations": rng.normal(size=(steps + 1, obs_dim)),
               "actions": np.tanh(rng.normal(size=(steps, act_dim))), "rewards": np.zeros(steps),
               "terminated": False, "truncated": True}
    return ImitationData("synthetic", EpisodeDataset.from_episodes([episode]))


def builders(k: int, hidden: tuple[int, ...], batch: int,
             precision: str = "float32") -> dict[str, Callable[[], object]]:
    data = synthetic_data()
    device = torch.device("cpu")

    def pretrain_learner(auxiliary: bool = False):
        config = RepresentationConfig(feature_dim=k, hidden=hidden, batch_size=batch,
                                      precision=precision)
        source = data if not auxiliary else ImitationData("synthetic", data.expert, data.expert)
        return make_learner(source, config, 0, device)

    def reprdice(**overrides):
        nets = DynamicsRepresentation(data.obs_dim + 1, data.act_dim, k, hidden)
        for p in nets.parameters():
            p.requires_grad_(False)
        normalizer = Normalizer.fit(data.expert.transitions(absorbing=True).observations,
                                    absorbing=True)
        representation = Representation(nets, normalizer, RepresentationConfig(feature_dim=k))
        config = ReprValueDICEConfig(actor_hidden=hidden, f_hidden=hidden, batch_size=batch,
                                     precision=precision, **overrides)
        return ReprValueDICE(config, data, representation, 0, device)

    def valuedice(**overrides):
        config = ValueDICEConfig(hidden=hidden, actor_hidden=hidden, batch_size=batch,
                                 precision=precision, **overrides)
        return ValueDICE.from_data(data, config, 0, device)

    return {"pretrain": pretrain_learner,
            "pretrain (aux: separate negatives)": lambda: pretrain_learner(auxiliary=True),
            "reprdice": reprdice,
            "reprdice (s0 = next states)": lambda: reprdice(initial_states="next_states"),
            FEATURE_PENALTY_ROW: lambda: reprdice(penalize_features=not DEFAULT_PENALIZE),
            "reprdice (alternating)": lambda: reprdice(update_order="alternating"),
            "valuedice": valuedice,
            "valuedice (s0 = next states)": lambda: valuedice(initial_states="next_states"),
            "valuedice (alternating)": lambda: valuedice(update_order="alternating"),
            "valuedice (5 dual steps)": lambda: valuedice(dual_steps=5)}


def measure(learner, seconds: float) -> tuple[float, float, float]:
    """(updates/s wall, updates per CPU second per thread, FLOPs per update)."""
    for _ in range(5):
        learner.update(learner.next_batch())
    counter = MatmulFlops()
    with counter:
        learner.update(learner.next_batch())
    updates, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        metrics = learner.update(learner.next_batch())
        updates += 1
    float(next(iter(metrics.values())))  # the one host sync, after the timed loop
    wall = time.perf_counter() - wall0
    cpu = (time.process_time() - cpu0) / torch.get_num_threads()
    return updates / wall, updates / cpu, float(counter.flops)


def evaluation_seconds(task: str, episodes: int, batched: bool) -> tuple[float, float, float]:
    """(wall seconds, CPU seconds, mean return) of the evaluation protocol's episodes of the
    shipped expert; ``batched=False`` steps each environment through gymnasium."""
    policy = load_policy(task, "expert")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    records = run_episodes(policy, task, episodes, seed=EVAL_SEED_OFFSET, batched=batched)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return wall, cpu, float(np.mean([r.episode_return for r in records]))


def evaluation_table(tasks: list[str], threads: list[int], episodes: int, rounds: int) -> None:
    header = (f"{'evaluation':12s} {'thr':>3s} {'episodes':>8s} {'batched s':>9s} {'cpu-s':>6s} "
              f"{'gym step s':>10s} {'cpu-s':>6s} {'speed-up':>8s} {'return':>9s}")
    print()
    print(header)
    print("-" * len(header))
    for count in threads:
        torch.set_num_threads(count)
        for task in tasks:
            timings: dict[bool, list[tuple[float, float, float]]] = {True: [], False: []}
            for _ in range(rounds):  # interleaved, so load drifts hit both paths alike
                for batched in (False, True):
                    timings[batched].append(evaluation_seconds(task, episodes, batched))
            returns = {r for runs in timings.values() for _, _, r in runs}
            if max(returns) - min(returns) > 1e-6 * max(1.0, abs(max(returns))):
                raise RuntimeError(f"{task}: batched and gymnasium returns differ: {returns}")
            wall, cpu = ({b: statistics.median(t[i] for t in timings[b]) for b in timings}
                         for i in (0, 1))
            print(f"{task:12s} {count:3d} {episodes:8d} {wall[True]:9.2f} {cpu[True]:6.2f} "
                  f"{wall[False]:10.2f} {cpu[False]:6.2f} {cpu[False] / cpu[True]:7.2f}x "
                  f"{timings[True][0][2]:9.1f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seconds", type=float, default=5.0, help="timed seconds per row")
    parser.add_argument("--feature-dim", type=int, default=1024)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--precision", nargs="+", default=["float32", "bfloat16"],
                        choices=["float32", "bfloat16"],
                        help="matrix-product precision(s) to measure (default both)")
    parser.add_argument("--algos", nargs="*", default=None,
                        help="subset of the rows, by name (default all; none when given alone)")
    parser.add_argument("--eval-tasks", nargs="*", default=list(EVAL_TASKS),
                        help="tasks whose evaluation is timed (default the four MuJoCo "
                             "tasks; none when given alone)")
    parser.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES)
    parser.add_argument("--eval-rounds", type=int, default=1,
                        help="interleaved rounds per evaluation row (the median is shown)")
    args = parser.parse_args(argv)
    tables = {p: builders(args.feature_dim, (args.hidden, args.hidden), args.batch, p)
              for p in args.precision}
    names = list(tables[args.precision[0]]) if args.algos is None else args.algos
    load = os.getloadavg()[0]
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, load average {load:.1f}; "
          f"k={args.feature_dim}, hidden {args.hidden}x2, batch {args.batch}")
    if load > 0.5:
        print("NOTE: other processes are using the CPUs (load average above); wall-clock "
              "rates are contaminated: compare 'x norm.' and upd/cpu-s, which account for it.")
    if names:
        update_table(args, tables, names)
    if args.eval_tasks:
        print(f"load average {os.getloadavg()[0]:.1f} before the evaluation rows")
        evaluation_table(args.eval_tasks, args.threads, args.eval_episodes, args.eval_rounds)
    return 0


def update_table(args: argparse.Namespace, tables: dict[str, dict[str, Callable[[], object]]],
                 names: list[str]) -> None:
    header = (f"{'algorithm':36s} {'precision':9s} {'thr':>3s} {'upd/s':>7s} {'upd/cpu-s':>9s} {'GFLOP/upd':>9s} "
              f"{'GFLOP/s':>7s} {'matmul':>7s} {'share':>6s} {'authors':>7s} {'x authors':>9s} "
              f"{'x norm.':>7s} {'3x needs':>8s}")
    print(header)
    print("-" * len(header))
    for threads in args.threads:
        torch.set_num_threads(threads)
        flush_denormals()  # as training does
        for name, precision in itertools.product(names, args.precision):
            matmul = matmul_gflops()
            rate, cpu_rate, flops = measure(tables[precision][name](), args.seconds)
            achieved = cpu_rate * flops / 1e9
            base = AUTHORS.get(name.split(" ")[0], {}).get(threads)
            ratio = f"{cpu_rate / base:9.2f}" if base else f"{'-':>9s}"
            normalised = (f"{(cpu_rate / matmul) / (base / AUTHORS_MATMUL[threads]):7.2f}"
                          if base else f"{'-':>7s}")
            needed = f"{3 * base * flops / 1e9 / matmul:8.0%}" if base else f"{'-':>8s}"
            print(f"{name:36s} {precision:9s} {threads:3d} {rate:7.1f} {cpu_rate:9.1f} "
                  f"{flops / 1e9:9.2f} {achieved:7.1f} {matmul:7.1f} {achieved / matmul:6.0%} "
                  f"{base if base else '-':>7} {ratio} {normalised} {needed}", flush=True)


if __name__ == "__main__":
    sys.exit(main())

"""Question: where along an episode does a trained policy depart from the expert it
imitates: at the start, or later on?

    python lab/diagnose_policy.py --task walker2d RUN_DIR [RUN_DIR ...]
    python lab/diagnose_policy.py --task hopper RUN_DIR --handover 0 10 100 --episodes 10

Two tables, one row per run directory (or policy file):

- **Action error by time step**: the mean squared error between the policy's mean action
  and the expert's recorded one on the held-out expert episodes (the ones after the
  imitated demonstrations, as training's ``eval/action_mse_held_out``), split by the step
  of the episode: its first state, steps 1-9, 10-49 and 50 on. A DICE learner sees an
  episode's first state only in its (1 - gamma)-weighted initial term, never as a next
  state; this shows what that costs. The same split on the demonstrations the run imitated
  follows: a policy that fits its demonstrations' start but not the held-out episodes'
  generalises badly there, rather than learning too little there.
- **Handover**: the normalised score when the shipped expert acts for the first K steps of
  each evaluation episode and the policy after, with the mean episode length. If a good
  start saves the episode, the policy fails at the start; if not, later.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

SPANS = ((0, 1, "t=0"), (1, 10, "t=1-9"), (10, 50, "t=10-49"), (50, None, "t>=50"))
MAX_EPISODES = 20  # one wave of evaluation environments, so the step count is shared


class HandoverPolicy:
    """The expert's actions for the first ``steps`` calls, then the policy's.

    The evaluation runs one wave of environments in lockstep (one ``act`` per step), so the
    number of calls is the step of every episode still running.
    """

    def __init__(self, expert, policy, steps: int) -> None:
        self.expert, self.policy, self.steps, self.calls = expert, policy, steps, 0
        self.act_dim = policy.act_dim

    def act(self, observations: np.ndarray, deterministic: bool = True, generator=None) -> np.ndarray:
        source = self.expert if self.calls < self.steps else self.policy
        self.calls += 1
        return source.act(observations, deterministic=deterministic, generator=generator)


def run_settings(run: Path) -> dict:
    """The ``run`` block of a run directory's config.json ({} for a bare policy file)."""
    config = run / "config.json"
    return json.loads(config.read_text())["run"] if config.is_file() else {}


def run_env_options(run: Path) -> dict | None:
    """The environment options a run trained with (None: the task's own)."""
    settings = run_settings(run)
    options = {name: settings[name] for name in ("dynamics", "max_episode_steps")
               if settings.get(name) is not None}
    # Run directories written before these were options of their own hold them together.
    return options or settings.get("env_options") or None


def expert_episodes(task: str, run: Path) -> tuple[list[dict[str, np.ndarray]],
                                                   list[dict[str, np.ndarray]]]:
    """(the expert episodes a run imitated, those it did not), as its training read them."""
    from reprdice.algos.base import load_imitation_data

    config = run_settings(run)
    data = load_imitation_data(task, int(config.get("expert_episodes", 1)),
                               config.get("expert_dataset"), env_options=run_env_options(run))
    imitated = [data.expert.episode(i) for i in range(data.expert.num_episodes)]
    if data.held_out is None:  # the run imitated every episode of its expert dataset
        return imitated, []
    return imitated, [data.held_out.episode(i) for i in range(data.held_out.num_episodes)]


def error_by_step(policy, episodes: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """Mean squared action error over each span of episode steps (pooled over episodes)."""
    errors: dict[str, list[np.ndarray]] = {label: [] for *_, label in SPANS}
    for episode in episodes:
        actions = episode["actions"]
        predicted = policy.act(episode["observations"][:len(actions)], deterministic=True)
        per_step = ((predicted - actions) ** 2).mean(-1)
        for start, stop, label in SPANS:
            if len(per_step) > start:
                errors[label].append(per_step[start:stop])
    return {label: float(np.concatenate(parts).mean()) if parts else float("nan")
            for label, parts in errors.items()}


def handover(task: str, policy, steps: int, episodes: int, env_options: dict | None) -> tuple[float, float]:
    """(normalised score or raw return, mean episode length) with the expert acting first."""
    from reprdice.evaluation.protocol import evaluate
    from reprdice.experts import load_policy

    expert = load_policy(task, "expert")
    result = evaluate(HandoverPolicy(expert, policy, steps), task, episodes=episodes,
                      env_options=env_options)
    score = result.normalized_score if result.normalized_score is not None else result.return_mean
    return float(score), float(np.mean(result.lengths))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run directories (or policy .pt files)")
    parser.add_argument("--task", required=True)
    parser.add_argument("--handover", type=int, nargs="*", default=[0, 5, 20, 50, 100],
                        metavar="K", help="expert steps before the policy takes over "
                                          "(default 0 5 20 50 100; none: skip the table)")
    parser.add_argument("--episodes", type=int, default=10,
                        help=f"evaluation episodes per handover, at most {MAX_EPISODES} (default 10)")
    args = parser.parse_args(argv)
    if not 1 <= args.episodes <= MAX_EPISODES:
        parser.error(f"--episodes must be between 1 and {MAX_EPISODES}")
    if any(k < 0 for k in args.handover):
        parser.error("--handover steps must be at least 0")

    import torch

    from reprdice import envs
    from reprdice.training.jobs import load_any_policy

    torch.set_num_threads(1)
    if args.task not in envs.names():
        parser.error(f"unknown task {args.task!r}; known: {', '.join(envs.names())}")
    policies = {}
    for run in args.runs:
        try:
            policies[run] = load_any_policy(args.task, run)
        except (FileNotFoundError, ValueError) as error:
            parser.error(str(error))
    width = max(len(run) for run in args.runs) + 2

    folders = {run: Path(run) if Path(run).is_dir() else Path(run).parent for run in args.runs}
    episodes = {run: expert_episodes(args.task, folders[run]) for run in args.runs}
    for which, title in ((1, "held-out expert episodes"), (0, "the demonstrations it imitated")):
        print(f"\naction MSE against the expert on {title}, by episode step ({args.task})")
        print(f"{'run':{width}s}" + "".join(f"{label:>10s}" for *_, label in SPANS))
        for run, policy in policies.items():
            if not episodes[run][which]:
                print(f"{run:{width}s}  - (it imitated every episode of its expert dataset)")
                continue
            errors = error_by_step(policy, episodes[run][which])
            print(f"{run:{width}s}" + "".join(f"{errors[label]:10.4f}" for *_, label in SPANS))

    if args.handover:
        print(f"\nnormalised score, or return where the task has none (mean episode length), "
              f"when the expert acts for the first K steps, "
              f"{args.episodes} episodes")
        print(f"{'run':{width}s}" + "".join(f"{'K=' + str(k):>16s}" for k in args.handover))
        for run, policy in policies.items():
            cells = []
            for k in args.handover:
                score, length = handover(args.task, policy, k, args.episodes,
                                         run_env_options(folders[run]))
                cells.append(f"{score:8.1f} ({length:4.0f})")
            print(f"{run:{width}s}" + "".join(f"{c:>16s}" for c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())

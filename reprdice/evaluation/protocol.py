"""The paper's evaluation protocol (Sec. 6): 20 episodes from random initial states with
the deterministic (mean) action; the return raw and normalised against the shipped
experts' returns, 100 (R - R_random) / (R_expert - R_random)
(:mod:`reprdice.evaluation.reference_returns`). Tasks with their own episode metrics (the
Go2 gait metrics) report them too, per episode and as mean and std."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from reprdice.evaluation.episodes import run_episodes
from reprdice.evaluation.reference_returns import normalized_score
from reprdice.policies import Policy

EVAL_EPISODES = 20
ACTION_ERROR_ROWS = 10_000
"""At most this many (state, action) rows, evenly spaced, enter :func:`action_error`."""
# Evaluation starts from seeds far from those of the shipped datasets (which start at 0),
# so a policy is never scored on the initial states it was trained on.
EVAL_SEED_OFFSET = 1_000_000


@dataclass(frozen=True)
class EvalResult:
    task: str
    episodes: int
    return_mean: float
    return_std: float
    returns: list[float]
    lengths: list[int]
    normalized_score: float | None
    """None when the task has no reference returns in the manifest."""
    metrics: dict[str, dict[str, float]] | None = None
    """Task metrics, name -> {mean, std} over episodes (None when the task has none)."""
    episode_metrics: list[dict[str, float]] | None = None
    """The task metrics of each episode."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarize_episodes(per_episode: Sequence[dict[str, float]],
                       keys: Sequence[str] | None = None) -> dict[str, dict[str, float]]:
    """metric -> {mean, std} over episodes, for the metrics every episode has (a metric some
    episodes lack, such as one measured only when an episode runs long enough, is left out).
    ``keys`` picks the metrics and their order; by default the first episode's. A 0/1
    metric's mean is its rate per episode (Go2's ``fell``: falls per episode)."""
    if not per_episode:
        raise ValueError("no episodes to summarise")
    names = list(per_episode[0]) if keys is None else list(keys)
    return {k: {"mean": float(np.mean([m[k] for m in per_episode])),
                "std": float(np.std([m[k] for m in per_episode]))}
            for k in names if all(k in m for m in per_episode)}


def evaluate(policy: Policy, task: str, episodes: int = EVAL_EPISODES, seed: int = 0,
             deterministic: bool = True, env_options: dict[str, Any] | None = None) -> EvalResult:
    """Score ``policy`` on ``task`` by the paper's protocol."""
    from reprdice import envs

    measure = envs.get_spec(task).episode_metrics
    per_episode: list[dict[str, float]] = []
    records = run_episodes(policy, task, episodes, seed=EVAL_SEED_OFFSET + seed,
                           deterministic=deterministic, env_options=env_options,
                           keep_infos=measure is not None,
                           on_episode=(lambda r: per_episode.append(measure(r)))
                           if measure is not None else None)
    returns = [r.episode_return for r in records]
    mean = float(np.mean(returns))
    summary = summarize_episodes(per_episode) if per_episode else None
    return EvalResult(task=task, episodes=episodes, return_mean=mean,
                      return_std=float(np.std(returns)), returns=returns,
                      lengths=[r.length for r in records],
                      normalized_score=normalized_score(task, mean),
                      metrics=summary, episode_metrics=per_episode or None)


def action_error(policy: Policy, observations: np.ndarray, actions: np.ndarray,
                 max_rows: int = ACTION_ERROR_ROWS) -> float:
    """Mean over rows and action dimensions of (pi(s) - a)^2, pi's deterministic action.

    On the demonstrations this is how closely a policy fits what it imitates; on held-out
    expert episodes, how closely it matches the expert where it was not trained, which no
    return measures directly (a policy that stands still can score well on Ant). Beyond
    ``max_rows`` rows an evenly spaced subset is used, so the cost stays bounded.
    """
    if len(observations) != len(actions):
        raise ValueError(f"{len(observations)} observations but {len(actions)} actions")
    if len(actions) == 0:
        raise ValueError("action_error needs at least one row")
    if len(actions) > max_rows:
        rows = np.linspace(0, len(actions) - 1, max_rows).round().astype(int)
        observations, actions = observations[rows], actions[rows]
    predicted = policy.act(observations, deterministic=True)
    return float(np.mean((predicted - np.asarray(actions, dtype=np.float32)) ** 2))

"""The batched episode runner: many episodes of one policy, the policy called once per
time step (evaluation and data collection; :mod:`reprdice.evaluation.recording` keeps one
episode with its simulator state instead).

Episode ``i`` starts from ``env.reset(seed=seed + i)`` and stochastic actions come from one
seeded generator, so the same arguments give the same episodes, bit for bit. Environments
step in this process (a MuJoCo step costs microseconds; the policy call is what batching
saves).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from reprdice import envs
from reprdice.policies import Policy


@dataclass
class EpisodeRecord:
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool
    truncated: bool
    infos: list[dict[str, Any]] | None = None

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())

    @property
    def length(self) -> int:
        return len(self.actions)

    def as_dict(self) -> dict[str, Any]:
        return {"observations": self.observations, "actions": self.actions,
                "rewards": self.rewards, "terminated": self.terminated,
                "truncated": self.truncated}


def run_episodes(policy: Policy, task: str, episodes: int, seed: int,
                 deterministic: bool = True, num_envs: int = 20,
                 env_options: dict[str, Any] | None = None,
                 on_episode: Callable[[EpisodeRecord], None] | None = None,
                 keep_infos: bool = False) -> list[EpisodeRecord]:
    """Run ``episodes`` full episodes, ``num_envs`` at a time; returns them in order."""
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    generator = torch.Generator().manual_seed(seed)
    pool = [envs.make(task, **(env_options or {})) for _ in range(min(num_envs, episodes))]
    records: list[EpisodeRecord] = []
    try:
        for wave_start in range(0, episodes, len(pool)):
            wave = list(range(wave_start, min(wave_start + len(pool), episodes)))
            records += _run_wave(policy, pool[:len(wave)], [seed + i for i in wave],
                                 deterministic, generator, on_episode, keep_infos)
    finally:
        for env in pool:
            env.close()
    return records


def _run_wave(policy: Policy, pool: list, seeds: list[int], deterministic: bool,
              generator: torch.Generator, on_episode, keep_infos: bool) -> list[EpisodeRecord]:
    observations: list[list[np.ndarray]] = []
    for env, episode_seed in zip(pool, seeds):
        obs, _ = env.reset(seed=episode_seed)
        env.action_space.seed(episode_seed)
        observations.append([np.asarray(obs, np.float32)])
    actions: list[list[np.ndarray]] = [[] for _ in pool]
    rewards: list[list[float]] = [[] for _ in pool]
    infos: list[list[dict]] = [[] for _ in pool]
    finished: list[tuple[bool, bool] | None] = [None] * len(pool)
    while any(f is None for f in finished):
        active = [i for i, f in enumerate(finished) if f is None]
        batch = np.stack([observations[i][-1] for i in active])
        chosen = policy.act(batch, deterministic=deterministic, generator=generator)
        for row, i in enumerate(active):
            obs, reward, terminated, truncated, info = pool[i].step(chosen[row])
            observations[i].append(np.asarray(obs, np.float32))
            actions[i].append(chosen[row])
            rewards[i].append(float(reward))
            if keep_infos:
                infos[i].append(info)
            if terminated or truncated:
                finished[i] = (bool(terminated), bool(truncated))
    records = []
    for i in range(len(pool)):
        terminated, truncated = finished[i]  # type: ignore[misc]
        record = EpisodeRecord(np.stack(observations[i]), np.stack(actions[i]).astype(np.float32),
                               np.asarray(rewards[i], np.float32), terminated, truncated,
                               infos[i] if keep_infos else None)
        if on_episode is not None:
            on_episode(record)
        records.append(record)
    return records

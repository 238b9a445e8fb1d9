"""The batched episode runner: many episodes of one policy, the policy called once per
time step (evaluation and data collection; :mod:`reprdice.evaluation.recording` keeps one
episode with its simulator state instead).

Episode ``i`` starts from ``env.reset(seed=seed + i)`` and stochastic actions come from one
seeded generator, so the same arguments give the same episodes, bit for bit. Environments
step in this process. The MuJoCo locomotion tasks step as one batch
(:class:`reprdice.envs.mujoco_batch.MujocoBatch`: the physics per environment, gymnasium's
observations, rewards and terminations computed for the batch at once); other tasks, and
runs that keep the step infos, go through each environment's own ``step``. Both give the
same episodes.

``record_states=True`` also keeps each episode's simulator state at every observation row
(:mod:`reprdice.envs.replay`), read from whichever of the two steps the episode; reading it
changes nothing, so the episodes are the same with and without it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from reprdice import envs
from reprdice.envs.mujoco_batch import BatchStep, MujocoBatch, can_batch
from reprdice.envs.replay import get_state
from reprdice.policies import Policy


@dataclass
class EpisodeRecord:
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool
    truncated: bool
    infos: list[dict[str, Any]] | None = None
    simulator_states: np.ndarray | None = None
    """(T+1, state_size) float64, the simulator state at every observation, when recorded."""

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())

    @property
    def length(self) -> int:
        return len(self.actions)

    def as_dict(self) -> dict[str, Any]:
        episode = {"observations": self.observations, "actions": self.actions,
                   "rewards": self.rewards, "terminated": self.terminated,
                   "truncated": self.truncated}
        if self.simulator_states is not None:
            episode["simulator_states"] = self.simulator_states
        return episode


class _EachEnvironment:
    """The pool stepped one environment at a time through gymnasium's ``step``, keeping
    the infos; the same ``reset``/``step`` as :class:`MujocoBatch`."""

    def __init__(self, pool: Sequence, keep_infos: bool) -> None:
        self.pool, self.keep_infos = list(pool), keep_infos
        self.infos: list[list[dict]] = [[] for _ in self.pool]

    def reset(self, rows: Sequence[int], seeds: Sequence[int]) -> np.ndarray:
        observations = []
        for row, seed in zip(rows, seeds):
            obs, _ = self.pool[row].reset(seed=seed)
            self.pool[row].action_space.seed(seed)
            self.infos[row] = []
            observations.append(np.asarray(obs))
        return np.stack(observations)

    def step(self, rows: Sequence[int], actions: np.ndarray) -> BatchStep:
        results = []
        for row, action in zip(rows, actions):
            obs, reward, terminated, truncated, info = self.pool[row].step(action)
            if self.keep_infos:
                self.infos[row].append(info)
            results.append((np.asarray(obs), float(reward), bool(terminated), bool(truncated)))
        observations, rewards, terminated, truncated = zip(*results)
        return BatchStep(np.stack(observations), np.asarray(rewards), np.asarray(terminated),
                         np.asarray(truncated))

    def states(self, rows: Sequence[int]) -> np.ndarray:
        return np.stack([get_state(self.pool[row]) for row in rows])

    def close(self) -> None:
        pass


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    # A policy call on at most num_envs rows gains nothing from more threads, and idle
    # OpenMP threads spin on the cores the physics threads need.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def run_episodes(policy: Policy, task: str, episodes: int, seed: int,
                 deterministic: bool = True, num_envs: int = 20,
                 env_options: dict[str, Any] | None = None,
                 on_episode: Callable[[EpisodeRecord], None] | None = None,
                 keep_infos: bool = False, batched: bool = True,
                 threads: int | None = None,
                 record_states: bool = False) -> list[EpisodeRecord]:
    """Run ``episodes`` full episodes, ``num_envs`` at a time; returns them in order.

    ``batched=False`` steps every environment through gymnasium's own ``step`` even where
    the task can step as a batch (the reference the batch is tested against). ``threads``
    is how many threads advance the batch's physics (default ``torch.get_num_threads()``,
    the process's compute budget); the policy runs on one torch thread meanwhile, so the
    episodes do not depend on the thread count. ``record_states``: keep every episode's
    simulator states (:attr:`EpisodeRecord.simulator_states`).
    """
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    threads = torch.get_num_threads() if threads is None else threads
    generator = torch.Generator().manual_seed(seed)
    pool = [envs.make(task, **(env_options or {})) for _ in range(min(num_envs, episodes))]
    if batched and not keep_infos and can_batch(pool):
        stepper: MujocoBatch | _EachEnvironment = MujocoBatch(pool, threads=threads)
    else:
        stepper = _EachEnvironment(pool, keep_infos)
    records: list[EpisodeRecord] = []
    try:
        with _one_torch_thread():
            for wave_start in range(0, episodes, len(pool)):
                wave = list(range(wave_start, min(wave_start + len(pool), episodes)))
                records += _run_wave(policy, stepper, [seed + i for i in wave], deterministic,
                                     generator, on_episode, keep_infos, record_states)
    finally:
        stepper.close()
        for env in pool:
            env.close()
    return records


def _run_wave(policy: Policy, stepper: MujocoBatch | _EachEnvironment, seeds: list[int],
              deterministic: bool, generator: torch.Generator, on_episode,
              keep_infos: bool, record_states: bool = False) -> list[EpisodeRecord]:
    """One episode in each of the first ``len(seeds)`` environments, all stepped together;
    the policy sees the unfinished ones, in order."""
    count = len(seeds)
    first = stepper.reset(range(count), seeds).astype(np.float32)
    observations: list[list[np.ndarray]] = [[first[i]] for i in range(count)]
    actions: list[list[np.ndarray]] = [[] for _ in range(count)]
    rewards: list[list[np.ndarray]] = [[] for _ in range(count)]
    states: list[list[np.ndarray]] = ([[state] for state in stepper.states(range(count))]
                                      if record_states else [[] for _ in range(count)])
    finished: list[tuple[bool, bool] | None] = [None] * count
    active = list(range(count))
    while active:
        batch = np.stack([observations[i][-1] for i in active])
        chosen = policy.act(batch, deterministic=deterministic, generator=generator)
        step = stepper.step(active, chosen)
        next_observations = step.observations.astype(np.float32)
        step_rewards = step.rewards.astype(np.float32)
        step_states = stepper.states(active) if record_states else None
        for row, i in enumerate(active):
            observations[i].append(next_observations[row])
            if step_states is not None:
                states[i].append(step_states[row])
            actions[i].append(chosen[row])
            rewards[i].append(step_rewards[row])
            if step.terminated[row] or step.truncated[row]:
                finished[i] = (bool(step.terminated[row]), bool(step.truncated[row]))
        active = [i for i in active if finished[i] is None]
    records = []
    for i in range(count):
        terminated, truncated = finished[i]  # type: ignore[misc]
        infos = stepper.infos[i] if keep_infos else None  # type: ignore[union-attr]
        record = EpisodeRecord(np.stack(observations[i]), np.stack(actions[i]).astype(np.float32),
                               np.asarray(rewards[i], np.float32), terminated, truncated, infos,
                               np.stack(states[i]) if record_states else None)
        if on_episode is not None:
            on_episode(record)
        records.append(record)
    return records

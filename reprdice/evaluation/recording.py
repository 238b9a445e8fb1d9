"""Recorded episodes that replay without the simulator: one format for every task.

A rollout file (``reprdice-rollout-v1``, compressed npz) holds what playback needs::

    task          str
    qpos          (T+1, nq)  simulator positions before each action and after the last
    qvel          (T+1, nv)
    observations  (T+1, obs_dim)
    actions       (T, act_dim)
    rewards       (T,)
    dt            float      simulated seconds between two recorded states
    terminated    bool       the episode ended in a true termination
    seed          int        of ``reset(seed=...)``

plus task-specific extras: an environment that defines ``rollout_frame(info) -> dict`` adds
one array per returned key (stacked over the T+1 frames, e.g. the Go2 feet's contacts), and
one that defines ``rollout_metadata() -> dict`` adds constant fields (e.g. the Go2 model's
MJCF, so a user's own model replays). Readers that do not know an extra ignore it.

Recording steps one environment directly (not the batched runner of
:mod:`reprdice.evaluation.episodes`), so the simulator's own state is what is kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reprdice.data.io import atomic_write

ROLLOUT_FORMAT = "reprdice-rollout-v1"


@dataclass
class Rollout:
    task: str
    qpos: np.ndarray
    qvel: np.ndarray
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dt: float
    terminated: bool
    seed: int
    extras: dict[str, Any] = field(default_factory=dict)
    """Task-specific arrays and constants (see the module docstring)."""

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())

    def __getattr__(self, name: str) -> Any:
        # Extras read like fields (rollout.foot_contact); only called when normal lookup fails.
        extras = self.__dict__.get("extras", {})
        if name in extras:
            return extras[name]
        raise AttributeError(f"{type(self).__name__} has no field or extra {name!r}")

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically: on any error nothing is left at ``path``."""
        core = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extras"}
        clash = set(core) & set(self.extras) | ({"format"} & set(self.extras))
        if clash:
            raise ValueError(f"rollout extras may not reuse field names: {sorted(clash)}")
        arrays = {**core, **self.extras, "format": ROLLOUT_FORMAT}

        def write(tmp: Path) -> None:
            # Through a handle: given a path not ending in .npz, numpy would append one.
            with open(tmp, "wb") as handle:
                np.savez_compressed(handle, **arrays)

        return atomic_write(path, write)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Rollout":
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise ValueError(f"{path}: not a reprdice rollout ({error})") from None
        with data:
            if "format" not in data or str(data["format"]) != ROLLOUT_FORMAT:
                raise ValueError(f"{path}: not a reprdice rollout (format {ROLLOUT_FORMAT} expected)")
            values = {name: (data[name] if data[name].ndim else data[name].item())
                      for name in data.files if name != "format"}
        core = {f.name for f in fields(cls) if f.name != "extras"}
        missing = core - set(values)
        if missing:
            raise ValueError(f"{path}: rollout lacks {', '.join(sorted(missing))}")
        rollout = cls(**{name: values.pop(name) for name in core}, extras=values)
        rollout.task, rollout.dt = str(rollout.task), float(rollout.dt)
        rollout.terminated, rollout.seed = bool(rollout.terminated), int(rollout.seed)
        return rollout


def _time_limit(env: Any) -> int:
    if env.spec is not None and env.spec.max_episode_steps is not None:
        return int(env.spec.max_episode_steps)
    limit = getattr(env.unwrapped, "max_episode_steps", None)
    if limit is None:
        raise ValueError(f"{env.unwrapped}: no time limit; pass max_steps")
    return int(limit)


def record_rollout(policy: Any, task: str, seed: int = 0, max_steps: int | None = None,
                   deterministic: bool = True,
                   env_options: dict[str, Any] | None = None) -> Rollout:
    """One episode of ``policy`` (anything with ``act(obs_batch, deterministic, generator)``)
    from ``reset(seed=seed)``, keeping the simulator state of every step; at most
    ``max_steps`` actions (default: the task's time limit)."""
    from reprdice import envs

    env = envs.make(task, **(env_options or {}))
    sim = env.unwrapped
    frame_extras = getattr(sim, "rollout_frame", None)
    generator = torch.Generator().manual_seed(seed)
    try:
        obs, info = env.reset(seed=seed)
        env.action_space.seed(seed)
        qpos, qvel = [sim.data.qpos.copy()], [sim.data.qvel.copy()]
        frames = [frame_extras(info)] if frame_extras else []
        observations, actions, rewards = [np.asarray(obs, np.float32)], [], []
        terminated = False
        limit = max_steps if max_steps is not None else _time_limit(env)
        for _ in range(limit):
            action = policy.act(observations[-1][None], deterministic=deterministic,
                                generator=generator)[0]
            obs, reward, terminated, truncated, info = env.step(action)
            qpos.append(sim.data.qpos.copy())
            qvel.append(sim.data.qvel.copy())
            if frame_extras:
                frames.append(frame_extras(info))
            observations.append(np.asarray(obs, np.float32))
            actions.append(np.asarray(action, np.float32))
            rewards.append(float(reward))
            if terminated or truncated:
                break
        extras: dict[str, Any] = {}
        if frames:
            extras.update({key: np.stack([np.asarray(f[key]) for f in frames]) for key in frames[0]})
        if hasattr(sim, "rollout_metadata"):
            extras.update(sim.rollout_metadata())
        return Rollout(task=task, qpos=np.stack(qpos), qvel=np.stack(qvel),
                       observations=np.stack(observations),
                       actions=np.stack(actions).astype(np.float32),
                       rewards=np.asarray(rewards, np.float32), dt=float(sim.dt),
                       terminated=bool(terminated), seed=seed, extras=extras)
    finally:
        env.close()

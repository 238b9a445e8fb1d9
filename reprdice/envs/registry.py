"""A small registry of tasks keyed by reprdice's own short names."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym


@dataclass(frozen=True)
class TaskSpec:
    """What reprdice needs to know about a task.

    ``factory(**options)`` returns a fresh gymnasium environment whose actions lie in
    [-1, 1]^act_dim and that keeps ``terminated`` and ``truncated`` apart.
    """

    name: str
    """Short name used on the command line (``hopper``)."""
    factory: Callable[..., gym.Env]
    """Builds one environment; keyword options are task specific."""
    obs_dim: int
    """Length of the flat observation vector."""
    act_dim: int
    """Length of the action vector."""
    max_episode_steps: int = 1000
    """Time limit after which an episode is truncated (not terminated)."""
    family: str = "mujoco"
    """Group of tasks sharing a simulator (``mujoco``, ``go2``)."""
    description: str = ""
    options: dict[str, Any] = field(default_factory=dict)
    """Default options passed to ``factory``; ``make`` overrides them per call."""
    episode_metrics: Callable[[Any], dict[str, float]] | None = None
    """Task-specific metrics of one episode (an ``EpisodeRecord`` kept with its step
    infos), which evaluation reports beside the return; None for none."""
    gym_id: str | None = None
    """The gymnasium environment id the task is built on (``Hopper-v5``), which importers
    compare with the env id a dataset records; None for tasks of reprdice's own."""


_REGISTRY: dict[str, TaskSpec] = {}


def register(spec: TaskSpec) -> None:
    """Add a task; registering the same name twice is an error."""
    if spec.name in _REGISTRY:
        raise ValueError(f"task {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec


def names() -> list[str]:
    """Registered task names, sorted."""
    return sorted(_REGISTRY)


def get_spec(name: str) -> TaskSpec:
    """The spec of a registered task, or a ValueError listing the known ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(names())}") from None


def make(name: str, **options: Any) -> gym.Env:
    """Build one environment of a registered task."""
    spec = get_spec(name)
    return spec.factory(**{**spec.options, **options})


def make_vector(name: str, num_envs: int, **options: Any) -> gym.vector.VectorEnv:
    """``num_envs`` copies of a task stepped in lock-step in this process.

    Synchronous on purpose: a MuJoCo step costs microseconds, so worker processes would
    cost more in pickling than they save. (Evaluation of the plain MuJoCo tasks steps MuJoCo
    directly, :mod:`reprdice.envs.mujoco_batch`, without gymnasium's per-step overhead.)
    """
    return gym.vector.SyncVectorEnv(
        [lambda: make(name, **options) for _ in range(num_envs)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )

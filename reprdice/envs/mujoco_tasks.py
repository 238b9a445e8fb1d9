"""The four MuJoCo locomotion tasks of the paper, over gymnasium v5."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from reprdice.envs.registry import TaskSpec, register


class UnitActionWrapper(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Exposes actions in [-1, 1] and maps them affinely onto the env's own bounds.

    It records its constructor arguments, so ``env.spec`` names it and ``env.spec.make()``
    (gymnasium's ``check_env``, vector environments) rebuilds the wrapped task.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        box = env.action_space
        assert isinstance(box, gym.spaces.Box)
        self._low = box.low.astype(np.float64)
        self._high = box.high.astype(np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=box.shape, dtype=np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        unit = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        return self._low + (unit + 1.0) * 0.5 * (self._high - self._low)


def _forward_mujoco_warning(message: str) -> None:
    # gymnasium's HalfCheetah XML uses 'settotalmass', which MuJoCo 3.4+ flags as deprecated
    # on every compile; it is harmless and not the user's to fix, so only it is dropped.
    if "settotalmass" not in message:
        warnings.warn(f"MuJoCo: {message.strip()}", RuntimeWarning, stacklevel=2)


mujoco.set_mju_user_warning(_forward_mujoco_warning)


def _mujoco_factory(gym_id: str, fixed_kwargs: dict[str, Any]):
    def factory(render_mode: str | None = None, width: int = 480, height: int = 480,
                **kwargs: Any) -> gym.Env:
        extra = {"width": width, "height": height} if render_mode else {}
        env = gym.make(gym_id, render_mode=render_mode, **fixed_kwargs, **extra, **kwargs)
        return UnitActionWrapper(env)

    return factory


_MUJOCO = {
    # name: (gymnasium id, fixed kwargs, obs dim, act dim)
    "halfcheetah": ("HalfCheetah-v5", {}, 17, 6),
    "hopper": ("Hopper-v5", {}, 11, 3),
    "walker2d": ("Walker2d-v5", {}, 17, 6),
    # The paper's Ant has no contact forces in its observation: 27 numbers.
    "ant": ("Ant-v5", {"include_cfrc_ext_in_observation": False}, 27, 8),
}

for _name, (_gym_id, _kwargs, _obs_dim, _act_dim) in _MUJOCO.items():
    register(TaskSpec(
        name=_name,
        factory=_mujoco_factory(_gym_id, _kwargs),
        obs_dim=_obs_dim,
        act_dim=_act_dim,
        max_episode_steps=1000,
        family="mujoco",
        description=f"gymnasium {_gym_id}" + (" without contact forces" if _kwargs else ""),
        gym_id=_gym_id,
    ))

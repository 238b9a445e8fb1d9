"""Simulator states: read them from an environment, restore them, and replay one step from
many of them at once.

A simulator state is one float64 vector per observation row that holds everything the
task's next step depends on, so that restoring it and stepping under the recorded action
gives the recorded next observation bit for bit:

* MuJoCo locomotion tasks (gymnasium v5): MuJoCo's integration state,
  :data:`~reprdice.envs.mujoco_batch.SIMULATOR_STATE` (time, qpos, qvel, warm start, ...).
  gymnasium keeps nothing else a step reads (its time limit only truncates).
* Go2 tasks: the same MuJoCo state followed by what :class:`~reprdice.envs.go2.env.Go2Env`
  keeps in Python (:data:`GO2_EXTRAS`): the step count, the held joint targets, the motor
  lag's torques, the previous action, the command loop's filters, the target command and
  when it next changes, and the environment's generator (its sensor noise on the "real"
  dynamics and the random commands of the medium data). A replayed step therefore draws
  the noise and commands the recorded step drew.

MuJoCo's dynamics are deterministic, so a replay depends only on the state and the action,
never on an episode's seed: :func:`replay` is what counterfactual next states (the next
state under another action from the same recorded state) are computed with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from reprdice.envs.go2.env import Go2Env
from reprdice.envs.mujoco_batch import SIMULATOR_STATE, MujocoBatch, can_batch, read_state
from reprdice.envs.registry import get_spec, make

STATE_FAMILIES = ("mujoco", "go2")
"""Task families whose simulator state can be recorded and replayed."""

GO2_EXTRAS: tuple[tuple[str, int], ...] = (
    ("steps", 1), ("joint_targets", 12), ("applied_torques", 12), ("last_action", 12),
    ("task_command", 3), ("next_command_change", 1), ("sent_command", 3),
    ("eased_command", 3), ("heading_reference", 1), ("filtered_velocity", 2),
    ("velocity_trim", 2), ("generator", 10))
"""What follows the MuJoCo state in a Go2 simulator state, in order, with each part's
length. ``next_command_change`` is inf without random commands; ``generator`` is the PCG64
state and increment as four 32-bit words each (exact in float64), then its buffered
32-bit draw flag and value."""

_GO2_EXTRA_SIZE = sum(size for _, size in GO2_EXTRAS)


def supports_states(task: str) -> bool:
    """Whether ``task``'s simulator state can be recorded and replayed."""
    return get_spec(task).family in STATE_FAMILIES


def _base(env: gym.Env) -> Any:
    base = env.unwrapped
    if isinstance(base, (Go2Env, MujocoEnv)):
        return base
    raise ValueError(f"{type(base).__name__} is not a MuJoCo task whose simulator state "
                     f"reprdice can record (families: {', '.join(STATE_FAMILIES)})")


def state_size(env: gym.Env) -> int:
    """Length of ``env``'s simulator state vector."""
    base = _base(env)
    size = mujoco.mj_stateSize(base.model, SIMULATOR_STATE)
    return size + _GO2_EXTRA_SIZE if isinstance(base, Go2Env) else size


def get_state(env: gym.Env) -> np.ndarray:
    """``env``'s simulator state, (state_size,) float64; reading it changes nothing."""
    base = _base(env)
    physics = read_state(base.model, base.data)
    if isinstance(base, Go2Env):
        return np.concatenate([physics, _go2_extras(base)])
    return physics


def set_state(env: gym.Env, state: np.ndarray) -> None:
    """Restore a state :func:`get_state` read (from this task, with the same options)."""
    base = _base(env)
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (state_size(env),):
        raise ValueError(f"a simulator state of {type(base).__name__} has {state_size(env)} "
                         f"numbers, got shape {state.shape}")
    physics = mujoco.mj_stateSize(base.model, SIMULATOR_STATE)
    mujoco.mj_setState(base.model, base.data, np.ascontiguousarray(state[:physics]),
                       SIMULATOR_STATE)
    if isinstance(base, Go2Env):
        _set_go2_extras(base, state[physics:])


def _go2_extras(env: Go2Env) -> np.ndarray:
    loop = env.loop
    parts = (env._steps, env._target, env._applied, env._last_action, env.task_command,
             env._next_command_change, loop.sent, loop._eased, loop.heading_ref,
             loop._filtered, loop._trim, _generator_words(env.np_random))
    return np.concatenate([np.asarray(part, dtype=np.float64).reshape(-1) for part in parts])


def _set_go2_extras(env: Go2Env, extras: np.ndarray) -> None:
    bounds = np.cumsum([0] + [size for _, size in GO2_EXTRAS])
    part = {name: extras[a:b].copy() for (name, _), a, b in zip(GO2_EXTRAS, bounds, bounds[1:])}
    env._steps = int(part["steps"][0])
    env._target, env._applied = part["joint_targets"], part["applied_torques"]
    env._last_action, env.task_command = part["last_action"], part["task_command"]
    env._next_command_change = float(part["next_command_change"][0])
    loop = env.loop
    loop.sent, loop._eased = part["sent_command"], part["eased_command"]
    loop.heading_ref = float(part["heading_reference"][0])
    loop._filtered, loop._trim = part["filtered_velocity"], part["velocity_trim"]
    _set_generator_words(env.np_random, part["generator"])


def _generator_words(generator: np.random.Generator) -> np.ndarray:
    state = generator.bit_generator.state
    if state["bit_generator"] != "PCG64":
        raise ValueError(f"cannot record a {state['bit_generator']} generator's state")
    words = [(value >> (32 * i)) & 0xFFFFFFFF
             for value in (state["state"]["state"], state["state"]["inc"]) for i in range(4)]
    return np.array(words + [state["has_uint32"], state["uinteger"]], dtype=np.float64)


def _set_generator_words(generator: np.random.Generator, words: np.ndarray) -> None:
    values = [int(w) for w in words]

    def join(chunk: list[int]) -> int:
        return sum(word << (32 * i) for i, word in enumerate(chunk))

    generator.bit_generator.state = {
        "bit_generator": "PCG64",
        "state": {"state": join(values[0:4]), "inc": join(values[4:8])},
        "has_uint32": values[8], "uinteger": values[9]}


@dataclass
class ReplayStep:
    """What one replayed step gives, arrays shaped as the actions were (less the last axis)."""

    observations: np.ndarray
    """(..., obs_dim) float64: the next observations."""
    terminated: np.ndarray
    """(...) bool: whether the step ended the episode (a fall)."""


class Replayer:
    """One step from many recorded simulator states, on environments of its own.

    For repeated calls (e.g. one per episode of a dataset) the environments are built once.
    The plain MuJoCo tasks replay as a batch (:meth:`MujocoBatch.replay`, the physics split
    over ``threads``); other tasks (Go2) step one restored environment at a time.
    """

    def __init__(self, task: str, env_options: dict[str, Any] | None = None,
                 threads: int = 1) -> None:
        if not supports_states(task):
            raise ValueError(f"task {task}: simulator states apply to the "
                             f"{', '.join(STATE_FAMILIES)} task families")
        self.task = task
        self.pool = [make(task, **(env_options or {})) for _ in range(max(1, int(threads)))]
        self.batch = MujocoBatch(self.pool, threads=len(self.pool)) if can_batch(self.pool) \
            else None
        if self.batch is None:
            for env in self.pool[1:]:
                env.close()
            self.pool = self.pool[:1]
            # gymnasium's wrappers refuse a step before the first reset; the state set
            # before every step makes what reset drew irrelevant.
            self.pool[0].reset(seed=0)
        self.state_size = state_size(self.pool[0])
        self._physics_size = mujoco.mj_stateSize(_base(self.pool[0]).model, SIMULATOR_STATE)
        self.act_dim = get_spec(task).act_dim

    def __call__(self, states: np.ndarray, actions: np.ndarray) -> ReplayStep:
        """Next observations from ``states`` (N, state_size) under ``actions``: (N, act_dim),
        one action per state, or (N, K, act_dim), K actions from each state; actions in the
        task's [-1, 1] convention."""
        states = np.asarray(states, dtype=np.float64)
        actions = np.asarray(actions)
        if states.ndim != 2 or states.shape[1] != self.state_size:
            raise ValueError(f"simulator states of {self.task} are (N, {self.state_size}), "
                             f"got shape {states.shape}")
        if actions.ndim not in (2, 3) or len(actions) != len(states) \
                or actions.shape[-1] != self.act_dim:
            raise ValueError(f"actions must be (N, {self.act_dim}) or (N, K, {self.act_dim}) "
                             f"for N = {len(states)} states, got shape {actions.shape}")
        # The Go2's extras may hold inf (no command change pending); MuJoCo's part may not.
        if not np.isfinite(states[:, :self._physics_size]).all():
            raise ValueError("simulator states contain NaN or inf values (rows without a "
                             "recorded state cannot be replayed)")
        per_state = 1 if actions.ndim == 2 else actions.shape[1]
        flat = actions.reshape(-1, self.act_dim)
        state_rows = np.repeat(np.arange(len(states)), per_state)
        if self.batch is not None:
            observations, terminated = self.batch.replay(states, flat, state_rows)
        else:
            observations, terminated = self._one_by_one(states, flat, state_rows)
        lead = actions.shape[:-1]
        return ReplayStep(observations.reshape(*lead, -1), terminated.reshape(lead))

    def _one_by_one(self, states: np.ndarray, actions: np.ndarray,
                    state_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = self.pool[0]
        observations, terminated = [], []
        for action, row in zip(actions, state_rows):
            set_state(env, states[row])
            obs, _, ended, _, _ = env.step(action)
            observations.append(np.asarray(obs, dtype=np.float64))
            terminated.append(bool(ended))
        return np.stack(observations), np.asarray(terminated, dtype=bool)

    def close(self) -> None:
        if self.batch is not None:
            self.batch.close()
        for env in self.pool:
            env.close()

    def __enter__(self) -> "Replayer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def replay(task: str, states: np.ndarray, actions: np.ndarray,
           env_options: dict[str, Any] | None = None, threads: int = 1) -> ReplayStep:
    """The next observations (and terminations) ``task`` gives from each simulator state
    under its action(s); see :meth:`Replayer.__call__` for the shapes. ``env_options``
    must be those the states were recorded with (the Go2's dynamics, random commands)."""
    with Replayer(task, env_options, threads) as replayer:
        return replayer(states, actions)


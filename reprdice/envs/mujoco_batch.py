"""The MuJoCo locomotion tasks stepped as a batch, with gymnasium v5's results.

:class:`MujocoBatch` holds the gymnasium environments of one task and steps them together:
each environment's physics is advanced by MuJoCo directly (``mj_step`` then
``mj_rnePostConstraint``, as gymnasium's ``do_simulation`` does), and the observations,
rewards, terminations and truncations of Hopper-, Walker2d-, HalfCheetah- and Ant-v5 are
computed for the whole batch at once from the stacked ``qpos``/``qvel``. Resets still go
through gymnasium, so initial states are gymnasium's own. The physics is the same
computation on the same data as gymnasium's step, so trajectories are identical; what
this leaves out is the per-environment Python that gymnasium runs around it (health
checks, reward terms, info dicts, wrapper calls).

With ``threads > 1`` the physics of the batch is split over a thread pool: MuJoCo releases
the GIL while it steps, and each environment only ever touches its own ``MjData``.

The batch also reads each environment's simulator state (:data:`SIMULATOR_STATE`, for
datasets that keep it) and replays one step from many recorded states
(:meth:`MujocoBatch.replay`, behind :mod:`reprdice.envs.replay`).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.ant_v5 import AntEnv
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

from reprdice.envs.mujoco_tasks import UnitActionWrapper

# Wrappers that change no value a step returns (beyond the time limit, handled here): an
# environment wrapped in anything else is not batched.
_NEUTRAL_WRAPPERS = (OrderEnforcing, PassiveEnvChecker)
_TASKS = (HopperEnv, Walker2dEnv, HalfCheetahEnv, AntEnv)

SIMULATOR_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
"""The part of ``MjData`` a recorded simulator state holds: everything ``mj_step`` reads
(time, qpos, qvel, actuator activations, the constraint solver's warm start, controls,
applied forces, mocap poses, equality flags, user data, plugin state), so that restoring
it with ``mj_setState`` and stepping gives the recorded next state bit for bit. The warm
start matters: the solver stops at a tolerance, so it ends where it started from."""


def read_state(model: mujoco.MjModel, data: mujoco.MjData,
               out: np.ndarray | None = None) -> np.ndarray:
    """``data``'s :data:`SIMULATOR_STATE` as float64 (into ``out`` where given)."""
    if out is None:
        out = np.empty(mujoco.mj_stateSize(model, SIMULATOR_STATE))
    mujoco.mj_getState(model, data, out, SIMULATOR_STATE)
    return out


@dataclass
class BatchStep:
    """One step of the stepped rows: arrays over those rows, in their order."""

    observations: np.ndarray
    """(rows, obs_dim) float64, as gymnasium returns them."""
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


def _unwrap(env: gym.Env) -> tuple[gym.Env, UnitActionWrapper | None, int | None]:
    """(base environment, action wrapper, time limit), or a None wrapper where an unknown
    wrapper sits in the stack."""
    action_wrapper, limit = None, None
    while isinstance(env, gym.Wrapper):
        if isinstance(env, UnitActionWrapper) and action_wrapper is None:
            action_wrapper = env
        elif isinstance(env, TimeLimit) and limit is None:
            limit = env._max_episode_steps
        elif not isinstance(env, _NEUTRAL_WRAPPERS):
            return env, None, None
        env = env.env
    return env, action_wrapper, limit


def can_batch(pool: Sequence[gym.Env]) -> bool:
    """Whether :class:`MujocoBatch` reproduces these environments' steps: the same
    Hopper/Walker2d/HalfCheetah/Ant-v5 class behind reprdice's action wrapper and a time
    limit, and no renderer to drive."""
    if not pool:
        return False
    kinds = set()
    for env in pool:
        base, action_wrapper, limit = _unwrap(env)
        if (action_wrapper is None or limit is None or type(base) not in _TASKS
                or base.render_mode is not None):
            return False
        kinds.add(type(base))
    return len(kinds) == 1


class MujocoBatch:
    """Reset and step a pool of one MuJoCo locomotion task's environments together."""

    def __init__(self, pool: Sequence[gym.Env], threads: int = 1) -> None:
        if not can_batch(pool):
            raise ValueError("MujocoBatch needs environments of one gymnasium v5 locomotion "
                             "task behind UnitActionWrapper and a time limit")
        self.pool = list(pool)
        unwrapped = [_unwrap(env) for env in self.pool]
        self.bases = [base for base, _, _ in unwrapped]
        action_wrapper = unwrapped[0][1]
        self.max_episode_steps = unwrapped[0][2]
        self._low, self._high = action_wrapper._low, action_wrapper._high
        self.task = self.bases[0]
        self.models = [base.model for base in self.bases]
        self.datas = [base.data for base in self.bases]
        self.elapsed = np.zeros(len(self.pool), dtype=np.int64)
        self.threads = max(1, min(int(threads), len(self.pool)))
        # The calling thread advances a share of the batch too, so the pool has one thread fewer.
        self._executor = ThreadPoolExecutor(self.threads - 1) if self.threads > 1 else None
        if isinstance(self.task, AntEnv):
            self._main_body = self.task.model.body(self.task._main_body).id
        self.state_size = mujoco.mj_stateSize(self.models[0], SIMULATOR_STATE)

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None

    def reset(self, rows: Sequence[int], seeds: Sequence[int]) -> np.ndarray:
        """gymnasium's ``reset(seed=...)`` of each row's environment (action space seeded
        too); their first observations, (rows, obs_dim) float64."""
        observations = []
        for row, seed in zip(rows, seeds):
            obs, _ = self.pool[row].reset(seed=seed)
            self.pool[row].action_space.seed(seed)
            self.elapsed[row] = 0
            observations.append(obs)
        return np.stack(observations)

    def states(self, rows: Sequence[int]) -> np.ndarray:
        """The simulator states of the environments ``rows``, (rows, state_size) float64."""
        rows = list(rows)
        out = np.empty((len(rows), self.state_size))
        for i, row in enumerate(rows):
            read_state(self.models[row], self.datas[row], out[i])
        return out

    def _controls(self, actions: np.ndarray) -> np.ndarray:
        # UnitActionWrapper.action, for all rows at once (elementwise, so the same numbers).
        unit = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        return self._low + (unit + 1.0) * 0.5 * (self._high - self._low)

    def step(self, rows: Sequence[int], actions: np.ndarray) -> BatchStep:
        """Apply ``actions`` (rows, act_dim) in [-1, 1] to the environments ``rows``."""
        rows = list(rows)
        controls = self._controls(actions)
        ant = isinstance(self.task, AntEnv)
        before = (np.stack([self.datas[r].xpos[self._main_body, :2] for r in rows]) if ant
                  else np.array([self.datas[r].qpos[0] for r in rows]))
        self._simulate(rows, controls)
        qpos = np.stack([self.datas[r].qpos for r in rows])
        qvel = np.stack([self.datas[r].qvel for r in rows])
        self.elapsed[rows] += 1
        truncated = self.elapsed[rows] >= self.max_episode_steps
        if ant:
            after = np.stack([self.datas[r].xpos[self._main_body, :2] for r in rows])
            forces = np.stack([self.datas[r].cfrc_ext for r in rows])
            observations, rewards, terminated = self._ant(qpos, qvel, after, before, forces,
                                                          controls)
        else:
            observations, rewards, terminated = self._planar(qpos, qvel, qpos[:, 0], before,
                                                             controls)
        return BatchStep(observations, rewards, terminated, truncated)

    def replay(self, states: np.ndarray, actions: np.ndarray,
               state_rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One step from recorded states: action ``m`` (M, act_dim, in [-1, 1]) is applied to
        ``states[state_rows[m]]`` (default: row ``m``), states as :meth:`states` reads them.
        Returns the next observations (M, obs_dim) float64 and whether each terminated.

        The pool's own environments do the stepping, so an episode running on them is lost.
        """
        states = np.asarray(states, dtype=np.float64)
        controls = self._controls(actions)
        count = len(controls)
        state_rows = np.arange(count) if state_rows is None else np.asarray(state_rows)
        qpos = np.empty((count, self.models[0].nq))
        qvel = np.empty((count, self.models[0].nv))
        ant = isinstance(self.task, AntEnv)
        forces = np.empty((count, *self.datas[0].cfrc_ext.shape)) if ant else None

        def advance(worker: int, chunk: range) -> None:
            model, data = self.models[worker], self.datas[worker]
            for k in chunk:
                mujoco.mj_setState(model, data, states[state_rows[k]], SIMULATOR_STATE)
                self._advance(model, data, controls[k])
                qpos[k], qvel[k] = data.qpos, data.qvel
                if forces is not None:
                    forces[k] = data.cfrc_ext

        self._in_chunks(count, advance)
        # The step's rewards need positions before the step; they are not asked for here.
        if ant:
            xy = np.zeros((count, 2))
            observations, _, terminated = self._ant(qpos, qvel, xy, xy, forces, controls)
        else:
            observations, _, terminated = self._planar(qpos, qvel, qpos[:, 0], qpos[:, 0],
                                                       controls)
        return observations, np.asarray(terminated, dtype=bool)

    def _advance(self, model: mujoco.MjModel, data: mujoco.MjData, control: np.ndarray) -> None:
        # gymnasium's do_simulation: frame_skip physics steps, then the contact forces.
        data.ctrl[:] = control
        mujoco.mj_step(model, data, nstep=self.task.frame_skip)
        mujoco.mj_rnePostConstraint(model, data)

    def _simulate(self, rows: list[int], controls: np.ndarray) -> None:
        def advance(_worker: int, chunk: range) -> None:
            for k in chunk:
                self._advance(self.models[rows[k]], self.datas[rows[k]], controls[k])

        self._in_chunks(len(rows), advance)

    def _in_chunks(self, count: int, advance) -> None:
        """``advance(worker, chunk)`` over ``range(count)`` split in contiguous chunks, one
        per thread; chunk ``j`` is worker ``j`` (< threads <= the pool's size)."""
        if self._executor is None or count < 2:
            advance(0, range(count))
            return
        bounds = np.linspace(0, count, min(self.threads, count) + 1).astype(int)
        chunks = [range(a, b) for a, b in zip(bounds, bounds[1:])]
        # This thread advances the first chunk itself rather than wait idle for the pool.
        others = [self._executor.submit(advance, j, chunk)
                  for j, chunk in enumerate(chunks) if j > 0]
        advance(0, chunks[0])
        for future in others:
            future.result()

    def _control_cost(self, controls: np.ndarray) -> np.ndarray:
        return self.task._ctrl_cost_weight * np.sum(np.square(controls), axis=1)

    def _planar(self, qpos: np.ndarray, qvel: np.ndarray, x_after: np.ndarray,
                x_before: np.ndarray, controls: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hopper, Walker2d and HalfCheetah v5: forward progress of qpos[0]."""
        task = self.task
        x_velocity = (x_after - x_before) / task.dt
        position = qpos[:, 1:] if task._exclude_current_positions_from_observation else qpos
        cheetah = isinstance(task, HalfCheetahEnv)
        velocity = qvel if cheetah else np.clip(qvel, -10, 10)
        observations = np.concatenate((position, velocity), axis=1)
        forward_reward = task._forward_reward_weight * x_velocity
        if cheetah:
            rewards = forward_reward - self._control_cost(controls)
            return observations, rewards, np.zeros(len(qpos), dtype=bool)
        z, angle = qpos[:, 1], qpos[:, 2]
        min_z, max_z = task._healthy_z_range
        min_angle, max_angle = task._healthy_angle_range
        healthy = (min_z < z) & (z < max_z) & (min_angle < angle) & (angle < max_angle)
        if isinstance(task, HopperEnv):
            state = np.concatenate((qpos, qvel), axis=1)[:, 2:]
            min_state, max_state = task._healthy_state_range
            healthy &= np.all((min_state < state) & (state < max_state), axis=1)
        rewards = (forward_reward + healthy * task._healthy_reward) - self._control_cost(controls)
        return observations, rewards, ~healthy & task._terminate_when_unhealthy

    def _ant(self, qpos: np.ndarray, qvel: np.ndarray, xy_after: np.ndarray,
             xy_before: np.ndarray, forces: np.ndarray, controls: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ant v5: forward progress of the main body's x, contact forces clipped."""
        task = self.task
        x_velocity = ((xy_after - xy_before) / task.dt)[:, 0]
        contact_forces = np.clip(forces, *task._contact_force_range)
        parts = [qpos[:, 2:] if task._exclude_current_positions_from_observation else qpos, qvel]
        if task._include_cfrc_ext_in_observation:
            parts.append(contact_forces[:, 1:].reshape(len(qpos), -1))
        observations = np.concatenate(parts, axis=1)
        min_z, max_z = task._healthy_z_range
        healthy = (np.isfinite(np.concatenate((qpos, qvel), axis=1)).all(axis=1)
                   & (min_z <= qpos[:, 2]) & (qpos[:, 2] <= max_z))
        # Summed over one contiguous row per environment, in the order gymnasium sums.
        contact_cost = task._contact_cost_weight * np.sum(
            np.square(contact_forces.reshape(len(qpos), -1)), axis=1)
        rewards = ((x_velocity * task._forward_reward_weight + healthy * task._healthy_reward)
                   - (self._control_cost(controls) + contact_cost))
        return observations, rewards, ~healthy & task._terminate_when_unhealthy

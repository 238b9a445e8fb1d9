"""A Go2 walking environment: velocity commands in, joint position targets out, 50 Hz.

Each ``step`` takes 12 numbers in [-1, 1] (legs FR, FL, RR, RL; hip, thigh, calf), maps
them to joint targets ``q_default + action * ACTION_RANGE``, and runs 8 physics steps of
2.5 ms with a PD loop ``tau = s (kp (q_target - q) - kd qdot)`` (motor strength ``s``),
clipped to the motor limits and passed through the motors' first-order lag, after the
actuation latency of the chosen :mod:`dynamics <reprdice.envs.go2.dynamics>`.

The observation is the 45-number layout of the legged-gym family of Go2 policies, which
the stock controller reads as it is::

    [0:3]   base angular velocity, body frame, x 0.25       (gyroscope)
    [3:6]   gravity direction in the body frame              (unit vector)
    [6:9]   velocity command (vx, vy m/s in the heading frame, wz rad/s), as the command
            loop sends it
    [9:21]  joint positions minus the default pose (rad)
    [21:33] joint velocities x 0.05
    [33:45] the previous action, in [-1, 1]

With ``gait_clock_ticks=T`` (``go2-trot``: the cycle of its trot controller) two more
numbers follow, a gait clock::

    [45:47] sin, cos of 2 pi k / T, k control ticks since reset

The trot-in-place controller (:mod:`reprdice.envs.go2.trot`) steps to that clock, so a
memoryless imitator sees the phase the expert acts on. The ONNX policy of the other tasks
has no clock and reads the first 45 numbers. On the "real" dynamics the sensed parts carry
noise; the previous action and the clock, the robot's own software state, are exact.

**The command loop** plays the operator with a joystick, the way the Go2's sport mode
wraps its locomotion policy: the command eases toward the task's target (at most 0.01 m/s
and 0.02 rad/s per tick), an integral trim on the low-passed measured velocity
removes steady speed error, and a heading hold steers yaw toward the heading the target
yaw rate implies (the policy alone drifts off heading). Imitators see the same command
the expert saw. ``command_loop=False`` sends the target unchanged.

Reward (reported, not used by imitation): ``exp(-|v_xy - c_xy|^2 / 0.25) + 0.5
exp(-(w_z - c_z)^2 / 0.25)`` against the task's target ``c``. An episode terminates when the
robot falls (trunk tilted past 60 degrees, trunk below 15 cm, or the trunk or a thigh
touching the floor) and is truncated after ``max_episode_steps`` (1000: 20 s).

``info`` of every step carries what gait metrics and playback need: ``qpos``,
``foot_contact`` and ``foot_force`` (normal force per foot, N), ``base_height``,
``body_velocity`` (vx, vy, wz as a command means them), ``target_command`` and ``fell``.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from reprdice.envs.go2.dynamics import Dynamics, apply_dynamics, get_dynamics
from reprdice.envs.go2.model import (FOOT_GEOMS, JOINT_NAMES, LEGS, TRUNK, ModelSource,
                                     build_spec, resolve_source)

CONTROL_DT = 0.02
OBS_DIM, ACT_DIM = 45, 12
"""The observation without a gait clock; :data:`CLOCK_DIM` more with one."""
CLOCK_DIM = 2
CLOCK = slice(OBS_DIM, OBS_DIM + CLOCK_DIM)


def observation_size(gait_clock_ticks: int) -> int:
    """Numbers in the observation of a Go2Env made with ``gait_clock_ticks``."""
    return OBS_DIM + (CLOCK_DIM if gait_clock_ticks else 0)


DEFAULT_POSE = np.array([0.0, 0.8, -1.5] * 4)
"""The controller's nominal standing pose (hip, thigh, calf per leg)."""
ACTION_RANGE = np.array([1.0, 1.0, 1.6] * 4)
"""Joint-target offset (rad) that an action of +-1 asks for; wide enough for every target
the stock controller sends while walking."""
ANGULAR_VELOCITY_SCALE = 0.25
JOINT_VELOCITY_SCALE = 0.05
COMMAND_SLEW = np.array([0.01, 0.01, 0.02])
"""Largest change of the sent command per tick: an operator easing the stick in at
0.5 m/s^2 and 1 rad/s^2. Faster ramps (0.05 m/s per tick) make the controller stumble on
the "real" dynamics about once in sixty starts."""
FALL_TILT_COS = 0.5
FALL_HEIGHT = 0.15

RANDOM_COMMAND_LOW = np.array([-0.5, -0.3, -1.0])
RANDOM_COMMAND_HIGH = np.array([1.0, 0.3, 1.0])
RANDOM_COMMAND_PERIOD = 4.0
"""With ``random_commands``, a new target is drawn every this many seconds."""


class CommandLoop:
    """The operator: slew limit, integral speed trim and heading hold around a target."""

    filter_tau = 0.3
    """Low-pass time constant of the measured velocity (s)."""
    trim_gain = np.array([1.0, 1.0])
    trim_limit = np.array([0.3, 0.2])
    heading_gain = 1.5
    """Yaw-rate command per radian of heading error."""
    heading_limit = 0.5

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.reset(0.0)

    def reset(self, heading: float) -> None:
        self.sent = np.zeros(3)
        self._eased = np.zeros(3)
        self.heading_ref = heading
        self._filtered = np.zeros(2)
        self._trim = np.zeros(2)

    def update(self, target: np.ndarray, measured: np.ndarray, heading: float,
               dt: float) -> np.ndarray:
        """The command to send this tick, from the target and the measured (vx, vy, wz)."""
        if not self.enabled:
            self.sent = np.asarray(target, dtype=np.float64).copy()
            return self.sent
        eased = self._eased + np.clip(target - self._eased, -COMMAND_SLEW, COMMAND_SLEW)
        self._eased = eased
        self._filtered += dt / (self.filter_tau + dt) * (measured[:2] - self._filtered)
        self._trim = np.clip(self._trim + self.trim_gain * (eased[:2] - self._filtered) * dt,
                             -self.trim_limit, self.trim_limit)
        self.heading_ref += eased[2] * dt
        error = math.remainder(self.heading_ref - heading, math.tau)
        yaw = eased[2] + np.clip(self.heading_gain * error, -self.heading_limit,
                                 self.heading_limit)
        self.sent = np.array([eased[0] + self._trim[0], eased[1] + self._trim[1], yaw])
        return self.sent


@functools.lru_cache(maxsize=8)
def compiled_model(source: ModelSource, dynamics: Dynamics) -> tuple[mujoco.MjModel, str]:
    """The Go2 of ``source`` under ``dynamics`` and its MJCF text, compiled once per
    process: environments only read the model, so a batch of them shares one (each has
    its own MjData)."""
    spec = build_spec(source)
    apply_dynamics(spec, dynamics)
    model = spec.compile()
    return model, spec.to_xml()


def projected_gravity(quat_wxyz: np.ndarray) -> np.ndarray:
    """The world's down direction in the body frame, from the trunk's quaternion."""
    w, x, y, z = quat_wxyz
    return np.array([2 * (w * y - x * z), -2 * (w * x + y * z), -(1 - 2 * (x * x + y * y))])


class Go2Env(gym.Env):
    """The Go2 tracking one velocity command; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(1 / CONTROL_DT)}

    def __init__(self, command: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 dynamics: str | Dynamics = "sim", model_path: str | None = None,
                 model_source: str = "auto", max_episode_steps: int = 1000,
                 command_loop: bool = True, random_commands: bool = False,
                 gait_clock_ticks: int = 0, render_mode: str | None = None, width: int = 480,
                 height: int = 480) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}")
        self.dynamics = get_dynamics(dynamics)
        self.source: ModelSource = resolve_source(model_path, model_source)
        self.model, self.model_xml = compiled_model(self.source, self.dynamics)
        self.data = mujoco.MjData(self.model)
        self.task_command = np.asarray(command, dtype=np.float64)
        self.random_commands = random_commands
        self.max_episode_steps = max_episode_steps
        self.render_mode, self._size, self._renderer = render_mode, (height, width), None
        if gait_clock_ticks < 0:
            raise ValueError(f"gait_clock_ticks must be >= 0 (0: no clock), "
                             f"got {gait_clock_ticks}")
        self.gait_clock_ticks = int(gait_clock_ticks)

        model = self.model
        joints = [model.joint(name).id for name in JOINT_NAMES]
        self._qpos_index = model.jnt_qposadr[joints]
        self._dof_index = model.jnt_dofadr[joints]
        actuator_of = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        self._actuators = np.array([actuator_of[j] for j in joints])
        strength = self.dynamics.motor_strength
        self._torque_limit = model.actuator_ctrlrange[self._actuators, 1] * strength
        self._trunk = model.body(TRUNK).id
        self._feet = np.array([model.geom(name).id for name in FOOT_GEOMS])
        self._foot_of_geom = {int(g): i for i, g in enumerate(self._feet)}
        self._floor = model.geom("floor").id
        # Bodies whose contact with the floor is a fall: the trunk and the thighs.
        self._fall_bodies = {self._trunk} | {model.body(f"{leg}_thigh").id for leg in LEGS}
        self._substeps = int(round(CONTROL_DT / model.opt.timestep))
        self._lag = (1.0 if self.dynamics.actuator_tau <= 0 else
                     model.opt.timestep / (self.dynamics.actuator_tau + model.opt.timestep))
        if self.dynamics.latency_steps > self._substeps:
            raise ValueError("actuation latency longer than one control period is not supported")

        self.loop = CommandLoop(enabled=command_loop)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.obs_dim,),
                                                dtype=np.float32)
        self._steps = 0
        self._target = DEFAULT_POSE.copy()
        self._applied = np.zeros(ACT_DIM)
        self._last_action = np.zeros(ACT_DIM)
        self._next_command_change = math.inf

    @property
    def obs_dim(self) -> int:
        return observation_size(self.gait_clock_ticks)

    @property
    def dt(self) -> float:
        """Simulated seconds per ``step`` (as gymnasium's MuJoCo envs name it)."""
        return CONTROL_DT

    # ------------------------------------------------------------------ state helpers
    def heading(self) -> float:
        rotation = self.data.xmat[self._trunk].reshape(3, 3)
        return math.atan2(rotation[1, 0], rotation[0, 0])

    def body_velocity(self) -> np.ndarray:
        """(vx, vy) in the heading frame and the yaw rate, as a command means them."""
        linear = self.data.qvel[0:3]
        rotation = self.data.xmat[self._trunk].reshape(3, 3)
        c, s = math.cos(self.heading()), math.sin(self.heading())
        yaw_rate = (rotation @ self.data.qvel[3:6])[2]
        return np.array([c * linear[0] + s * linear[1], -s * linear[0] + c * linear[1], yaw_rate])

    def foot_contacts(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """Which feet touch the floor, their normal forces (N), and whether a body whose
        contact with the floor means a fall touches it.

        A foot touches when its sphere reaches the floor (distance <= 0): at reset, before
        any physics step, the feet touch but carry no force yet.
        """
        touching = np.zeros(len(self._feet), dtype=bool)
        forces = np.zeros(len(self._feet))
        fall_contact = False
        wrench = np.zeros(6)
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            geoms = (int(contact.geom1), int(contact.geom2))
            if self._floor not in geoms:
                continue
            other = geoms[1] if geoms[0] == self._floor else geoms[0]
            foot = self._foot_of_geom.get(other)
            if foot is not None:
                mujoco.mj_contactForce(self.model, self.data, i, wrench)
                forces[foot] += abs(wrench[0])
                touching[foot] |= contact.dist <= 0.0
            elif int(self.model.geom_bodyid[other]) in self._fall_bodies:
                fall_contact = True
        return touching, forces, fall_contact

    def _observation(self) -> np.ndarray:
        noise = self.dynamics.observation_noise
        rng = self.np_random
        angular = self.data.qvel[3:6].copy()
        gravity = projected_gravity(self.data.qpos[3:7])
        joints = self.data.qpos[self._qpos_index] - DEFAULT_POSE
        velocities = self.data.qvel[self._dof_index].copy()
        if noise.any:
            angular += rng.normal(0.0, noise.angular_velocity, 3)
            gravity += rng.normal(0.0, noise.gravity, 3)
            joints += rng.normal(0.0, noise.joint_position, ACT_DIM)
            velocities += rng.normal(0.0, noise.joint_velocity, ACT_DIM)
        parts = [angular * ANGULAR_VELOCITY_SCALE, gravity, self.loop.sent, joints,
                 velocities * JOINT_VELOCITY_SCALE, self._last_action]
        if self.gait_clock_ticks:
            phase = 2 * math.pi * (self._steps % self.gait_clock_ticks) / self.gait_clock_ticks
            parts.append(np.array([math.sin(phase), math.cos(phase)]))
        return np.concatenate(parts).astype(np.float32)

    def _info(self, fell: bool, touching: np.ndarray, forces: np.ndarray) -> dict[str, Any]:
        return {"qpos": self.data.qpos.copy(), "time": self._steps * CONTROL_DT,
                "foot_force": forces, "foot_contact": touching,
                "base_height": float(self.data.qpos[2]),
                "body_velocity": self.body_velocity(),
                "target_command": self.task_command.copy(), "fell": fell}

    # ------------------------------------------------------------------ playback
    def rollout_frame(self, info: dict[str, Any]) -> dict[str, Any]:
        """Per-frame extras of a recorded rollout (:mod:`reprdice.evaluation.recording`):
        seconds since reset, the feet's contacts (bool, FOOT_GEOMS order) and normal forces
        (N)."""
        return {"time": info["time"], "foot_contact": info["foot_contact"],
                "foot_force": info["foot_force"]}

    def rollout_metadata(self) -> dict[str, Any]:
        """Constant extras of a recorded rollout: what replays it on the same model."""
        return {"foot_names": np.array(FOOT_GEOMS), "joint_names": np.array(JOINT_NAMES),
                "dynamics": self.dynamics.name, "model_source": self.source.kind,
                "model_path": str(self.source.path) if self.source.path else "",
                "model_xml": self.model_xml}

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        yaw = rng.uniform(-math.pi, math.pi)
        data.qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        data.qpos[self._qpos_index] = DEFAULT_POSE + rng.uniform(-0.05, 0.05, ACT_DIM)
        data.qpos[2] = 0.5
        mujoco.mj_forward(model, data)
        # Stand the feet on the floor: lower the trunk by the lowest foot's clearance.
        lowest = min(data.geom_xpos[g][2] - model.geom_size[g][0] for g in self._feet)
        data.qpos[2] -= lowest
        mujoco.mj_forward(model, data)
        if options and "command" in options:
            self.task_command = np.asarray(options["command"], dtype=np.float64)
        self._next_command_change = math.inf
        if self.random_commands:
            self._draw_command()
        self._steps = 0
        self._target = data.qpos[self._qpos_index].copy()
        self._applied = np.zeros(ACT_DIM)
        self._last_action = np.zeros(ACT_DIM)
        self.loop.reset(self.heading())
        self.loop.update(self.task_command, self.body_velocity(), self.heading(), CONTROL_DT)
        touching, forces, _ = self.foot_contacts()
        return self._observation(), self._info(False, touching, forces)

    def _simulate(self, target: np.ndarray, substeps: int) -> None:
        """``substeps`` physics steps of the PD loop toward ``target`` joint positions."""
        model, data, dyn = self.model, self.data, self.dynamics
        latency = dyn.latency_steps
        for substep in range(substeps):
            # Until the latency has passed the drivers still hold the previous targets.
            held = self._target if substep < latency else target
            error = held - data.qpos[self._qpos_index]
            torque = dyn.motor_strength * (dyn.kp * error - dyn.kd * data.qvel[self._dof_index])
            torque = np.clip(torque, -self._torque_limit, self._torque_limit)
            self._applied += self._lag * (torque - self._applied)
            data.ctrl[self._actuators] = self._applied
            mujoco.mj_step(model, data)
        self._target = target

    def _draw_command(self) -> None:
        self.task_command = self.np_random.uniform(RANDOM_COMMAND_LOW, RANDOM_COMMAND_HIGH)
        self._next_command_change = self._steps * CONTROL_DT + RANDOM_COMMAND_PERIOD

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(ACT_DIM), -1.0, 1.0)
        target = DEFAULT_POSE + action * ACTION_RANGE
        self._simulate(target, self._substeps)
        data = self.data
        self._last_action = action
        self._steps += 1
        if self.random_commands and self._steps * CONTROL_DT >= self._next_command_change:
            self._draw_command()

        velocity = self.body_velocity()
        error_xy = velocity[:2] - self.task_command[:2]
        reward = (math.exp(-float(error_xy @ error_xy) / 0.25)
                  + 0.5 * math.exp(-float(velocity[2] - self.task_command[2]) ** 2 / 0.25))
        touching, forces, fall_contact = self.foot_contacts()
        upright = -projected_gravity(data.qpos[3:7])[2]
        fell = bool(fall_contact or upright < FALL_TILT_COS or data.qpos[2] < FALL_HEIGHT)
        self.loop.update(self.task_command, velocity, self.heading(), CONTROL_DT)
        truncated = not fell and self._steps >= self.max_episode_steps
        return self._observation(), reward, fell, truncated, self._info(fell, touching, forces)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, *self._size)
            self._camera = mujoco.MjvCamera()
            self._camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            self._camera.trackbodyid = self._trunk
            self._camera.distance, self._camera.elevation, self._camera.azimuth = 1.5, -20, 120
        self._renderer.update_scene(self.data, self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

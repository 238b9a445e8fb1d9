"""The trot-in-place controller: ``go2-trot``'s stock controller, a model-based gait.

The ONNX policy (:mod:`reprdice.envs.go2.stock`) walks and turns, but at a zero command it
stands still. ``go2-trot`` asks for a trot in place, so its expert is
this controller, written here from the Go2's leg geometry.

**Gait.** Diagonal pairs A = (FR, RL) and B = (FL, RR) swing in turn, ``ticks_per_cycle``
control ticks (50 Hz) per cycle: A swings in the first half of the cycle while B stands,
then B swings (a 0.48 s cycle: each pair steps about twice a second). A swinging foot rises
``swing_height`` above the stance height on a half-sine and comes down under its hip: zero
stride. A velocity command (for a zero target the command loop still sends small speed
trims and heading holds) becomes a stride: a swinging foot comes forward by ``v T / 2``
(and round the trunk's centre by ``w_z T / 2``) over a stance of ``T`` seconds.

**Joint targets.** Foot positions in the trunk frame go through the leg's inverse
kinematics (:class:`LegGeometry`, read from the MJCF: hip positions, the hip-to-thigh
offset, and the thigh and calf vectors). Every foot is placed in the gravity-aligned
frame (from the observed gravity direction), so the stance legs push the trunk level and
the swinging feet land on the floor whatever the tilt. The environment's PD loop is soft
(kp 20 N m/rad: a stance leg carrying half the robot would sag by ~7 cm), so each stance
leg's target also carries the torque it must produce, ``q_target = IK(p) - J^T f / kp``,
where ``f`` is its share (least squares over the stance feet, inside a friction cone) of a
desired ground reaction wrench: the weight, a P term on the trunk height, a PD on roll and
pitch (gravity direction and gyroscope), and damping of the horizontal velocity and the
yaw rate toward the command. Trunk velocity and height come from leg odometry: a planted
foot is still, so the trunk moves at ``-(J qdot + w x p)`` and stands as high as its
stance feet are below it. A stance foot's target keeps the foot where it stands fore-aft
and sideways (only its height is servoed): a soft horizontal PD toward a set point would
fight the velocity term, which is what holds the trunk still or moves it.

**Memory: the gait phase is the environment's clock.** Imitators are memoryless policies
of the observation, and batched rollouts share one controller among many environments, so
the controller is stateless: it reads the tick to send from ``go2-trot``'s gait clock
(:data:`reprdice.envs.go2.env.CLOCK`, ``sin, cos`` of the tick's angle, tick 0 at reset),
and its ``ticks_per_cycle`` is the clock's (:data:`TICKS_PER_CYCLE`). A phase kept in the
previous action instead would have to be reproduced by an imitator's actions to a precision
they do not reach.

Deterministic (no randomness: the same observations give the same actions) and stateless
(one instance serves any batch of environments). The controller is built on the nominal
simulator's model, never the "real" one: like the ONNX policy it does not know the payload,
the weaker motors or the latency.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from reprdice.envs.go2.dynamics import SIM
from reprdice.envs.go2.env import (ACT_DIM, ACTION_RANGE, ANGULAR_VELOCITY_SCALE, CLOCK,
                                   CONTROL_DT, DEFAULT_POSE, JOINT_VELOCITY_SCALE, OBS_DIM,
                                   compiled_model)
from reprdice.envs.go2.model import FOOT_GEOMS, LEGS, TRUNK, ModelSource, resolve_source

PAIR_A = (0, 3)
"""FR and RL (front leg first) in the environment's leg order (FR, FL, RR, RL)."""
PAIR_B = (1, 2)
"""FL and RR (front leg first)."""
GRAVITY = 9.81
TICKS_PER_CYCLE = 24
"""The trot's cycle in control ticks, and go2-trot's gait clock."""


@dataclass(frozen=True)
class LegGeometry:
    """Go2 leg kinematics from a model: per leg (FR, FL, RR, RL) the hip (abduction)
    joint's position in the trunk frame, the signed sideways offset of the thigh joint,
    and the thigh (thigh joint to knee) and calf (knee to foot centre) vectors, each as a
    length and an angle from straight down (positive: the vector points backwards)."""

    hip: np.ndarray
    """(4, 3) m."""
    lateral: np.ndarray
    """(4,) m, positive to the left."""
    thigh_length: np.ndarray
    thigh_angle: np.ndarray
    calf_length: np.ndarray
    calf_angle: np.ndarray
    foot_radius: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "LegGeometry":
        """The geometry of a compiled Go2 model (body and foot-geom positions)."""
        hip, lateral, thigh, calf = [], [], [], []
        for leg in LEGS:
            hip_body = model.body(f"{leg}_hip")
            if int(hip_body.parentid[0]) != model.body(TRUNK).id:
                raise ValueError(f"{leg}_hip is not a child of the trunk")
            hip.append(model.body_pos[hip_body.id].copy())
            thigh_pos = model.body_pos[model.body(f"{leg}_thigh").id]
            knee_pos = model.body_pos[model.body(f"{leg}_calf").id]
            foot_pos = model.geom_pos[model.geom(leg).id]
            if abs(thigh_pos[0]) > 1e-6 or abs(thigh_pos[2]) > 1e-6:
                raise ValueError(f"{leg}: the thigh joint must sit sideways of the hip joint")
            # Rotations about the pitch axes keep sideways offsets, so they add up.
            lateral.append(thigh_pos[1] + knee_pos[1] + foot_pos[1])
            thigh.append(knee_pos[[0, 2]])
            calf.append(foot_pos[[0, 2]])
        thigh, calf = np.array(thigh), np.array(calf)
        return cls(hip=np.array(hip), lateral=np.array(lateral),
                   thigh_length=np.hypot(thigh[:, 0], thigh[:, 1]),
                   thigh_angle=np.arctan2(-thigh[:, 0], -thigh[:, 1]),
                   calf_length=np.hypot(calf[:, 0], calf[:, 1]),
                   calf_angle=np.arctan2(-calf[:, 0], -calf[:, 1]),
                   foot_radius=float(model.geom_size[model.geom(FOOT_GEOMS[0]).id][0]))

    def forward(self, q: np.ndarray) -> np.ndarray:
        """Foot centres (..., 4, 3) in the trunk frame from joint angles (..., 4, 3)."""
        q = np.asarray(q, dtype=np.float64)
        abduction, thigh = q[..., 0], q[..., 1] + self.thigh_angle
        calf = q[..., 1] + q[..., 2] + self.calf_angle
        # The leg's own plane: forward x and downward z' of the thigh and calf vectors.
        x = -self.thigh_length * np.sin(thigh) - self.calf_length * np.sin(calf)
        z = -self.thigh_length * np.cos(thigh) - self.calf_length * np.cos(calf)
        c, s = np.cos(abduction), np.sin(abduction)
        y_out = self.lateral * c - z * s
        z_out = self.lateral * s + z * c
        return self.hip + np.stack([x, y_out, z_out], axis=-1)

    def inverse(self, feet: np.ndarray) -> np.ndarray:
        """Joint angles (..., 4, 3) that put the foot centres at ``feet`` (..., 4, 3,
        trunk frame); a point out of reach gives the nearest stretched leg."""
        r = np.asarray(feet, dtype=np.float64) - self.hip
        x, y, z = r[..., 0], r[..., 1], r[..., 2]
        # Abduction: the leg plane's depth z' (negative) and the sideways offset make (y, z).
        depth = -np.sqrt(np.maximum(y * y + z * z - self.lateral ** 2, 1e-8))
        abduction = np.arctan2(z, y) - np.arctan2(depth, self.lateral)
        abduction = np.arctan2(np.sin(abduction), np.cos(abduction))
        l1, l2 = self.thigh_length, self.calf_length
        reach = np.clip((x * x + depth * depth - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0)
        knee = -np.arccos(reach)  # the Go2's knees bend backwards: calf angles are negative
        thigh = (np.arctan2(-x, -depth)
                 - np.arctan2(l2 * np.sin(knee), l1 + l2 * np.cos(knee)))
        return np.stack([abduction, thigh - self.thigh_angle,
                         knee + self.thigh_angle - self.calf_angle], axis=-1)

    def jacobian(self, q: np.ndarray, step: float = 1e-6) -> np.ndarray:
        """d foot / d joints, (..., 4, 3, 3) (rows x y z, columns hip thigh calf), by
        central differences of :meth:`forward`."""
        q = np.asarray(q, dtype=np.float64)
        columns = []
        for joint in range(3):
            delta = np.zeros(3)
            delta[joint] = step
            columns.append((self.forward(q + delta) - self.forward(q - delta)) / (2 * step))
        return np.stack(columns, axis=-1)


@dataclass(frozen=True)
class TrotGait:
    """Gait and feedback settings of :class:`TrotController`."""

    ticks_per_cycle: int = TICKS_PER_CYCLE
    """Control ticks per gait cycle (0.48 s: each pair steps about twice a second); the
    environment's gait clock must count the same."""
    swing_height: float = 0.07
    """Peak lift of a swinging foot above its stance height (m)."""
    swing_spread: float = 0.015
    """Peak spread of a swinging pair along its diagonal (m): a small in-air loop."""
    body_height: float = 0.30
    """Trunk origin above the floor (m)."""
    foot_forward: float = 0.0
    """Feet this far ahead of the hips (m)."""
    foot_outward: float = 0.0
    """Feet this far outside the thigh joints (m)."""
    attitude_kp: float = 60.0
    """Restoring moment per radian of roll or pitch (N m/rad)."""
    attitude_kd: float = 3.0
    """Damping moment per rad/s of roll or pitch rate (N m s/rad)."""
    yaw_kd: float = 6.0
    """Moment per rad/s of yaw-rate error (N m s/rad)."""
    velocity_kd: float = 6.0
    """Horizontal force per m/s of velocity error, per kg (1/s). The joints' dry friction
    (0.2-0.35 N m each) holds the trunk against a few newtons, so gentler gains leave
    the command unanswered."""
    height_kp: float = 100.0
    """Extra support per metre of height error, per kg (1/s^2): against the sag of the soft
    legs under a payload or weak motors, which would let the swinging feet scuff."""
    friction: float = 0.4
    """Largest horizontal-to-normal force ratio asked of a stance foot."""
    min_normal_share: float = 0.1
    """Smallest normal force of a stance foot, as a share of its half of the weight."""
    kp: float = SIM.kp
    """The PD stiffness the torque terms are divided by (the nominal simulator's)."""

    @property
    def half_cycle(self) -> int:
        return self.ticks_per_cycle // 2

    @property
    def stance_seconds(self) -> float:
        return self.half_cycle * CONTROL_DT


@functools.lru_cache(maxsize=4)
def _nominal_model(source: ModelSource) -> tuple[LegGeometry, float, np.ndarray]:
    """Leg geometry, total mass and the centre of mass (trunk frame, default pose) of the
    nominal Go2: the controller is built on the simulator's model, never the "real" one."""
    model, _ = compiled_model(source, SIM)
    data = mujoco.MjData(model)
    trunk = model.body(TRUNK).id
    data.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    joints = [model.joint(f"{leg}_{part}_joint").id for leg in LEGS
              for part in ("hip", "thigh", "calf")]
    data.qpos[model.jnt_qposadr[joints]] = DEFAULT_POSE
    mujoco.mj_forward(model, data)
    com = data.subtree_com[trunk] - data.xpos[trunk]
    return (LegGeometry.from_model(model), float(model.body_subtreemass[trunk]),
            data.xmat[trunk].reshape(3, 3).T @ com)


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors."""
    zero = np.zeros_like(v[..., 0])
    return np.stack([np.stack([zero, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], zero, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], zero], -1)], -2)


def _tilt_matrices(gravity: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch (rad) and the rotation taking gravity-aligned vectors into the trunk
    frame, from the observed gravity direction (batch, 3)."""
    g = gravity / np.linalg.norm(gravity, axis=-1, keepdims=True)
    roll = np.arctan2(-g[:, 1], -g[:, 2])
    pitch = np.arcsin(np.clip(g[:, 0], -1.0, 1.0))
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    one, zero = np.ones_like(roll), np.zeros_like(roll)
    rx = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, cr, -sr], -1),
                   np.stack([zero, sr, cr], -1)], -2)
    ry = np.stack([np.stack([cp, zero, sp], -1), np.stack([zero, one, zero], -1),
                   np.stack([-sp, zero, cp], -1)], -2)
    # Trunk -> level is Ry(pitch) Rx(roll); level -> trunk its transpose.
    return roll, pitch, np.swapaxes(ry @ rx, -1, -2)


class TrotController:
    """Trot in place (see the module docstring) behind the
    :class:`~reprdice.policies.Policy` protocol."""

    act_dim = ACT_DIM

    def __init__(self, gait: TrotGait = TrotGait(), model_path: str | None = None,
                 model_source: str = "auto") -> None:
        self.gait = gait
        self.geometry, self.mass, self.com = _nominal_model(
            resolve_source(model_path, model_source))
        geometry = self.geometry
        side = np.sign(geometry.lateral)
        # Where each foot stands, trunk frame: under its thigh joint at the body height.
        self.stance_feet = np.stack([
            geometry.hip[:, 0] + gait.foot_forward,
            geometry.hip[:, 1] + geometry.lateral + side * gait.foot_outward,
            np.full(4, -(gait.body_height - geometry.foot_radius))], axis=-1)
        xy = self.stance_feet[:, :2]
        # Yaw moves a foot across its radius from the trunk's centre; the pair's spread
        # runs along the diagonal, which is that radius.
        self._tangent = np.stack([-xy[:, 1], xy[:, 0]], axis=-1)
        self._outward = xy / np.linalg.norm(xy, axis=-1, keepdims=True)
        self._swing_progress = (np.arange(gait.half_cycle) + 0.5) / gait.half_cycle

    # ------------------------------------------------------------------ phase
    def clock_tick(self, observations: np.ndarray) -> np.ndarray:
        """The tick (batch,) that the observations' gait clock stands at."""
        observations = np.atleast_2d(np.asarray(observations, np.float64))
        if observations.shape[1] < CLOCK.stop:
            raise ValueError(f"the trot controller steps to a gait clock: observations need "
                             f"{CLOCK.stop} columns ({OBS_DIM} + sin, cos of the phase), got "
                             f"{observations.shape[1]}; make the env with gait_clock_ticks="
                             f"{self.gait.ticks_per_cycle} (go2-trot has it)")
        sin, cos = observations[:, CLOCK.start], observations[:, CLOCK.start + 1]
        turns = np.arctan2(sin, cos) / (2 * np.pi)
        ticks = np.rint(turns * self.gait.ticks_per_cycle).astype(np.int64)
        return ticks % self.gait.ticks_per_cycle

    # ------------------------------------------------------------------ control
    def foot_targets(self, tick: np.ndarray, command: np.ndarray, level_to_trunk: np.ndarray,
                     measured_level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Foot positions (batch, 4, 3) in the trunk frame at ``tick`` and which feet
        swing (batch, 4), from the command, the tilt and where the feet are (gravity-
        aligned frame, batch, 4, 3)."""
        gait = self.gait
        in_half = tick % gait.half_cycle
        swing_b = tick >= gait.half_cycle
        swinging = np.zeros((len(tick), 4), dtype=bool)
        swinging[:, list(PAIR_A)] = ~swing_b[:, None]
        swinging[:, list(PAIR_B)] = swing_b[:, None]
        progress = self._swing_progress[in_half]
        # Stride from the command: over a stance the feet sweep back by v T (and about the
        # centre by w_z T); swinging feet come forward as far.
        sweep = (command[:, None, :2] * gait.stance_seconds
                 + command[:, None, 2:3] * gait.stance_seconds * self._tangent)
        offset = (progress - 0.5)[:, None, None] * sweep
        nominal = np.broadcast_to(self.stance_feet, (len(tick), 4, 3))
        # A stance foot is pushed down to the stance height (its legs hold the trunk's
        # height and, all at one height, level) but left where it stands sideways and
        # fore-aft: the horizontal PD of a soft leg pulling it to a sweep would fight the
        # velocity term of the stance forces, which is what moves the trunk.
        stance = nominal.copy()
        stance[..., :2] = measured_level[..., :2]
        swing = nominal.copy()
        swing[..., :2] += offset
        swing[..., :2] += ((gait.swing_spread * np.sin(2 * np.pi * progress))[:, None, None]
                           * self._outward)
        swing[..., 2] += (gait.swing_height * np.sin(np.pi * progress))[:, None]
        # Every foot is placed in the gravity-aligned frame: stance legs push the trunk
        # level and swinging feet land on the floor whatever the trunk's tilt.
        feet = np.where(swinging[..., None], swing, stance)
        return np.einsum("bij,bkj->bki", level_to_trunk, feet), swinging

    def stance_forces(self, swinging: np.ndarray, feet: np.ndarray, gravity: np.ndarray,
                      roll: np.ndarray, pitch: np.ndarray, angular: np.ndarray,
                      velocity: np.ndarray, command: np.ndarray,
                      height: np.ndarray) -> np.ndarray:
        """Ground reaction forces (batch, 4, 3), trunk frame, that the stance feet should
        bear: weight, height and roll-pitch PD, yaw-rate and horizontal velocity damping
        (``velocity`` and ``height`` from leg odometry)."""
        gait = self.gait
        g = gravity / np.linalg.norm(gravity, axis=-1, keepdims=True)
        support = GRAVITY + gait.height_kp * (gait.body_height - height)
        force = -self.mass * support[:, None] * g
        force[:, :2] -= self.mass * gait.velocity_kd * (velocity[:, :2] - command[:, :2])
        moment = np.stack([-gait.attitude_kp * roll - gait.attitude_kd * angular[:, 0],
                           -gait.attitude_kp * pitch - gait.attitude_kd * angular[:, 1],
                           -gait.yaw_kd * (angular[:, 2] - command[:, 2])], axis=-1)
        wrench = np.concatenate([force, moment], axis=-1)
        # Least squares over all four feet, a swinging foot's forces held at zero by a
        # heavy penalty: f = argmin |A f - w|^2 + sum_i lambda_i |f_i|^2.
        arms = feet - self.com
        blocks = np.concatenate([np.broadcast_to(np.eye(3), arms.shape + (3,)),
                                 _skew(arms)], axis=-2)  # (batch, 4, 6, 3)
        a = np.concatenate(list(np.moveaxis(blocks, 1, 0)), axis=-1)  # (batch, 6, 12)
        penalty = np.where(swinging, 1e6, 1e-4).repeat(3, axis=1)
        normal = np.swapaxes(a, -1, -2) @ a + penalty[:, :, None] * np.eye(12)
        forces = np.linalg.solve(normal, (np.swapaxes(a, -1, -2) @ wrench[..., None]))
        forces = forces.reshape(-1, 4, 3)
        # Keep each stance foot pressing down, inside a friction cone about the gravity line.
        up = -g[:, None, :]
        stance_count = np.maximum((~swinging).sum(1, keepdims=True), 1)
        floor = gait.min_normal_share * self.mass * GRAVITY / stance_count
        normal_part = np.maximum((forces * up).sum(-1), floor)
        tangential = forces - (forces * up).sum(-1, keepdims=True) * up
        size = np.linalg.norm(tangential, axis=-1)
        scale = np.minimum(1.0, gait.friction * normal_part / np.maximum(size, 1e-9))
        forces = normal_part[..., None] * up + tangential * scale[..., None]
        return np.where(swinging[..., None], 0.0, forces)

    def act(self, observations: np.ndarray, deterministic: bool = True,
            generator: torch.Generator | None = None) -> np.ndarray:
        """Joint-target actions (batch, 12) in [-1, 1]; deterministic either way."""
        obs = np.asarray(observations, dtype=np.float64)
        if obs.ndim == 1:
            obs = obs[None]
        angular = obs[:, 0:3] / ANGULAR_VELOCITY_SCALE
        gravity, command = obs[:, 3:6], obs[:, 6:9]
        joints = (obs[:, 9:21] + DEFAULT_POSE).reshape(-1, 4, 3)
        joint_velocity = (obs[:, 21:33] / JOINT_VELOCITY_SCALE).reshape(-1, 4, 3)
        tick = self.clock_tick(obs)

        roll, pitch, level_to_trunk = _tilt_matrices(gravity)
        measured_feet = self.geometry.forward(joints)
        measured_level = np.einsum("bji,bkj->bki", level_to_trunk, measured_feet)
        targets, swinging = self.foot_targets(tick, command, level_to_trunk, measured_level)
        # Leg odometry: a planted foot is still, so the trunk moves at -(J qdot + w x p)
        # and stands as high above the floor as its stance feet are below it.
        measured_jacobian = self.geometry.jacobian(joints)
        foot_velocity = (np.einsum("blij,blj->bli", measured_jacobian, joint_velocity)
                         + np.cross(angular[:, None, :], measured_feet))
        planted = ~swinging
        count = np.maximum(planted.sum(1), 1)
        velocity = -(foot_velocity * planted[..., None]).sum(1) / count[:, None]
        height = (self.geometry.foot_radius
                  - (measured_level[..., 2] * planted).sum(1) / count)
        forces = self.stance_forces(swinging, targets, gravity, roll, pitch, angular,
                                    velocity, command, height)
        q = self.geometry.inverse(targets)
        torque = -np.einsum("blij,bli->blj", self.geometry.jacobian(q), forces)
        q_target = (q + torque / self.gait.kp).reshape(-1, ACT_DIM)
        actions = (q_target - DEFAULT_POSE) / ACTION_RANGE
        return np.clip(actions, -1.0, 1.0).astype(np.float32)

"""The two Go2 dynamics: the nominal simulator and the "real robot" it is not.

The paper learns from 1000 s on a real Go2 and from simulator data; here both are MuJoCo,
and the gap between them is explicit. ``REAL`` differs from ``SIM`` by:

========================  ==============  =============================================
shift                     real vs sim     why a real Go2 differs
========================  ==============  =============================================
trunk mass                +0.9 kg payload the Jetson Orin NX extension deck the paper
                                          mounts, 8 cm behind and 6 cm above the trunk
                                          origin (shifts the centre of mass back and up)
centre of mass            +(-1.0, 0.5, 0) cm  asymmetric battery and cabling
leg masses                x 1.10          cable harnesses and rubber feet
foot friction             0.8 -> 0.6      worn rubber on a smooth floor
motor strength            x 0.85          torque lost to warm motors and a sagging battery
joint damping             0.3 -> 0.6 N m s/rad  gearbox viscous losses
joint friction loss       0.2 -> 0.35 N m gearbox dry friction
actuation latency         0 -> 5 ms       the on-board network between policy and motor
                                          drivers (targets take effect 2 physics steps late)
observation noise         0 -> gyro 0.1 rad/s, gravity 0.02, joint 0.01 rad,
                                          joint velocity 0.5 rad/s (Gaussian, per step)
========================  ==============  =============================================

The physical shifts are fixed — one particular robot, not a randomised family — and the
observation noise is drawn from the environment's generator, so ``reset(seed=...)`` makes a
"real" episode exactly repeatable. Both variants share the PD loop of the stock controller
(kp 20, kd 0.5 at the 400 Hz physics rate, torques clipped to the motor limits) and motor
model (a 15 ms first-order torque lag).

The sizes are chosen so that the gap is real but the stock controller survives it: with a
10 ms latency, or a 20 ms motor lag on top of the 5 ms latency, it falls while walking,
and the "real" robot would no longer be a place where its demonstrations can be
recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np

from reprdice.envs.go2.model import FOOT_GEOMS, JOINT_NAMES, LEGS, TIMESTEP, TRUNK


@dataclass(frozen=True)
class ObservationNoise:
    """Standard deviations of the Gaussian noise on each sensed quantity."""

    angular_velocity: float = 0.0
    """Gyroscope, rad/s."""
    gravity: float = 0.0
    """Projected gravity (unit vector components)."""
    joint_position: float = 0.0
    """Encoders, rad."""
    joint_velocity: float = 0.0
    """Joint velocity estimates, rad/s."""

    @property
    def any(self) -> bool:
        return any(v > 0 for v in (self.angular_velocity, self.gravity,
                                   self.joint_position, self.joint_velocity))


@dataclass(frozen=True)
class Dynamics:
    """Everything that makes one Go2 behave differently from another."""

    name: str
    payload_mass: float = 0.0
    """Extra mass rigidly fixed to the trunk (kg)."""
    payload_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Where the payload sits, in the trunk frame (m)."""
    com_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Shift of the trunk's own centre of mass (m)."""
    leg_mass_scale: float = 1.0
    """Multiplies thigh and calf masses and inertias."""
    foot_friction: float = 0.8
    """Sliding friction coefficient of the feet."""
    joint_damping: float = 0.3
    """Viscous joint damping (N m s/rad)."""
    joint_frictionloss: float = 0.2
    """Dry joint friction (N m)."""
    joint_armature: float = 0.01
    """Reflected rotor inertia (kg m^2)."""
    motor_strength: float = 1.0
    """Multiplies every motor torque and torque limit."""
    kp: float = 20.0
    """PD stiffness (N m/rad)."""
    kd: float = 0.5
    """PD damping (N m s/rad)."""
    actuator_tau: float = 0.015
    """First-order lag of the motor torque (s); 0 for none."""
    latency: float = 0.0
    """Delay between a policy step and its joint targets reaching the drivers (s)."""
    observation_noise: ObservationNoise = ObservationNoise()

    @property
    def latency_steps(self) -> int:
        """The latency in physics steps (it is applied at physics resolution)."""
        return int(round(self.latency / TIMESTEP))

    def with_(self, **changes) -> "Dynamics":
        return replace(self, **changes)


SIM = Dynamics(name="sim")
REAL = Dynamics(
    name="real",
    payload_mass=0.9, payload_pos=(-0.08, 0.0, 0.06),
    com_shift=(-0.01, 0.005, 0.0),
    leg_mass_scale=1.10,
    foot_friction=0.6,
    joint_damping=0.6, joint_frictionloss=0.35,
    motor_strength=0.85,
    latency=0.005,
    observation_noise=ObservationNoise(angular_velocity=0.1, gravity=0.02,
                                       joint_position=0.01, joint_velocity=0.5),
)
PRESETS = {"sim": SIM, "real": REAL}


def get_dynamics(dynamics: str | Dynamics) -> Dynamics:
    """A preset by name (``sim`` or ``real``), or a :class:`Dynamics` as given."""
    if isinstance(dynamics, Dynamics):
        return dynamics
    try:
        return PRESETS[dynamics]
    except KeyError:
        raise ValueError(f"unknown Go2 dynamics {dynamics!r}; choose from "
                         f"{', '.join(PRESETS)}") from None


def apply_dynamics(spec: mujoco.MjSpec, dynamics: Dynamics) -> None:
    """Write the physical part of ``dynamics`` into a Go2 spec (before compiling)."""
    for name in JOINT_NAMES:
        joint = spec.joint(name)
        joint.damping = [dynamics.joint_damping, 0.0, 0.0]
        joint.frictionloss = dynamics.joint_frictionloss
        joint.armature = dynamics.joint_armature
    trunk = spec.body(TRUNK)
    trunk.ipos = np.asarray(trunk.ipos) + np.asarray(dynamics.com_shift)
    if dynamics.payload_mass > 0:
        # A body of its own, welded to the trunk: MuJoCo folds its mass and inertia into the
        # trunk's, which moves the composite centre of mass the way a real payload does.
        payload = trunk.add_body(name="payload", pos=list(dynamics.payload_pos))
        payload.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.04, 0.015],
                         mass=dynamics.payload_mass, contype=0, conaffinity=0,
                         rgba=[0.2, 0.5, 0.2, 1])
    for leg in LEGS:
        for part in ("thigh", "calf"):
            body = spec.body(f"{leg}_{part}")
            body.mass *= dynamics.leg_mass_scale
            body.inertia = np.asarray(body.inertia) * dynamics.leg_mass_scale
    for foot in FOOT_GEOMS:
        geom = spec.geom(foot)
        geom.friction = [dynamics.foot_friction, geom.friction[1], geom.friction[2]]

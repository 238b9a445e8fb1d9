"""Gait metrics of the paper's Go2 table (Sec. 6.3), plus tracking error and falls.

Per episode, from the environment's step ``info``s (50 Hz samples), after a warm-up of
``WARMUP_S`` seconds in which the command is still easing in:

- ``base_height_cm``: mean trunk height above the floor, cm.
- ``air_time_pct``: share of foot-samples with the foot off the floor, % (every foot and
  every step counts once; a standing robot has 0, a trot about 50 minus the overlap).
- ``front_force_pct``: mean share of the total foot contact force carried by one front
  foot, %: ``(F_FR + F_FL) / 2 / sum(F)``, over the steps with any contact. 25 is a
  balanced stance; above 25 the robot leans on its front legs.
- ``lin_vel_error``: RMS over steps of ``|v_xy - c_xy|`` (m/s) against the task's target.
- ``yaw_rate_error``: RMS over steps of ``|w_z - c_z|`` (rad/s).
- ``heading_drift_deg``: how far the heading has drifted from the commanded one by the
  end of the episode, degrees: ``|(psi_T - psi_w) - sum_t c_z dt|`` from the end of the
  warm-up ``w`` (the unwrapped yaw ``psi`` of the trunk). Walking straight it is how far
  off course the robot turned; turning, the accumulated yaw-rate error.
- ``fell``: 1 if the episode ended in a fall, else 0 (its mean over episodes is falls per
  episode).

And how much each gait signal varies *within* the episode (:data:`SPREADS`), the scale at
which a gait visibly changes:

- ``base_height_spread_cm``: std over steps of the trunk height, cm;
- ``air_time_spread_pct``: std over the episode's whole ``SPREAD_WINDOW_S`` windows of
  each window's air time, %;
- ``front_force_spread_pct``: std over the steps with contact of the front-foot share, %.

A simulated controller repeats itself from episode to episode far more closely than it
holds its gait within one, so its between-episode std is a small fraction of these
spreads. The paper's Table 2 gives the stock
controller +-2.2 cm, 3.3 % and 12.2 %, the size of these spreads, not of the
between-episode std; it does not say which it is.

:func:`reprdice.evaluation.protocol.summarize_episodes` turns them into mean and std over
episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from reprdice.envs.go2.env import CONTROL_DT

WARMUP_S = 1.0
FRONT_FEET = (0, 1)
"""FR and FL in the environment's foot order (FR, FL, RR, RL)."""
METRICS = ("base_height_cm", "air_time_pct", "front_force_pct", "lin_vel_error",
           "yaw_rate_error", "heading_drift_deg", "fell")
SPREADS = {"base_height_cm": "base_height_spread_cm", "air_time_pct": "air_time_spread_pct",
           "front_force_pct": "front_force_spread_pct"}
"""Gait metric -> the per-episode metric of its spread within the episode."""
SPREAD_WINDOW_S = 1.0
"""Air time is a share of feet: per step it only takes the values 0, 25, ... 100 %, so its
spread is taken between windows this long (a few gait cycles)."""


def gait_metrics(base_height: np.ndarray, foot_contact: np.ndarray, foot_force: np.ndarray,
                 body_velocity: np.ndarray, target_command: np.ndarray, fell: bool,
                 dt: float = CONTROL_DT, warmup_s: float = WARMUP_S,
                 yaw: np.ndarray | None = None) -> dict[str, float]:
    """Metrics of one episode from per-step arrays (T,), (T, 4), (T, 4), (T, 3), (T, 3)
    and, for the heading drift, the trunk's yaw (T,) in radians.

    An episode shorter than the warm-up is measured whole, so a fast fall still counts.
    """
    base_height = np.asarray(base_height, dtype=np.float64).reshape(-1)
    steps = len(base_height)
    if steps == 0:
        raise ValueError("an episode needs at least one step to be measured")
    start = int(round(warmup_s / dt))
    window = slice(start if steps > start else 0, steps)
    contact = np.asarray(foot_contact, dtype=bool)[window]
    force = np.asarray(foot_force, dtype=np.float64)[window]
    velocity = np.asarray(body_velocity, dtype=np.float64)[window]
    command = np.asarray(target_command, dtype=np.float64)[window]
    total = force.sum(axis=1)
    loaded = total > 0
    front = force[:, list(FRONT_FEET)].sum(axis=1) / len(FRONT_FEET)
    shares = 100.0 * front[loaded] / total[loaded]  # empty when no foot ever touched
    per_window = max(1, int(round(SPREAD_WINDOW_S / dt)))
    whole = len(contact) // per_window * per_window
    window_air = (100.0 * (1.0 - contact[:whole].reshape(-1, per_window, contact.shape[1])
                           .mean(axis=(1, 2))) if whole else np.zeros(1))
    lin_error = np.linalg.norm(velocity[:, :2] - command[:, :2], axis=1)
    yaw_error = velocity[:, 2] - command[:, 2]
    metrics = {
        "base_height_cm": 100.0 * float(base_height[window].mean()),
        "air_time_pct": 100.0 * float(1.0 - contact.mean()),
        "front_force_pct": float(shares.mean()) if shares.size else 0.0,
        "lin_vel_error": float(np.sqrt(np.mean(lin_error ** 2))),
        "yaw_rate_error": float(np.sqrt(np.mean(yaw_error ** 2))),
        "base_height_spread_cm": 100.0 * float(base_height[window].std()),
        "air_time_spread_pct": float(window_air.std()),
        "front_force_spread_pct": float(shares.std()) if shares.size else 0.0,
    }
    if yaw is not None:
        heading = np.unwrap(np.asarray(yaw, dtype=np.float64).reshape(-1))[window]
        commanded = float(command[1:, 2].sum() * dt)
        drift = (heading[-1] - heading[0]) - commanded
        metrics["heading_drift_deg"] = float(np.degrees(abs(drift)))
    metrics["fell"] = float(bool(fell))
    return metrics


def yaw_of(quat_wxyz: np.ndarray) -> np.ndarray:
    """Yaw (rad) of (..., 4) w x y z quaternions."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz, dtype=np.float64), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def episode_metrics(infos: Sequence[dict[str, Any]], terminated: bool) -> dict[str, float]:
    """:func:`gait_metrics` of one recorded episode (the ``info`` of each step)."""
    def stack(key: str) -> np.ndarray:
        return np.stack([np.asarray(info[key]) for info in infos])

    return gait_metrics(stack("base_height"), stack("foot_contact"), stack("foot_force"),
                        stack("body_velocity"), stack("target_command"), fell=terminated,
                        yaw=yaw_of(stack("qpos")[:, 3:7]))


def record_metrics(record: Any) -> dict[str, float]:
    """Metrics of a :class:`~reprdice.evaluation.episodes.EpisodeRecord` kept with its infos."""
    if not record.infos:
        raise ValueError("Go2 metrics need the episode's step infos (keep_infos=True)")
    return episode_metrics(record.infos, record.terminated)

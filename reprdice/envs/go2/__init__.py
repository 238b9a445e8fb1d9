"""Unitree Go2 tasks (paper Sec. 6.3): trot in place, walk forward, turn.

``go2-trot`` (0 m/s), ``go2-walk`` (0.5 m/s forward) and ``go2-turn`` (0.5 rad/s) join the
task registry; each takes ``dynamics="sim"`` (the nominal simulator, default) or
``dynamics="real"`` (the shifted "real robot", see :mod:`reprdice.envs.go2.dynamics`), and
``model_path=`` for a Go2 MJCF of the user's own. The model is described in
:mod:`reprdice.envs.go2.model`, the environment in :mod:`reprdice.envs.go2.env`, the stock
controllers (the experts) in :mod:`reprdice.envs.go2.stock`: an ONNX locomotion policy for
walking and turning, and for ``go2-trot`` a model-based diagonal trot in place
(:mod:`reprdice.envs.go2.trot`), since the ONNX policy stands still at a zero command.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from reprdice.envs.go2.dynamics import PRESETS as DYNAMICS
from reprdice.envs.go2.env import ACT_DIM, Go2Env, observation_size
from reprdice.envs.go2.trot import TICKS_PER_CYCLE
from reprdice.envs.go2.metrics import record_metrics
from reprdice.envs.registry import TaskSpec, register

EPISODE_STEPS = 1000
"""20 s at 50 Hz."""
DATA_EPISODES = {"expert": 17, "medium": 180, "random": 20}
"""Default dataset sizes per task: 17 expert episodes of 20 s make 340 s per task, 1020 s
over the three tasks (the paper's 1000 s). The non-expert data is about ten times as much:
180 episodes rather than 170, since some of them end early in a fall."""
QUALITY_OPTIONS = {"medium": {"random_commands": True}}
"""Environment options each data quality is collected with: the non-expert data follows
random commands, as data gathered while an RL agent learns to track them would."""
GAIT_CLOCKS = {"go2-trot": TICKS_PER_CYCLE}
"""Tasks whose observation carries a gait clock (ticks per cycle): the trot in place, whose
stock controller steps to it."""
COMMANDS = {
    "go2-trot": ((0.0, 0.0, 0.0), "trot in place (0 m/s)"),
    "go2-walk": ((0.5, 0.0, 0.0), "walk forward at 0.5 m/s"),
    "go2-turn": ((0.0, 0.0, 0.5), "turn on the spot at 0.5 rad/s"),
}


def _factory(name: str, command: tuple[float, float, float], gait_clock_ticks: int):
    def factory(**options: Any) -> gym.Env:
        options.setdefault("max_episode_steps", EPISODE_STEPS)
        # The clock is part of the task, as the command is: another one would give
        # observations of another size than the task's (and its data's and policies').
        if options.setdefault("gait_clock_ticks", gait_clock_ticks) != gait_clock_ticks:
            raise ValueError(f"{name}: gait_clock_ticks is fixed by the task at "
                             f"{gait_clock_ticks}, got {options['gait_clock_ticks']!r}; "
                             "make a Go2Env directly for another clock")
        return Go2Env(command=command, **options)

    return factory


for _name, (_command, _description) in COMMANDS.items():
    _clock = GAIT_CLOCKS.get(_name, 0)
    register(TaskSpec(
        name=_name, factory=_factory(_name, _command, _clock),
        obs_dim=observation_size(_clock), act_dim=ACT_DIM,
        max_episode_steps=EPISODE_STEPS, family="go2",
        description=f"Unitree Go2: {_description}", options={"dynamics": "sim"},
        episode_metrics=record_metrics))

__all__ = ["COMMANDS", "DATA_EPISODES", "DYNAMICS", "EPISODE_STEPS", "GAIT_CLOCKS",
           "QUALITY_OPTIONS", "Go2Env"]

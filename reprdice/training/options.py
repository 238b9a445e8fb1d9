"""The options of each job kind, declared once (see :mod:`reprdice.config`).

``reprdice collect``, ``pretrain``, ``train`` and ``eval`` take exactly these options, and
the dashboard's collect, pretrain, imitate and evaluate jobs take them as JSON: both are
derived from the dataclasses below, and both refuse a bad value with the same message
naming the field. Where a job writes (``--out``, the run directory) is not an option of
the job: the command line asks for it, the server gives every job its own directory.

Paths (datasets, representations, policies) are checked for what they must be by
:func:`check_paths` where a job is submitted; building the options does not touch the
file system.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from reprdice.config import OptionError, check_options, describe, from_dict, option, to_dict

SEED_MAX = 2**32 - 1
"""numpy's and torch's seeds both take this; larger ones are refused, not wrapped."""
STEPS_MAX = 10**9
"""More updates than any run here takes (a 50k-update run is the paper's medium budget)."""
Device = Literal["auto", "cpu", "cuda"]


def _tasks() -> tuple[str, ...]:
    from reprdice import envs
    return tuple(envs.names())


def _algorithms() -> tuple[str, ...]:
    from reprdice.algos import ALGORITHMS
    return tuple(ALGORITHMS)


def _qualities() -> tuple[str, ...]:
    from reprdice.experts import QUALITIES
    return tuple(QUALITIES)


@dataclass(frozen=True, kw_only=True)
class TaskOptions:
    """What every job kind shares: the task and its environment."""

    task: str = option(choices=_tasks)
    """task to use"""
    dynamics: Literal["sim", "real"] | None = None
    """Go2 tasks: the nominal simulator (sim, the default) or the shifted 'real robot' (real)"""
    max_episode_steps: int | None = option(None, ge=1, le=100_000)
    """cap on an episode's length, for evaluation and generated data (default: the task's
    own time limit)"""

    def __post_init__(self) -> None:
        check_options(self)
        self.check()

    def check(self) -> None:
        """Rules between fields (each option's own bounds are checked before)."""
        if self.dynamics is not None:
            from reprdice import envs
            if envs.get_spec(self.task).family != "go2":
                raise OptionError("dynamics", f"applies to the Go2 tasks, not {self.task}")

    @property
    def env_options(self) -> dict[str, Any]:
        """The environment's options (``reprdice.envs.make(task, **env_options)``)."""
        options: dict[str, Any] = {"dynamics": self.dynamics} if self.dynamics else {}
        if self.max_episode_steps is not None:
            options["max_episode_steps"] = self.max_episode_steps
        return options


@dataclass(frozen=True, kw_only=True)
class CollectOptions(TaskOptions):
    """``reprdice collect``: record episodes of a shipped policy as a dataset,
    deterministically from a seed."""

    quality: str = option(choices=_qualities)
    """which policy acts: the expert (mean action; the stock controller on Go2 tasks), the
    medium policy (sampled actions; on Go2 the perturbed controller under random commands)
    or uniform random actions"""
    episodes: int | None = option(None, ge=1, le=100_000)
    """episodes to record (default: 40 expert, 160 medium, 40 random; Go2: 17, 180, 20
    episodes of up to 20 s)"""
    seed: int = option(0, ge=0, le=SEED_MAX)
    """episode i starts from reset(seed=SEED+i); also seeds action noise"""
    actions: Literal["mean", "sampled"] | None = None
    """MuJoCo expert and medium policies: record the actor's mean action or a sample of its
    Gaussian (default: mean for expert, sampled for medium)"""
    simulator_states: bool = False
    """also record the simulator's full state at every observation (MuJoCo's integration
    state; on Go2 with the environment's own), from which a step replays exactly"""
    counterfactuals: int = option(0, ge=0, le=64)
    """K: for every step also record K perturbed actions clip(a + sigma 2 eps, -1, 1), eps ~
    N(0, I), sigma drawn from counterfactual_noise, and the next observation the simulator
    gives from the step's state under each (implies simulator_states; the episodes are
    unchanged)"""
    counterfactual_noise: tuple[float, float] = option((0.2, 0.5), item_ge=0)
    """(low, high), 0 <= low <= high <= 1: the range each perturbation's standard deviation
    is drawn from, as a share of the action range's width 2 (on the command line, the flag
    twice: low, then high)"""

    def check(self) -> None:
        super().check()
        if self.actions is not None:
            from reprdice.experts.collect import uses_mean_actions
            try:
                uses_mean_actions(self.task, self.quality, self.actions)
            except ValueError as error:
                raise OptionError("actions", str(error).removeprefix("--actions ")) from None
        from reprdice.experts.collect import COUNTERFACTUAL_NOISE, check_counterfactual_noise
        try:
            check_counterfactual_noise(self.counterfactual_noise)
        except ValueError as error:
            raise OptionError("counterfactual_noise", str(error)) from None
        if tuple(self.counterfactual_noise) != COUNTERFACTUAL_NOISE and not self.counterfactuals:
            raise OptionError("counterfactual_noise", "applies with counterfactuals > 0")
        if self.counterfactuals or self.simulator_states:
            from reprdice.envs.replay import STATE_FAMILIES, supports_states
            if not supports_states(self.task):
                name = "counterfactuals" if self.counterfactuals else "simulator_states"
                raise OptionError(name, f"not supported on {self.task}: simulator states "
                                        f"apply to the {', '.join(STATE_FAMILIES)} tasks")

    @property
    def episode_count(self) -> int:
        """``episodes``, or the quality's default number."""
        from reprdice.experts.collect import default_episodes
        return self.episodes if self.episodes is not None else default_episodes(self.task,
                                                                                 self.quality)


@dataclass(frozen=True, kw_only=True)
class TrainingOptions(TaskOptions):
    """What the two training loops (pre-training, imitation) share."""

    expert_episodes: int = option(1, ge=1, le=10_000)
    """expert trajectories, the first ones of the expert dataset"""
    expert_dataset: str | None = option(None, path="dataset")
    """expert dataset .npz (default: the shipped expert data of the task)"""
    seed: int = option(0, ge=0, le=SEED_MAX)
    """seed of everything random: initialisation, sampling and evaluation"""
    log_every: int = option(1000, ge=1, le=STEPS_MAX)
    """updates between metric records"""
    checkpoint_every: int = option(10_000, ge=1, le=STEPS_MAX)
    """updates between checkpoints, a multiple of log_every (so a resumed run logs exactly
    what an uninterrupted one does); an interrupted run resumes from its last one when
    started again on the same directory"""
    device: Device = "auto"
    """auto picks CUDA when present"""
    representation_config: dict[str, Any] = option(default_factory=dict,
                                                   flag="set-representation")
    """overrides of the representation's config fields (the fields: reprdice algos
    representation), FIELD=VALUE on the command line, for the pre-training this job runs:
    a pretrain job's, or an imitation run's own when its algorithm uses a representation and
    none is given"""

    def check(self) -> None:
        super().check()
        if self.checkpoint_every % self.log_every:
            raise OptionError("checkpoint_every", f"must be a multiple of log_every "
                                                  f"({self.log_every}), got {self.checkpoint_every}")
        _canonical(self, "representation_config", self.pretraining_config())

    def pretraining_config(self) -> Any:
        """The representation's frozen config with ``representation_config`` applied."""
        from reprdice.algos.representation import RepresentationConfig
        return _nested("representation_config", RepresentationConfig,
                       self.representation_config)


@dataclass(frozen=True, kw_only=True)
class ImitateOptions(TrainingOptions):
    """``reprdice train``: train an imitation policy with any registered algorithm."""

    algo: str = option(choices=_algorithms)
    """the imitation algorithm (reprdice algos lists them)"""
    aux_datasets: tuple[str, ...] = option((), path="dataset", flag="aux-dataset")
    """auxiliary datasets .npz (same dynamics, any policy); repeat the flag for several"""
    representation: str | None = option(None, path="representation")
    """pre-trained representation directory to reuse (algorithms that use one)"""
    steps: int = option(100_000, ge=1, le=STEPS_MAX)
    """gradient updates"""
    eval_every: int = option(10_000, ge=0, le=STEPS_MAX)
    """updates between evaluations, 0 for the end only"""
    eval_episodes: int = option(20, ge=1, le=1000)
    """episodes per evaluation (20 is the paper's protocol)"""
    algo_config: dict[str, Any] = option(default_factory=dict, flag="set")
    """overrides of the algorithm's config fields, FIELD=VALUE on the command line (the
    fields: reprdice algos ALGO)"""

    def check(self) -> None:
        super().check()
        from reprdice.algos import get_algorithm
        entry = get_algorithm(self.algo)
        if self.representation is not None and not entry.uses_representation:
            raise OptionError("representation", f"algorithm {self.algo} does not use a "
                                                 f"pre-trained representation")
        if self.representation_config and not (entry.uses_representation
                                                and self.representation is None):
            raise OptionError("representation_config", "applies only to a run that pre-trains "
                                                        "its own representation (an algorithm "
                                                        "that uses one, given none)")
        _canonical(self, "algo_config", self.algorithm_config())

    def algorithm_config(self) -> Any:
        """The algorithm's frozen config with ``algo_config`` applied."""
        from reprdice.algos import get_algorithm
        return _nested("algo_config", get_algorithm(self.algo).config_cls, self.algo_config)


@dataclass(frozen=True, kw_only=True)
class PretrainOptions(TrainingOptions):
    """``reprdice pretrain``: pre-train phi(s,a), mu(s') on the expert data plus any
    auxiliary data, into a representation artifact that imitation runs reuse."""

    datasets: tuple[str, ...] = option((), path="dataset", flag="dataset")
    """auxiliary datasets .npz (same dynamics, any policy); repeat the flag for several"""
    steps: int = option(50_000, ge=0, le=STEPS_MAX)
    """gradient updates (0 writes the untrained phi, mu: an ablation's control)"""
    eval_every: int = option(5000, ge=0, le=STEPS_MAX)
    """updates between held-out diagnostics, 0 for the end only"""

    def check(self) -> None:
        super().check()
        if "steps" in self.representation_config:
            raise OptionError("representation_config.steps", "is the job's own steps option")

    def pretraining_config(self) -> Any:
        """The representation's frozen config with ``representation_config`` applied and
        ``steps`` from these options."""
        from reprdice.algos.representation import RepresentationConfig
        return _nested("representation_config", RepresentationConfig,
                       {**self.representation_config, "steps": self.steps})


@dataclass(frozen=True, kw_only=True)
class EvaluateOptions(TaskOptions):
    """``reprdice eval``: score a policy by the paper's protocol (episodes from random
    initial states, the mean action), raw and normalised."""

    policy: str = option(path="policy")
    """a shipped policy (expert, medium, random; stock is the Go2 controller), a run
    directory or a policy .pt file"""
    episodes: int = option(20, ge=1, le=1000)
    """evaluation episodes"""
    seed: int = option(0, ge=0, le=SEED_MAX)
    """evaluation seed"""


def _canonical(options: Any, field: str, config: Any) -> None:
    # Overrides given as strings (the command line's FIELD=VALUE) are kept as the typed,
    # JSON-able values they stand for, so a run launched from the shell and the same run
    # launched from the dashboard record the same config.
    values = to_dict(config)
    object.__setattr__(options, field, {name: values[name] for name in getattr(options, field)})


def _nested(field: str, cls: type, values: dict[str, Any]) -> Any:
    # A nested config's error names its place in the job's options, e.g.
    # algo_config.actor_lr, as the API reports it.
    try:
        return from_dict(cls, values)
    except OptionError as error:
        raise OptionError(f"{field}.{error.field}", error.message) from None
    except ValueError as error:
        raise OptionError(field, str(error)) from None


def check_paths(options: TaskOptions, pending: Callable[[Path], bool] = lambda path: False,
                roots: Sequence[Path] | None = None) -> TaskOptions:
    """Check that every path option names what it must (a dataset file, a representation
    artifact, a policy file or run directory); returns the options with those paths
    resolved. ``pending(path)``: whether the path is one a job this one waits for will
    write (it is then taken as it will be, whatever is there now). With ``roots``, a path must resolve (symlinks followed) inside
    one of them, and one outside gets the same answer whether or not it exists."""
    resolved: dict[str, Any] = {}
    for spec in describe(type(options)):
        kind = spec.constraint.path
        value = getattr(options, spec.name)
        if kind is None or value is None:
            continue
        items = []
        for item in (value if isinstance(value, tuple) else (value,)):
            path, problem = _path_problem(kind, item, pending, roots)
            if problem:
                raise OptionError(spec.name, problem)
            items.append(path)
        resolved[spec.name] = tuple(items) if isinstance(value, tuple) else items[0]
    return dataclasses.replace(options, **resolved) if resolved else options


def _path_problem(kind: str, value: str, pending: Callable[[Path], bool],
                  roots: Sequence[Path] | None) -> tuple[str, str]:
    """(the path as the job will use it, what is wrong with it or "")."""
    if "\x00" in value:
        return value, "a path cannot hold a NUL character"
    if kind == "policy":
        from reprdice.experts import POLICY_NAMES
        if value in POLICY_NAMES:
            return value, ""
    path = Path(value).expanduser()
    if roots is not None:
        path = path.resolve()
        if not any(path.is_relative_to(Path(root).resolve()) for root in roots):
            return value, (f"{value} is outside the directories jobs may read (the runs "
                           f"directory and the configured data roots)")
    if pending(path):
        return str(path), ""  # the job this one waits for writes it
    if not path.exists():
        return str(path), f"{value} does not exist"
    if kind == "dataset" and not path.is_file():
        return str(path), f"{value} is not a dataset file"
    if kind == "representation":
        from reprdice.algos.representation_artifact import META_FILE
        if not (path / META_FILE).is_file():
            return str(path), f"{value} is not a representation artifact (no {META_FILE} in it)"
    if kind == "policy":
        file = path / "policy.pt" if path.is_dir() else path
        if not file.is_file():
            return str(path), f"{value} is not a policy file or a run directory with policy.pt"
    return str(path), ""


JOB_OPTIONS: dict[str, type[TaskOptions]] = {
    "collect": CollectOptions, "pretrain": PretrainOptions, "imitate": ImitateOptions,
    "evaluate": EvaluateOptions}
"""The options of each job kind, by the name the dashboard gives the kind."""

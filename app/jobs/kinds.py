"""The job kinds and their configs.

A job's ``config`` uses the option names of the ``reprdice`` command it corresponds to
(``collect``, ``pretrain``, ``train`` for imitate, ``eval`` for evaluate), so a run launched
from the browser, the API or the shell is the same run; ``out`` is never part of it, the
server gives every job its own directory. Algorithms and tasks are validated against the
library's registries at submission time, so a new algorithm (or task) needs no change
here. ``pretrain`` takes its fields from the CLI's own ``pretrain`` sub-command, whatever
options it grows.
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import (BaseModel, ConfigDict, Field, ValidationInfo, create_model,
                      field_validator)


def _check_task(value: str) -> str:
    from reprdice import envs
    if value not in envs.names():
        raise ValueError(f"unknown task {value!r}; known tasks: {', '.join(envs.names())}")
    return value


class _Config(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @field_validator("dynamics", check_fields=False)
    @classmethod
    def _dynamics_only_for_go2(cls, value: str | None, info: ValidationInfo) -> str | None:
        # Same rule as the CLI's --dynamics: a choice of the Go2 tasks only.
        task = info.data.get("task")
        if value is not None and task is not None:
            from reprdice import envs
            if envs.get_spec(task).family != "go2":
                raise ValueError(f"dynamics applies to the Go2 tasks, not {task}")
        return value

    @field_validator("checkpoint_every", check_fields=False)
    @classmethod
    def _checkpoint_on_log_boundary(cls, value: int, info: ValidationInfo) -> int:
        # Training and pre-training checkpoint on log boundaries, so a resumed run logs
        # exactly what an uninterrupted one does.
        log_every = info.data.get("log_every")
        if log_every and value % log_every:
            raise ValueError(f"must be a multiple of log_every ({log_every})")
        return value


Dynamics = Literal["sim", "real"] | None
DYNAMICS_FIELD = Field(default=None, description="Go2 tasks: the nominal simulator (sim, "
                                                 "default) or the shifted 'real robot' (real)")


def env_options(config: dict[str, Any]) -> dict[str, Any]:
    """The environment options of a job config (the CLI's --dynamics)."""
    return {"dynamics": config["dynamics"]} if config.get("dynamics") else {}


class CollectConfig(_Config):
    """``reprdice collect``: record episodes of a shipped policy as a dataset."""

    task: str = Field(description="task to record on")
    dynamics: Dynamics = DYNAMICS_FIELD
    quality: Literal["expert", "medium", "random"] = Field(
        description="which shipped policy acts")
    episodes: int | None = Field(default=None, ge=1, le=100_000,
                                 description="episodes to record (default by quality)")
    seed: int = Field(default=0, ge=0, description="episode i starts from reset(seed=SEED+i)")
    actions: Literal["mean", "sampled"] | None = Field(
        default=None, description="MuJoCo expert and medium policies: record the mean action "
                                  "or a sample (default: mean for expert, sampled for medium)")

    _task = field_validator("task")(_check_task)

    @field_validator("actions")
    @classmethod
    def _actions_need_a_gaussian(cls, value: str | None, info: ValidationInfo) -> str | None:
        task, quality = info.data.get("task"), info.data.get("quality")
        if value is not None and task is not None and quality is not None:
            from reprdice.experts.collect import uses_mean_actions
            uses_mean_actions(task, quality, value)  # the library's rule and message
        return value


class ImitateConfig(_Config):
    """``reprdice train``: train an imitation policy with any registered algorithm."""

    algo: str = Field(description="algorithm name (reprdice.algos.ALGORITHMS)")
    task: str = Field(description="task")
    dynamics: Dynamics = DYNAMICS_FIELD
    expert_episodes: int = Field(default=1, ge=1, description="expert trajectories to imitate")
    expert_dataset: str | None = Field(default=None, description="expert dataset .npz "
                                       "(default: the shipped expert data of the task)")
    aux_datasets: list[str] = Field(default_factory=list, description="auxiliary datasets")
    representation: str | None = Field(
        default=None, description="pretrained representation directory to reuse")
    steps: int = Field(default=100_000, ge=1, description="gradient updates")
    seed: int = Field(default=0, ge=0, description="seed of everything random")
    eval_every: int = Field(default=10_000, ge=0, description="updates between evaluations")
    eval_episodes: int = Field(default=20, ge=1, description="episodes per evaluation")
    log_every: int = Field(default=1000, ge=1, description="updates between metric records")
    checkpoint_every: int = Field(default=10_000, ge=1,
                                  description="updates between checkpoints")
    device: Literal["auto", "cpu", "cuda"] = "auto"
    algo_config: dict[str, Any] = Field(
        default_factory=dict, description="overrides of the algorithm's config fields "
                                          "(the CLI's --set FIELD=VALUE; the fields: "
                                          "reprdice algos ALGO, GET /api/algorithms)")

    _task = field_validator("task")(_check_task)

    @field_validator("algo")
    @classmethod
    def _known_algo(cls, value: str) -> str:
        from reprdice.algos import ALGORITHMS
        if value not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {value!r}; choose from {', '.join(ALGORITHMS)}")
        return value

    @field_validator("representation")
    @classmethod
    def _algo_uses_representation(cls, value: str | None, info) -> str | None:
        # The directory itself may not exist yet: a pretrain job it waits for writes it.
        from reprdice.algos import ALGORITHMS

        entry = ALGORITHMS.get(info.data.get("algo") or "")
        if value and entry is not None and not getattr(entry, "uses_representation", True):
            raise ValueError(f"algorithm {entry.name} does not use a pretrained representation")
        return value or None

    @field_validator("algo_config")
    @classmethod
    def _algo_fields(cls, value: dict[str, Any], info) -> dict[str, Any]:
        algo = info.data.get("algo")
        if algo is not None and value:
            from reprdice.algos import make_config
            make_config(algo, value)  # raises ValueError naming the unknown or bad field
        return value


class EvaluateConfig(_Config):
    """``reprdice eval`` plus headless rendering: score a policy, record MP4 videos and a
    replayable rollout, and project features for the inspector."""

    task: str = Field(description="task")
    dynamics: Dynamics = DYNAMICS_FIELD
    policy: str = Field(description="a shipped policy (expert, medium, random), a run "
                                    "directory or a policy .pt file")
    episodes: int = Field(default=5, ge=1, le=1000, description="evaluation episodes")
    seed: int = Field(default=0, ge=0, description="evaluation seed")
    render_episodes: int = Field(default=1, ge=0, le=10,
                                 description="episodes recorded as video and rollout")
    width: int = Field(default=480, ge=64, le=1920)
    height: int = Field(default=360, ge=64, le=1080)
    fps: int = Field(default=30, ge=1, le=120, description="video frame rate")
    max_steps: int = Field(default=1000, ge=1, description="steps recorded per episode")
    projection: bool = Field(default=True, description="save a 3-D PCA projection of "
                                                       "features for the inspector")

    _task = field_validator("task")(_check_task)

    @field_validator("policy")
    @classmethod
    def _policy_fits_task(cls, value: str, info: ValidationInfo) -> str:
        # A policy that exists already must fit the task; one that does not may be what the
        # job this one waits for (after_id) will write, so the worker checks it then.
        path = Path(value)
        task = info.data.get("task")
        if task is not None and (path.is_file() or (path / "policy.pt").is_file()):
            from reprdice.cli import load_any_policy
            load_any_policy(task, value)  # a ValueError names both sizes
        return value


def _field_from_action(action: argparse.Action) -> tuple[Any, Any]:
    """An argparse option as a pydantic (type, Field) pair."""
    from reprdice.cli import AtLeast

    bounds: dict[str, Any] = {}
    if isinstance(action.type, AtLeast):
        base: Any = int
        bounds["ge"] = action.type.least  # the CLI's minimum, refused at submission
    else:
        base = action.type if callable(action.type) and action.type in (int, float, str) else str
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        base = bool
    if action.choices is not None:
        base = Literal[tuple(action.choices)]  # type: ignore[valid-type]
    if isinstance(action, argparse._AppendAction) or action.nargs in ("*", "+"):
        base = list[base]
        default = list(action.default or [])
        return base, Field(default=default, description=action.help)
    if action.required:
        return base, Field(description=action.help, **bounds)
    if action.default is None:
        return base | None, Field(default=None, description=action.help, **bounds)
    return base, Field(default=action.default, description=action.help, **bounds)


def _representation_sets(value: list[str]) -> list[str]:
    # A pretrain job's FIELD=VALUE list, checked at submission as `reprdice pretrain --set`
    # checks it at start: an unknown field or a bad value is a 422 naming it, not a failed job.
    from reprdice.algos.base import config_from_dict
    from reprdice.algos.representation import RepresentationConfig
    from reprdice.cli import parse_sets

    config_from_dict(RepresentationConfig, parse_sets(value))
    return value


def model_from_command(command: str, model_name: str,
                       validators: dict[str, Any] | None = None) -> type[BaseModel] | None:
    """A pydantic model of a CLI sub-command's options (without ``out``), or None when
    this install's CLI has no such command. ``validators`` maps an option's name to a
    function of its value that raises ValueError on a value the command would refuse."""
    from reprdice.cli import build_parser

    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    sub = subparsers.choices.get(command)
    if sub is None:
        return None
    fields = {}
    for action in sub._actions:
        if action.dest in ("help", "out", "quiet", "json") or not action.option_strings:
            continue
        fields[action.dest] = _field_from_action(action)
    checks = {f"_check_{name}": field_validator(name)(check)
              for name, check in (validators or {}).items() if name in fields}
    return create_model(model_name, __base__=_Config, __doc__=sub.description,
                        __validators__=checks, **fields)


@dataclass(frozen=True)
class JobKind:
    name: str
    command: str
    """The ``reprdice`` sub-command whose options the config uses."""
    summary: str
    model: type[BaseModel] | None

    @property
    def available(self) -> bool:
        return self.model is not None


@functools.cache
def job_kinds() -> dict[str, JobKind]:
    return {
        "collect": JobKind("collect", "collect", "record a dataset with a shipped policy",
                           CollectConfig),
        "pretrain": JobKind("pretrain", "pretrain", "pre-train a dynamics representation",
                            model_from_command("pretrain", "PretrainConfig",
                                               {"set": _representation_sets})),
        "imitate": JobKind("imitate", "train", "train an imitation policy", ImitateConfig),
        "evaluate": JobKind("evaluate", "eval", "evaluate a policy, render videos and a "
                                                "replayable rollout", EvaluateConfig),
    }


class ConfigError(ValueError):
    """A config that does not validate; ``errors`` are pydantic-style error dicts."""

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        super().__init__("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors))
        self.errors = errors


def validate_config(kind: str, config: dict[str, Any]) -> dict[str, Any]:
    """The normalised config (defaults filled in) or a :class:`ConfigError` whose errors'
    locations start with ``config``."""
    from pydantic import ValidationError

    entry = job_kinds().get(kind)
    if entry is None:
        raise ConfigError([{"loc": ["kind"], "msg": f"unknown job kind {kind!r}; choose from "
                            f"{', '.join(job_kinds())}", "type": "value_error"}])
    if entry.model is None:
        raise ConfigError([{"loc": ["kind"], "msg": f"this install's reprdice has no "
                            f"'{entry.command}' command", "type": "value_error"}])
    try:
        return entry.model.model_validate(config).model_dump(mode="json")
    except ValidationError as error:
        raise ConfigError([{"loc": ["config", *e["loc"]], "msg": e["msg"], "type": e["type"]}
                           for e in error.errors(include_url=False)]) from None


def describe(kind: str, config: dict[str, Any]) -> dict[str, Any]:
    """The columns the runs table filters on, and the step count progress is measured in."""
    dataset = config.get("expert_dataset") or (
        f"{config['task']}/{config['quality']}" if kind == "collect" else None)
    if kind == "imitate" and not dataset:
        dataset = f"{config['task']}/expert (shipped)"
    return {"algo": config.get("algo") or ({"pretrain": "pretrain"}.get(kind)),
            "task": config.get("task"), "seed": config.get("seed"), "dataset": dataset,
            "total_steps": config.get("steps") if kind in ("imitate", "pretrain") else None}

"""The job kinds and their configs, derived from the library's option declarations.

A job's ``config`` holds the options of the ``reprdice`` command it corresponds to
(``collect``, ``pretrain``, ``train`` for imitate, ``eval`` for evaluate, plus the
rendering options below), declared once in :mod:`reprdice.training.options`: the pydantic
models here (and so ``/openapi.json`` and the launch form) are built from those
declarations, and a config is accepted only if the library builds its options from it. So
a run launched from the browser, the API or the shell is the same run, and a bad value is
refused at submission (a 422 naming the field, e.g. ``config.algo_config.actor_lr``)
before anything is queued. Where a job writes is not part of its config: the server gives
every job its own directory.
"""

from __future__ import annotations

import functools
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

from reprdice.config import OptionError, OptionSpec, describe, from_dict, option, to_dict
from reprdice.training.options import (CollectOptions, EvaluateOptions, ImitateOptions,
                                       PretrainOptions, check_paths)

MAX_TEXT = 4096
"""The longest string a config field takes (a path, a choice)."""
MAX_ITEMS = 64
"""The most items of a list field (auxiliary datasets) or a nested config."""


@dataclass(frozen=True, kw_only=True)
class RenderOptions(EvaluateOptions):
    """Evaluate a policy, render videos and a replayable rollout, and project features for
    the inspector."""

    render_episodes: int = option(1, ge=0, le=10)
    """episodes recorded as video and rollout"""
    width: int = option(480, ge=64, le=1920)
    """video width in pixels"""
    height: int = option(360, ge=64, le=1080)
    """video height in pixels"""
    fps: int = option(30, ge=1, le=120)
    """video frame rate"""
    max_steps: int = option(1000, ge=1, le=10_000)
    """steps recorded per episode"""
    projection: bool = True
    """save a 3-D PCA projection of features for the inspector"""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _json_type(spec: OptionSpec) -> Any:
    """The type a JSON config gives for an option: its choices as a Literal, tuples as
    lists, strings bounded in length."""
    annotation = spec.annotation
    arms = (typing.get_args(annotation)
            if typing.get_origin(annotation) in (typing.Union, types.UnionType) else (annotation,))
    nullable = type(None) in arms
    base = next(a for a in arms if a is not type(None))
    choices = spec.choices
    if choices is not None:
        base = Literal[tuple(choices)]  # type: ignore[valid-type]
    elif typing.get_origin(base) is tuple:
        (item, *_) = typing.get_args(base)
        item = typing.Annotated[str, Field(max_length=MAX_TEXT)] if item is str else item
        base = typing.Annotated[list[item], Field(max_length=MAX_ITEMS)]  # type: ignore[valid-type]
    elif typing.get_origin(base) is dict:
        base = typing.Annotated[dict[str, Any], Field(max_length=MAX_ITEMS)]
    elif base is str:
        base = typing.Annotated[str, Field(max_length=MAX_TEXT)]
    return base | None if nullable else base


def model_of(options: type, name: str) -> type[BaseModel]:
    """A pydantic model of an options dataclass's fields (those a submitter sets), with
    each one's type, default, bounds and help."""
    fields: dict[str, Any] = {}
    for spec in describe(options):
        if spec.constraint.server_set:
            continue
        c = spec.constraint
        bounds = {k: v for k, v in (("ge", c.ge), ("gt", c.gt), ("le", c.le), ("lt", c.lt))
                  if v is not None}
        default = ... if spec.required else spec.default
        fields[spec.name] = (_json_type(spec), Field(default, description=spec.doc, **bounds))
    doc = " ".join((options.__doc__ or "").split()).split("``: ", 1)[-1]
    return create_model(name, __base__=_Strict, __doc__=doc, **fields)


@dataclass(frozen=True)
class JobKind:
    name: str
    command: str
    """The ``reprdice`` sub-command whose options the config uses."""
    summary: str
    options: type
    """The options dataclass a config builds."""
    model: type[BaseModel]
    available: bool = True
    """Every kind runs in this install (the field stays for the API's clients)."""


KINDS: dict[str, tuple[str, str, type]] = {
    "collect": ("collect", "record a dataset with a shipped policy", CollectOptions),
    "pretrain": ("pretrain", "pre-train a dynamics representation", PretrainOptions),
    "imitate": ("train", "train an imitation policy", ImitateOptions),
    "evaluate": ("eval", "evaluate a policy, render videos and a replayable rollout",
                 RenderOptions),
}
"""Each job kind: the ``reprdice`` command it corresponds to, a summary, its options."""


@functools.cache
def job_kinds() -> dict[str, JobKind]:
    return {name: JobKind(name, command, summary, options,
                          model_of(options, f"{name.capitalize()}Config"))
            for name, (command, summary, options) in KINDS.items()}


class ConfigError(ValueError):
    """A config that does not validate; ``errors`` are pydantic-style error dicts."""

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        super().__init__("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors))
        self.errors = errors


def _option_error(error: OptionError) -> ConfigError:
    return ConfigError([{"loc": ["config", *error.field.split(".")], "msg": error.message,
                         "type": "value_error"}])


def options_of(kind: str, config: dict[str, Any]) -> Any:
    """The options dataclass of a job's (validated) config."""
    return from_dict(job_kinds()[kind].options, config)


def validate_config(kind: str, config: dict[str, Any],
                    roots: Sequence[Path] | None = None,
                    pending: Callable[[Path], bool] = lambda path: False) -> dict[str, Any]:
    """The normalised config (defaults filled in, paths resolved) or a :class:`ConfigError`
    whose errors' locations start with ``config``. ``roots``: the directories config paths
    must lie in; ``pending(path)``: whether a path that does not exist yet is one a job this
    one waits for will write."""
    entry = job_kinds().get(kind)
    if entry is None:
        raise ConfigError([{"loc": ["kind"], "msg": f"unknown job kind {kind!r}; choose from "
                            f"{', '.join(job_kinds())}", "type": "value_error"}])
    try:
        checked = entry.model.model_validate(config).model_dump(mode="json")
    except ValidationError as error:
        raise ConfigError([{"loc": ["config", *e["loc"]], "msg": e["msg"], "type": e["type"]}
                           for e in error.errors(include_url=False)]) from None
    try:
        options = from_dict(entry.options, checked)
        options = check_paths(options, pending=pending, roots=roots)
    except OptionError as error:
        raise _option_error(error) from None
    return to_dict(options)


def outputs_of(kind: str, config: dict[str, Any], run_dir: Path) -> list[Path]:
    """Where a job writes what later jobs read: its run directory, and for a collect job
    the dataset file."""
    outputs = [run_dir]
    if kind == "collect" and config.get("task"):
        from reprdice.training.jobs import default_collect_path

        outputs.append(default_collect_path(options_of(kind, config)))
    return outputs


def table_columns(kind: str, config: dict[str, Any]) -> dict[str, Any]:
    """The columns the runs table filters on, and the step count progress is measured in."""
    dataset = config.get("expert_dataset") or (
        f"{config['task']}/{config['quality']}" if kind == "collect" else None)
    if kind == "imitate" and not dataset:
        dataset = f"{config['task']}/expert (shipped)"
    return {"algo": config.get("algo") or ({"pretrain": "pretrain"}.get(kind)),
            "task": config.get("task"), "seed": config.get("seed"), "dataset": dataset,
            "total_steps": config.get("steps") if kind in ("imitate", "pretrain") else None}

"""What the training loop needs from an algorithm, and the data every imitation run shares.

An algorithm ("learner") owns its networks, optimisers and samplers and exposes
``next_batch()``, ``update(batch) -> metrics`` (metrics as 0-d tensors, turned into floats
only at log time), ``policy()`` and a ``state_dict`` that resumes it exactly.
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import functools
import inspect
import re
import textwrap
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from reprdice import envs
from reprdice.data import EpisodeDataset, DatasetError, concatenate, load_dataset
from reprdice.policies import ActorPolicy


class Learner(Protocol):
    def next_batch(self) -> Any: ...

    def update(self, batch: Any) -> dict[str, torch.Tensor]: ...

    def policy(self) -> ActorPolicy: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclass
class ImitationData:
    """The expert demonstrations of a run and the auxiliary data it may use."""

    task: str
    expert: EpisodeDataset
    auxiliary: EpisodeDataset | None = None
    provenance: dict[str, Any] = dataclasses.field(default_factory=dict)
    held_out: EpisodeDataset | None = None
    """Expert episodes that the run does not imitate, for diagnostics only (how close the
    policy's actions come to the expert's on states it never trained on); no learner reads
    them."""

    @property
    def obs_dim(self) -> int:
        return self.expert.obs_dim

    @property
    def act_dim(self) -> int:
        return self.expert.act_dim

    def all_episodes(self) -> EpisodeDataset:
        """Expert and auxiliary episodes together (expert first)."""
        if self.auxiliary is None:
            return self.expert
        return concatenate([self.expert, self.auxiliary])


def check_fits_task(dataset: EpisodeDataset, task: str, source: str) -> None:
    spec = envs.get_spec(task)
    if dataset.obs_dim != spec.obs_dim:
        raise DatasetError(f"{source}: observations have {dataset.obs_dim} features but task "
                           f"{task} expects {spec.obs_dim}")
    if dataset.act_dim != spec.act_dim:
        raise DatasetError(f"{source}: actions have {dataset.act_dim} features but task "
                           f"{task} expects {spec.act_dim}")
    recorded = dataset.metadata.get("task")
    if recorded not in (None, task):
        raise DatasetError(f"{source}: dataset was recorded on task {recorded!r}, not {task!r}")


HELD_OUT_EPISODES = 10
"""At most this many expert episodes after the imitated ones are kept as held-out data."""


def load_imitation_data(task: str, expert_episodes: int, expert_dataset: str | None = None,
                        aux_datasets: tuple[str, ...] = (), progress: bool = False,
                        env_options: dict[str, Any] | None = None) -> ImitationData:
    """The first ``expert_episodes`` episodes of the expert data, plus auxiliary datasets.

    Without ``expert_dataset`` the shipped expert data of ``task`` is used (generated on
    first use, with ``env_options``: the Go2's dynamics). Taking the first episodes, not a random draw, keeps every algorithm of a
    comparison on the same demonstrations. Up to :data:`HELD_OUT_EPISODES` of the episodes
    that follow them become :attr:`ImitationData.held_out`.
    """
    if expert_dataset is None:
        from reprdice.experts.collect import ensure_dataset
        expert_path = str(ensure_dataset(task, "expert", progress=progress,
                                         env_options=env_options))
    else:
        expert_path = str(expert_dataset)
    full = load_dataset(expert_path)
    check_fits_task(full, task, expert_path)
    expert = full.take_episodes(expert_episodes)
    held_out_count = min(HELD_OUT_EPISODES, full.num_episodes - expert_episodes)
    held_out = (full.select(range(expert_episodes, expert_episodes + held_out_count))
                if held_out_count > 0 else None)
    auxiliary_sets = []
    for path in aux_datasets:
        aux = load_dataset(path)
        check_fits_task(aux, task, str(path))
        auxiliary_sets.append(aux)
    auxiliary = concatenate(auxiliary_sets) if auxiliary_sets else None
    provenance = {
        "expert_dataset": expert_path,
        "expert_episodes": expert_episodes,
        "expert_transitions": expert.num_transitions,
        "expert_returns": [float(r) for r in expert.episode_returns],
        "held_out_expert_episodes": held_out_count,
        "aux_datasets": [str(p) for p in aux_datasets],
        "aux_transitions": auxiliary.num_transitions if auxiliary else 0,
    }
    return ImitationData(task, expert, auxiliary, provenance, held_out)


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Run a block (network initialisation) under a fixed seed without touching the
    caller's global torch RNG state."""
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        yield


def config_from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Build a frozen config dataclass, with a clear error for unknown or ill-typed fields."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        import difflib

        guesses = [f"{name} (did you mean {close[0]}?)" if close else name
                   for name in unknown
                   for close in [difflib.get_close_matches(name, fields, n=1)]]
        raise ValueError(f"unknown {cls.__name__} field(s): {', '.join(guesses)}; "
                         f"known: {', '.join(fields)}")
    converted = {}
    for name, value in values.items():
        default = getattr(cls(), name)
        converted[name] = _convert(name, value, default)
        if isinstance(default, tuple) and default and isinstance(default[0], int):
            _check_widths(name, converted[name], fields[name].metadata.get("may_be_empty", False))
    return cls(**converted)


def _check_widths(name: str, widths: tuple[int, ...], may_be_empty: bool) -> None:
    # Every tuple-of-int field is a network's hidden widths.
    if not widths and not may_be_empty:
        raise ValueError(f"{name}: needs at least one hidden layer width, e.g. 256,256")
    if any(width < 1 for width in widths):
        raise ValueError(f"{name}: hidden layer widths must be positive, got {widths}")


def choice_field(default: str, choices: tuple[str, ...]) -> Any:
    """A config field that takes one of ``choices``: recorded in the field's metadata so that
    :func:`describe_config` (the CLI's ``reprdice algos``, the dashboard's form) can offer
    them. The config's own check still refuses anything else."""
    if default not in choices:
        raise ValueError(f"default {default!r} is not one of {choices}")
    return dataclasses.field(default=default, metadata={"choices": tuple(choices)})


@dataclass(frozen=True)
class ConfigField:
    """One field of a config dataclass, as ``--set FIELD=VALUE`` takes it."""

    name: str
    type: str
    """The annotation as written, e.g. ``float`` or ``tuple[int, ...]``."""
    default: Any
    """JSON-able: tuples become lists."""
    doc: str
    """The attribute docstring under the field in the source, as plain text (reST roles and
    literals unwrapped), or "" where there is none."""
    choices: tuple[str, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["choices"] = list(self.choices) if self.choices is not None else None
        return out


@functools.cache
def _attribute_docs(cls: type) -> dict[str, str]:
    # Dataclass fields carry no docs at run time; read the string literal written under each
    # annotated field in the class body (base classes first, so a subclass may redefine).
    # Cached: the source does not change while the process runs, and every
    # /api/algorithms request would parse it again. Callers only read the dict.
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue  # no source (e.g. a frozen application): the fields stay undocumented
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for statement, following in zip(body, body[1:]):
            if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                    and isinstance(following, ast.Expr)
                    and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)):
                docs[statement.target.id] = _plain(inspect.cleandoc(following.value.value))
    return docs


def _plain(doc: str) -> str:
    # Read by people in a terminal or a form: ``x`` and :func:`x` become x, and a bare
    # "(:func:`check_x`)" pointer into the code is dropped.
    doc = re.sub(r"\s*\(:\w+:`~?[^`]+`\)", "", doc)
    return re.sub(r"``([^`]+)``", r"\1", re.sub(r":\w+:`~?([^`]+)`", r"\1", doc))


def _jsonable(value: Any) -> Any:
    return [_jsonable(v) for v in value] if isinstance(value, (tuple, list)) else value


def describe_config(cls: type) -> list[ConfigField]:
    """The fields of a config dataclass in declaration order: type, default, doc, choices."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a config dataclass")
    docs, defaults = _attribute_docs(cls), cls()
    return [ConfigField(name=f.name, type=f.type if isinstance(f.type, str) else
                        getattr(f.type, "__name__", str(f.type)),
                        default=_jsonable(getattr(defaults, f.name)), doc=docs.get(f.name, ""),
                        choices=f.metadata.get("choices"))
            for f in dataclasses.fields(cls)]


def _convert(name: str, value: Any, default: Any) -> Any:
    try:
        if isinstance(default, bool):
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                return value.lower() in ("true", "1")
            return bool(value)
        if isinstance(default, int):
            return int(value)
        if isinstance(default, float):
            return float(value)
        if isinstance(default, tuple):
            if isinstance(value, str):  # "32,32"; "" or "()" is the empty tuple
                items = value.split(",") if value.strip() not in ("", "()") else []
            else:
                items = list(value)
            kind = type(default[0]) if default else str
            return tuple(kind(v) for v in items)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: cannot use {value!r} (expected {type(default).__name__})") from None
    return value


def adam(params: Any, lr: float, **kwargs: Any) -> torch.optim.Adam:
    """Adam with the fused kernel: one pass over all parameters instead of several small ops
    per tensor, which matters for these small networks on CPU."""
    return torch.optim.Adam(params, lr=lr, fused=True, **kwargs)


def torch_generator(seed: int, stream: int, device: torch.device | str = "cpu") -> torch.Generator:
    """An independent, reproducible torch stream (``stream`` numbers the uses of one seed)."""
    generator = torch.Generator(device=device)
    generator.manual_seed(int(np.random.SeedSequence([seed, stream]).generate_state(1)[0]))
    return generator


def to_numpy_rng_seed(seed: int, stream: int) -> np.random.Generator:
    """Independent, reproducible numpy streams derived from one run seed."""
    return np.random.default_rng([seed, stream])

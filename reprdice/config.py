"""Options declared once.

Every configurable thing in reprdice (an algorithm's config, the representation's, the
options of each job kind) is a frozen dataclass. Each field is declared once, with:

* its type, as the annotation (``int``, ``float``, ``bool``, ``str``, ``X | None``,
  ``tuple[int, ...]``, ``Literal[...]``, ``dict[str, Any]``);
* its default, bounds and choices, through :func:`option` (a plain default works too);
* its help, as the string literal written under the field (CleanRL's style: the field's
  own docstring *is* its ``--help``).

What is derived from that one declaration: the command line's options
(``reprdice.cli``), the dashboard's job schemas and so ``/openapi.json`` and the launch
form (``app.jobs.kinds``), ``reprdice algos NAME`` and the options reference
(``docs/options.md``). Values are checked where the dataclass is built
(:func:`check_options`, called from ``__post_init__``), so a bad value fails the same way
wherever it comes from; :class:`OptionError` names the field.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import functools
import inspect
import re
import textwrap
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

_MISSING = dataclasses.MISSING
PATH_KINDS = ("dataset", "representation", "policy", "directory")


class OptionError(ValueError):
    """A value an option refuses; ``field`` is the option's name (dotted into nested
    configs, e.g. ``algo_config.actor_lr``)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


@dataclass(frozen=True)
class Constraint:
    """What :func:`option` records in a field's metadata."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | Callable[[], tuple[Any, ...]] | None = None
    """The values allowed, or a function that lists them (e.g. the registered tasks)."""
    min_items: int | None = None
    """Tuples: the fewest items (a network's hidden widths need one)."""
    item_ge: float | None = None
    """Tuples of numbers: the least value of each item."""
    path: str | None = None
    """Strings that name a file or directory: what it must be (one of PATH_KINDS), checked
    where it is submitted (the library opens it only when the job runs)."""
    flag: str | None = None
    """The command line's name for it, where that differs from the field's."""
    server_set: bool = False
    """Set by whoever runs the job (e.g. the run directory), never by a job's submitter."""

    def allowed(self) -> tuple[Any, ...] | None:
        return self.choices() if callable(self.choices) else self.choices


def option(default: Any = _MISSING, *, default_factory: Any = _MISSING,
           ge: float | None = None, gt: float | None = None, le: float | None = None,
           lt: float | None = None,
           choices: tuple[Any, ...] | Callable[[], tuple[Any, ...]] | None = None,
           min_items: int | None = None, item_ge: float | None = None,
           path: str | None = None, flag: str | None = None, server_set: bool = False) -> Any:
    """A dataclass field with its bounds and choices; its help is the docstring under it."""
    if path is not None and path not in PATH_KINDS:
        raise ValueError(f"path kind {path!r} is not one of {PATH_KINDS}")
    if isinstance(choices, tuple) and default is not _MISSING and default not in choices:
        raise ValueError(f"default {default!r} is not one of {choices}")
    constraint = Constraint(ge=ge, gt=gt, le=le, lt=lt, choices=choices, min_items=min_items,
                            item_ge=item_ge, path=path, flag=flag, server_set=server_set)
    return dataclasses.field(default=default, default_factory=default_factory,
                             metadata={"option": constraint})


def constraint_of(field: dataclasses.Field) -> Constraint:
    return field.metadata.get("option", _NO_CONSTRAINT)


_NO_CONSTRAINT = Constraint()


@dataclass(frozen=True)
class OptionSpec:
    """One option as the command line, the API schema and the docs see it."""

    name: str
    annotation: Any
    """The resolved type, e.g. ``int | None`` or ``tuple[str, ...]``."""
    type: str
    """The annotation as text, e.g. ``float`` or ``tuple[int, ...]``."""
    default: Any
    """JSON-able (tuples become lists); ``None`` when there is none and ``required``."""
    required: bool
    doc: str
    """The docstring under the field, as plain text, or ""."""
    constraint: Constraint

    @property
    def choices(self) -> tuple[Any, ...] | None:
        allowed = self.constraint.allowed()
        if allowed is None:
            literal = _literal_values(self.annotation)
            return literal
        return tuple(allowed)

    def to_dict(self) -> dict[str, Any]:
        c = self.constraint
        bounds = {k: v for k, v in (("ge", c.ge), ("gt", c.gt), ("le", c.le), ("lt", c.lt))
                  if v is not None}
        return {"name": self.name, "type": self.type, "default": self.default,
                "required": self.required, "doc": self.doc,
                "choices": list(self.choices) if self.choices is not None else None,
                "bounds": bounds, "path": c.path}


def _literal_values(annotation: Any) -> tuple[Any, ...] | None:
    for arm in _arms(annotation):
        if typing.get_origin(arm) is Literal:
            return typing.get_args(arm)
    return None


def _arms(annotation: Any) -> tuple[Any, ...]:
    """The members of a union (``X | None`` -> (X, NoneType)), or the type alone."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def _type_text(annotation: Any) -> str:
    """``int``, ``float | None``, ``tuple[int, ...]``; a Literal reads as the type of its
    values (its choices are listed apart)."""
    if annotation is type(None):
        return "None"
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_text(arm) for arm in typing.get_args(annotation))
    if origin is Literal:
        return type(typing.get_args(annotation)[0]).__name__
    if origin is not None:
        args = ", ".join("..." if arg is Ellipsis else _type_text(arg)
                         for arg in typing.get_args(annotation))
        return f"{origin.__name__}[{args}]"
    return getattr(annotation, "__name__", str(annotation))


def _jsonable(value: Any) -> Any:
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


@functools.cache
def describe(cls: type) -> tuple[OptionSpec, ...]:
    """The options of a config dataclass, in declaration order."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a config dataclass")
    hints = typing.get_type_hints(cls)
    docs = _attribute_docs(cls)
    specs = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        required = f.default is _MISSING and f.default_factory is _MISSING
        default = (None if required else
                   _jsonable(f.default if f.default is not _MISSING else f.default_factory()))
        specs.append(OptionSpec(name=f.name, annotation=hints[f.name],
                                type=_type_text(hints[f.name]), default=default,
                                required=required, doc=docs.get(f.name, ""),
                                constraint=constraint_of(f)))
    return tuple(specs)


def spec_of(cls: type, name: str) -> OptionSpec:
    return next(s for s in describe(cls) if s.name == name)


@functools.cache
def _attribute_docs(cls: type) -> dict[str, str]:
    # Dataclass fields carry no docs at run time; read the string literal written under each
    # annotated field in the class body (base classes first, so a subclass may redefine).
    # Cached: the source does not change while the process runs.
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


def _number_text(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def check_value(spec: OptionSpec, value: Any) -> None:
    """Raise :class:`OptionError` where ``value`` breaks the option's bounds or choices."""
    c = spec.constraint
    if value is None:
        if type(None) not in _arms(spec.annotation):
            raise OptionError(spec.name, "a value is required")
        return
    choices = spec.choices
    if choices is not None and value not in choices:
        raise OptionError(spec.name, f"{value!r} is not one of "
                                     f"{', '.join(map(str, choices))}")
    numbers = [value] if isinstance(value, (int, float)) and not isinstance(value, bool) else []
    if isinstance(value, tuple):
        if c.min_items is not None and len(value) < c.min_items:
            raise OptionError(spec.name, f"needs at least {c.min_items} item(s), got {value}")
        if c.item_ge is not None and any(v < c.item_ge for v in value):
            raise OptionError(spec.name, f"every item must be at least "
                                         f"{_number_text(c.item_ge)}, got {value}")
    for number in numbers:
        if number != number:  # NaN passes every comparison
            raise OptionError(spec.name, "must be a number, got nan")
        for bound, holds, text in ((c.ge, lambda b: number >= b, "at least"),
                                   (c.gt, lambda b: number > b, "greater than"),
                                   (c.le, lambda b: number <= b, "at most"),
                                   (c.lt, lambda b: number < b, "less than")):
            if bound is not None and not holds(bound):
                raise OptionError(spec.name, f"must be {text} {_number_text(bound)}, "
                                             f"got {_number_text(number)}")


def check_options(instance: Any) -> None:
    """Check every field of a config dataclass against its declaration (call it from
    ``__post_init__``)."""
    for spec in describe(type(instance)):
        check_value(spec, getattr(instance, spec.name))


def convert(spec: OptionSpec, value: Any) -> Any:
    """A value (a string from the command line or ``--set``, or JSON) as the option's type."""
    if value is None:
        return None
    arms = [a for a in _arms(spec.annotation) if a is not type(None)]
    if len(arms) != len(_arms(spec.annotation)) and isinstance(value, str) and \
            value.strip().lower() in ("none", "null"):
        return None
    target = arms[0] if arms else spec.annotation
    try:
        return _convert_to(target, value)
    except (TypeError, ValueError):
        raise OptionError(spec.name, f"cannot use {value!r} (expected {spec.type})") from None


def _convert_to(target: Any, value: Any) -> Any:
    origin = typing.get_origin(target)
    if origin is Literal:
        choices = typing.get_args(target)
        for choice in choices:
            if value == choice or (isinstance(value, str) and str(choice) == value):
                return choice
        return value  # refused, with the choices, by check_value
    if target is bool:
        if isinstance(value, str):
            lowered = value.strip().lower()
            if lowered not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(value)
            return lowered in ("true", "1", "yes")
        if isinstance(value, bool) or value in (0, 1):
            return bool(value)
        raise ValueError(value)
    if target is int:
        if isinstance(value, bool):
            raise ValueError(value)
        if isinstance(value, float):
            if not value.is_integer():
                raise ValueError(value)
            return int(value)
        return int(value)
    if target is float:
        if isinstance(value, bool):
            raise ValueError(value)
        return float(value)
    if target is str:
        if not isinstance(value, str):
            raise TypeError(value)
        return value
    if origin is tuple:
        (item_type, *_rest) = typing.get_args(target) or (str,)
        if isinstance(value, str):  # "32,32"; "" or "()" is the empty tuple
            items = [v for v in value.split(",")] if value.strip() not in ("", "()") else []
        elif isinstance(value, (list, tuple)):
            items = list(value)
        else:
            raise TypeError(value)
        return tuple(_convert_to(item_type, item.strip() if isinstance(item, str) else item)
                     for item in items)
    if origin is dict:
        if not isinstance(value, Mapping):
            raise TypeError(value)
        return dict(value)
    return value


def from_dict(cls: type, values: Mapping[str, Any]) -> Any:
    """Build a config dataclass from JSON or ``--set`` strings: unknown fields (with a
    guess at what was meant), ill-typed values and values out of bounds are an
    :class:`OptionError` naming the field."""
    specs = {s.name: s for s in describe(cls)}
    unknown = sorted(set(values) - set(specs))
    if unknown:
        guesses = [f"{name} (did you mean {close[0]}?)" if close else name
                   for name in unknown
                   for close in [difflib.get_close_matches(name, specs, n=1)]]
        raise OptionError(unknown[0], f"unknown {cls.__name__} field(s): {', '.join(guesses)}; "
                                      f"known: {', '.join(specs)}")
    missing = [spec.name for spec in specs.values() if spec.required and spec.name not in values]
    if missing:
        raise OptionError(missing[0], "a value is required")
    converted = {name: convert(specs[name], value) for name, value in values.items()}
    return cls(**converted)


def to_dict(instance: Any) -> dict[str, Any]:
    """A config dataclass as JSON-able values (tuples become lists)."""
    return {s.name: _jsonable(getattr(instance, s.name)) for s in describe(type(instance))}


def parse_assignments(items: list[str] | tuple[str, ...], flag: str = "--set") -> dict[str, str]:
    """``FIELD=VALUE`` strings (the command line's ``--set``) as a dict of overrides; a
    malformed one is a ValueError naming ``flag``."""
    values = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{flag} expects FIELD=VALUE, got {item!r}")
        values[key.strip()] = value.strip()
    return values


@dataclass(frozen=True)
class Config:
    """Base of the frozen config dataclasses: building one checks every field against its
    declaration. A subclass with rules between fields adds them to ``__post_init__`` after
    calling this one."""

    def __post_init__(self) -> None:
        check_options(self)

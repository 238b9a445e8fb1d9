"""Run management: rename, notes, archive, tags added and removed, delete, one run or many;
and the runs table's query language.

A query is conditions joined by ``and``, each ``FIELD OP VALUE`` with OP one of
``= != < <= > >=`` (``~`` for "contains", on text)::

    algo = bc and score > 50
    actor_lr < 1e-4
    algo_config.hidden = 256,256 and tag = baseline

FIELD is a column of the runs table (``algo``, ``task``, ``seed``, ``kind``, ``status``,
``name``, ``dataset``, ``id``), ``score`` (an imitation run's final normalised score),
``tag``, or a config field: dotted when nested (``algo_config.actor_lr``); a bare name
that is no top-level option is looked for in the algorithm's and the representation's
configs too. A number compares as a number, anything else as text.

The table's own columns are chosen the same way: any config field (its declared default
where a run left it unset, so ``algo_config.lr`` of a run at BC's defaults is 0.001) or a
summary of the run's normalised-score curve, ``score_end`` and ``score_late`` (as a sweep's
table reports them); the table sorts by any of them on the server.
"""

from __future__ import annotations

import json
import re
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from types import NoneType, UnionType
from typing import Any

from sqlalchemy import ColumnElement, Engine, Text, and_, case, cast, func, literal, not_, select
from sqlalchemy.orm import Session

from app.services import jobs
from app.storage.metric_store import read_series
from app.storage.models import Job
from reprdice.training.sweeps import SCORE, run_scores

MAX_NOTES = 20_000
"""The longest notes a run takes, in characters."""
MAX_QUERY = 1000
MAX_CONDITIONS = 20
NESTED_CONFIGS = ("algo_config", "representation_config")
"""Where a bare config field name is also looked for."""

COLUMNS = {"id": Job.id, "algo": Job.algo, "task": Job.task, "seed": Job.seed,
           "kind": Job.kind, "status": Job.status, "name": Job.name, "dataset": Job.dataset}
NUMERIC_COLUMNS = {"id", "seed"}

_CONDITION = re.compile(
    r"^\s*(?P<field>[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)\s*"
    r"(?P<op><=|>=|!=|==|=|<|>|~)\s*(?P<value>.*?)\s*$")


class QueryError(ValueError):
    """A query that does not parse; its message says which condition and why."""


class SortError(QueryError):
    """A sort by something that is no column of the runs table."""


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _compare(column: Any, op: str, value: Any) -> ColumnElement[bool]:
    if op == "~":
        return column.ilike(f"%{value}%")
    return {"=": column == value, "==": column == value, "!=": column != value,
            "<": column < value, "<=": column <= value, ">": column > value,
            ">=": column >= value}[op]


def _config_value(path: list[str], numeric: bool) -> Any:
    element = Job.config[tuple(path)] if len(path) > 1 else Job.config[path[0]]
    return element.as_float() if numeric else element.as_string()


def _condition(text: str) -> ColumnElement[bool]:
    match = _CONDITION.match(text)
    if match is None or not match["value"]:
        raise QueryError(f"{text.strip()!r}: write FIELD OP VALUE, e.g. actor_lr < 1e-4")
    field, op, raw = match["field"], match["op"], match["value"].strip("'\"")
    number = _number(raw)
    numeric = number is not None and op != "~"
    if op in ("<", "<=", ">", ">=") and not numeric:
        raise QueryError(f"{text.strip()!r}: {op} takes a number")
    value: Any = number if numeric else raw
    if field == "score":
        if not numeric:
            raise QueryError(f"{text.strip()!r}: score compares with a number")
        return _compare(jobs.SORTABLE["score"], op, value)
    if field == "tag":
        if op not in ("=", "==", "!=", "~"):
            raise QueryError(f"{text.strip()!r}: a tag takes =, != or ~")
        pattern = f'%"{raw}"%' if op != "~" else f"%{raw}%"
        matched = cast(Job.tags, Text).like(pattern)
        return not_(matched) if op == "!=" else matched
    if field in COLUMNS:
        column = COLUMNS[field]
        if field in NUMERIC_COLUMNS and not numeric and op != "~":
            raise QueryError(f"{text.strip()!r}: {field} compares with a number")
        return _compare(cast(column, Text) if op == "~" else column, op, value)
    path = field.split(".")
    if len(path) > 1:
        candidates = [path]
    else:
        candidates = [path] + [[nested, field] for nested in NESTED_CONFIGS]
    values = [_config_value(candidate, numeric) for candidate in candidates]
    return _compare(func.coalesce(*values) if len(values) > 1 else values[0], op, value)


def parse_query(text: str) -> list[ColumnElement[bool]]:
    """The SQL conditions of a query (see the module's docstring); :class:`QueryError`
    names the condition it cannot read."""
    if len(text) > MAX_QUERY:
        raise QueryError(f"a query has at most {MAX_QUERY} characters")
    parts = [part for part in re.split(r"\s+and\s+", text.strip(), flags=re.IGNORECASE)
             if part.strip()]
    if len(parts) > MAX_CONDITIONS:
        raise QueryError(f"at most {MAX_CONDITIONS} conditions")
    return [_condition(part) for part in parts]


SCORE_COLUMNS = {"score_end": "end", "score_late": "late"}
"""Columns summarising a run's normalised-score curve: its last evaluation, and the mean
of its last 40 % of evaluations."""
SCORE_BATCH = 5000


@dataclass(frozen=True)
class ConfigColumn:
    """A config field as a column of the runs table."""

    path: tuple[str, ...]
    type: str
    """How it sorts: "number" (declared int or float), "boolean" or "text"."""
    defaults: Mapping[str | None, Any] = field(default_factory=dict)
    """The declared default a run that left the field unset has: by algorithm for an
    ``algo_config`` field, under None where it is the same for every run."""


def _sort_type(annotation: Any) -> str:
    if typing.get_origin(annotation) in (typing.Union, UnionType):
        kinds = [a for a in typing.get_args(annotation) if a is not NoneType]
        return _sort_type(kinds[0]) if len(kinds) == 1 else "text"
    return {int: "number", float: "number", bool: "boolean"}.get(annotation, "text")


@cache
def config_columns() -> dict[str, ConfigColumn]:
    """Every config field a column can show, by its dotted name: the job kinds' options,
    the algorithms' (``algo_config.FIELD``) and pre-training's
    (``representation_config.FIELD``)."""
    from app.jobs.kinds import job_kinds
    from reprdice.algos import ALGORITHMS, REPRESENTATION, config_fields
    from reprdice.config import describe

    found: dict[str, ConfigColumn] = {}
    for kind in job_kinds().values():
        for spec in describe(kind.options):
            if spec.name not in NESTED_CONFIGS:
                found.setdefault(spec.name,
                                 ConfigColumn((spec.name,), _sort_type(spec.annotation)))
    by_algorithm: dict[str, dict[str, Any]] = {}
    types: dict[str, set[str]] = {}
    for algo in ALGORITHMS:
        for spec in config_fields(algo):
            by_algorithm.setdefault(spec.name, {})[algo] = spec.default
            types.setdefault(spec.name, set()).add(_sort_type(spec.annotation))
    for name, defaults in by_algorithm.items():
        # A name two algorithms declare with different types sorts as text.
        kind = next(iter(types[name])) if len(types[name]) == 1 else "text"
        found[f"algo_config.{name}"] = ConfigColumn(("algo_config", name), kind, defaults)
    for spec in config_fields(REPRESENTATION):
        found[f"representation_config.{spec.name}"] = ConfigColumn(
            ("representation_config", spec.name), _sort_type(spec.annotation),
            {None: spec.default})
    return found


def resolve_column(name: str) -> ConfigColumn | str:
    """A column by name: ``score_end`` / ``score_late``, or the config field it names (a
    bare name that is no top-level option is looked for in the algorithms' configs, then
    pre-training's). :class:`QueryError` when none has that name."""
    if name in SCORE_COLUMNS:
        return name
    known = config_columns()
    for candidate in (name, *(f"{nested}.{name}" for nested in NESTED_CONFIGS)):
        if candidate in known:
            return known[candidate]
    raise QueryError(f"{name!r} is no column: name a config field (e.g. "
                     f"algo_config.actor_lr) or one of {', '.join(SCORE_COLUMNS)}")


def _column_order(column: ConfigColumn) -> ColumnElement[Any]:
    """The SQL value a run sorts by: its config's, else its algorithm's default."""
    element = Job.config[column.path] if len(column.path) > 1 else Job.config[column.path[0]]
    value = {"number": element.as_float, "boolean": element.as_boolean,
             "text": element.as_string}[column.type]()

    def typed(default: Any) -> Any:
        return {"number": float, "boolean": bool, "text": _text}[column.type](default)

    defaults = {algo: typed(d) for algo, d in column.defaults.items() if d is not None}
    if not defaults:
        return value
    fallback = (literal(defaults[None]) if None in defaults
                else case(defaults, value=Job.algo, else_=None))
    return func.coalesce(value, fallback)


def _text(value: Any) -> str:
    # A list as SQLite's JSON_EXTRACT gives a stored one, so set and default values sort
    # together.
    return json.dumps(value, separators=(",", ":")) if isinstance(value, list) else str(value)


def column_value(job: Job, column: ConfigColumn) -> Any:
    """A run's value of a config column: its config's, else its algorithm's default."""
    value: Any = job.config
    for part in column.path:
        value = value.get(part) if isinstance(value, dict) else None
    if value is None:
        value = column.defaults.get(job.algo, column.defaults.get(None))
    return value


def score_summaries(engine: Engine, job_ids: Sequence[int]) -> dict[int, dict[str, float]]:
    """Each run's ``score_end`` and ``score_late`` from its normalised-score curve; runs
    without one are left out."""
    found = {}
    ids = list(job_ids)
    # In batches: a query takes a bounded number of parameters (SQLite's, PostgreSQL's).
    for start in range(0, len(ids), SCORE_BATCH):
        for series in read_series(engine, ids[start:start + SCORE_BATCH], [SCORE]):
            scores = run_scores(list(zip(series.steps.tolist(), series.values.tolist(),
                                         strict=True)))
            if scores is not None:
                found[series.job_id] = {name: scores[key]
                                        for name, key in SCORE_COLUMNS.items()}
    return found


def column_values(engine: Engine, items: Sequence[Job],
                  columns: Sequence[str]) -> dict[int, dict[str, Any]]:
    """The chosen columns' values of each run (by id); a score column is left out of a run
    without a score curve."""
    resolved = {name: resolve_column(name) for name in columns}
    scores = (score_summaries(engine, [job.id for job in items])
              if any(isinstance(c, str) for c in resolved.values()) else {})
    values: dict[int, dict[str, Any]] = {}
    for job in items:
        row = values[job.id] = {}
        for name, column in resolved.items():
            value = (scores.get(job.id, {}).get(column) if isinstance(column, str)
                     else column_value(job, column))
            if value is not None:
                row[name] = value
    return values


def search_runs(session: Session, *, query: str = "", archived: bool | None = False,
                sort: str = "-id", limit: int = 100, offset: int = 0,
                **filters: Any) -> tuple[list[Job], int]:
    """A page of the runs a query matches (archived ones only when asked for), with the
    runs table's other filters, sorted by a column of the table, a config field or a score
    summary (``-`` first for descending; runs without a value last)."""
    conditions = [and_(*parse_query(query))] if query.strip() else []
    key = sort.lstrip("-")
    if key in jobs.SORTABLE:
        return jobs.list_jobs(session, archived=archived, conditions=conditions, sort=sort,
                              limit=limit, offset=offset, **filters)
    try:
        column = resolve_column(key)
    except QueryError as error:
        raise SortError(str(error)) from None
    if isinstance(column, ConfigColumn):
        return jobs.list_jobs(session, archived=archived, conditions=conditions, sort=sort,
                              limit=limit, offset=offset, order=_column_order(column),
                              **filters)
    # A score summary is read off the curves, outside SQL: every matching run's.
    ids = list(session.scalars(jobs.filtered_jobs(archived=archived, conditions=conditions,
                                                  columns=(Job.id,), **filters)
                               .order_by(Job.id.desc())))
    scores = score_summaries(session.get_bind(), ids)
    scored = sorted((i for i in ids if i in scores), key=lambda i: scores[i][column],
                    reverse=sort.startswith("-"))  # stable: ties stay newest first
    page = (scored + [i for i in ids if i not in scores])[offset:offset + limit]
    found = {job.id: job for job in session.scalars(select(Job).where(Job.id.in_(page)))}
    return [found[i] for i in page], len(ids)


def update_run(session: Session, job_id: int, *, name: str | None = None,
               notes: str | None = None, archived: bool | None = None,
               add_tags: Sequence[str] = (), remove_tags: Sequence[str] = ()) -> Job:
    """Change what is given of a run's name, notes, archived flag and tags."""
    job = jobs.get_job(session, job_id)
    if name is not None:
        job.name = name
    if notes is not None:
        job.notes = notes
    if archived is not None:
        job.archived = archived
    if add_tags or remove_tags:
        job.tags = sorted((set(job.tags) | set(add_tags)) - set(remove_tags))
    return job


BULK_ACTIONS = ("archive", "unarchive", "delete", "add_tags", "remove_tags")


@dataclass(frozen=True)
class BulkOutcome:
    done: list[int]
    refused: dict[int, str]
    """job id -> why it was left as it was (not found, still running)."""


def bulk_action(session: Session, *, ids: Sequence[int], action: str,
                tags: Sequence[str] = ()) -> BulkOutcome:
    """Apply one action to many runs; each run that cannot take it is left alone and
    named with the reason, the others are changed (the caller commits)."""
    if action not in BULK_ACTIONS:
        raise ValueError(f"unknown action {action!r}; choose from {', '.join(BULK_ACTIONS)}")
    done: list[int] = []
    refused: dict[int, str] = {}
    for job_id in dict.fromkeys(ids):
        try:
            if action == "delete":
                jobs.delete_job(session, job_id)
            else:
                update_run(session, job_id,
                           archived={"archive": True, "unarchive": False}.get(action),
                           add_tags=tags if action == "add_tags" else (),
                           remove_tags=tags if action == "remove_tags" else ())
        except (jobs.NotFound, jobs.Conflict) as error:
            refused[job_id] = str(error)
            continue
        done.append(job_id)
    return BulkOutcome(done, refused)


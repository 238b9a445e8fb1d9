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
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import ColumnElement, Text, and_, cast, func, not_
from sqlalchemy.orm import Session

from app.services import jobs
from app.storage.models import Job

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


def search_runs(session: Session, *, query: str = "", archived: bool | None = False,
                **filters: Any) -> tuple[list[Job], int]:
    """A page of the runs a query matches (archived ones only when asked for), with the
    runs table's other filters and sort."""
    return jobs.list_jobs(session, archived=archived, conditions=[and_(*parse_query(query))]
                          if query.strip() else (), **filters)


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


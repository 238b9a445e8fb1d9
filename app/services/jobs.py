"""Job records: create (validated), list and filter, cancel, retry, tags, log tails."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import ColumnElement, Select, Text, cast, func, or_, select
from sqlalchemy.orm import Session

from app.jobs.kinds import ConfigError, outputs_of, table_columns, validate_config
from app.jobs.scheduler import log_path
from app.settings import Settings
from app.storage.models import Job, JobStatus


class NotFound(LookupError):
    pass


class Conflict(ValueError):
    pass


def get_job(session: Session, job_id: int) -> Job:
    job = session.get(Job, job_id)
    if job is None:
        raise NotFound(f"job {job_id} not found")
    return job


def create_job(session: Session, *, settings: Settings, kind: str, config: dict[str, Any],
               name: str = "", tags: list[str] | None = None, after_id: int | None = None,
               parent_id: int | None = None) -> Job:
    linked = {}
    for field, other in (("after_id", after_id), ("parent_id", parent_id)):
        if other is not None:
            linked[field] = session.get(Job, other)
            if linked[field] is None:
                raise ConfigError([{"loc": [field], "msg": f"job {other} not found",
                                    "type": "value_error"}])
    normalised = validate_config(kind, config, roots=settings.allowed_roots(),
                                 pending=_written_by(linked.get("after_id"), settings))
    columns = table_columns(kind, normalised)
    job = Job(kind=kind, config=normalised, name=name or _default_name(kind, normalised),
              tags=list(tags or []), after_id=after_id, parent_id=parent_id,
              status=JobStatus.QUEUED, attempts=0, cancel_requested=False, run_dir="",
              executor=settings.executor, algo=columns["algo"], task=columns["task"],
              seed=columns["seed"], dataset=columns["dataset"],
              total_steps=columns["total_steps"])
    session.add(job)
    session.flush()  # assigns the id the directory is named after
    job.run_dir = str(settings.job_dir(job.id).resolve())
    return job


def _written_by(after: Job | None, settings: Settings) -> Callable[[Path], bool]:
    """Whether a path that does not exist yet is one the job ``after`` will write (a config
    may name the output of the job it waits for)."""
    if after is None:
        return lambda path: False
    outputs = [output.resolve() for output in
               outputs_of(after.kind, after.config, settings.job_dir(after.id))]
    return lambda path: any(path == output or path.is_relative_to(output) for output in outputs)


def _default_name(kind: str, config: dict[str, Any]) -> str:
    if kind == "imitate":
        return f"{config['algo']} {config['task']} seed {config['seed']}"
    if kind == "collect":
        return f"collect {config['task']} {config['quality']}"
    if kind == "evaluate":
        return f"evaluate {Path(str(config['policy'])).name} on {config['task']}"
    return f"{kind} {config.get('task', '')}".strip()


SORTABLE = {"id": Job.id, "status": Job.status, "algo": Job.algo, "task": Job.task,
            "seed": Job.seed, "kind": Job.kind, "created_at": Job.created_at,
            "name": Job.name, "dataset": Job.dataset,
            # An imitation run's final evaluation, as its result records it.
            "score": Job.result["normalized_score"].as_float()}


def list_jobs(session: Session, *, status: str | None = None, kind: str | None = None,
              algo: str | None = None, task: str | None = None, tag: str | None = None,
              q: str | None = None, ids: list[int] | None = None,
              parent_id: int | None = None, sort: str = "-id",
              limit: int = 100, offset: int = 0, archived: bool | None = None,
              sweep_id: int | None = None,
              conditions: Sequence[ColumnElement[bool]] = (),
              order: ColumnElement[Any] | None = None) -> tuple[list[Job], int]:
    """A page of jobs and how many match. ``archived``: only archived (True) or only
    unarchived (False) jobs, None both; ``conditions``: further filters (a parsed query);
    ``order``: what to sort by instead of ``sort``'s column (a config field), in ``sort``'s
    direction, runs without a value last."""
    query = filtered_jobs(status=status, kind=kind, algo=algo, task=task, tag=tag, q=q,
                          ids=ids, parent_id=parent_id, archived=archived, sweep_id=sweep_id,
                          conditions=conditions)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    descending = sort.startswith("-")
    if order is not None:
        first = (order.desc() if descending else order.asc()).nulls_last()
    else:
        column = SORTABLE.get(sort.lstrip("-"), Job.id)
        first = column.desc() if descending else column.asc()
    query = query.order_by(first, Job.id.desc())
    return list(session.scalars(query.limit(limit).offset(offset))), total


def filtered_jobs(*, status: str | None = None, kind: str | None = None,
                  algo: str | None = None, task: str | None = None, tag: str | None = None,
                  q: str | None = None, ids: list[int] | None = None,
                  parent_id: int | None = None, archived: bool | None = None,
                  sweep_id: int | None = None,
                  conditions: Sequence[ColumnElement[bool]] = (),
                  columns: Sequence[Any] = (Job,)) -> Select[Any]:
    """The query of ``columns`` of the jobs the runs table's filters match (see
    :func:`list_jobs`), unordered: the page's query, and the ids a sort done outside SQL
    (by a score curve's summary) orders."""
    query = select(*columns).where(*conditions)
    if archived is not None:
        query = query.where(Job.archived.is_(archived))
    if sweep_id is not None:
        query = query.where(Job.sweep_id == sweep_id)
    if status:
        query = query.where(Job.status.in_(status.split(",")))
    if kind:
        query = query.where(Job.kind.in_(kind.split(",")))
    if algo:
        query = query.where(Job.algo == algo)
    if task:
        query = query.where(Job.task == task)
    if ids:
        query = query.where(Job.id.in_(ids))
    if parent_id is not None:
        query = query.where(Job.parent_id == parent_id)
    if q:
        pattern = f"%{q}%"
        query = query.where(or_(Job.name.ilike(pattern), Job.algo.ilike(pattern),
                                Job.task.ilike(pattern), Job.dataset.ilike(pattern)))
    if tag:
        # Tags are a JSON list; matching the quoted tag inside its text works on SQLite
        # and PostgreSQL alike and needs no extra table.
        query = query.where(cast(Job.tags, Text).like(f'%"{tag}"%'))
    return query


def eta_seconds(job: Job, now: datetime | None = None) -> float | None:
    """Seconds a running job has left at its measured rate: the steps it has done over the
    wall time since it started, applied to the steps left. None when it is not running or
    has no step count or progress yet. The rate counts the start-up (imports, data) too, so
    an early estimate errs long and converges as the run goes."""
    if (job.status != JobStatus.RUNNING or job.started_at is None or not job.total_steps
            or not job.progress_step):
        return None
    started = job.started_at if job.started_at.tzinfo else job.started_at.replace(tzinfo=UTC)
    elapsed = ((now or datetime.now(UTC)) - started).total_seconds()
    if elapsed <= 0:
        return None
    return elapsed / job.progress_step * max(0, job.total_steps - job.progress_step)


def set_tags(session: Session, job_id: int, tags: list[str]) -> Job:
    job = get_job(session, job_id)
    job.tags = sorted(set(tags))
    return job


def retry_job(session: Session, job_id: int) -> Job:
    """Queue a failed or cancelled job again in its own directory: an imitation run
    resumes from its last checkpoint, anything else starts over."""
    job = get_job(session, job_id)
    if job.status not in (JobStatus.FAILED, JobStatus.CANCELLED):
        raise Conflict(f"job {job_id} is {job.status}; only failed or cancelled jobs retry")
    job.status, job.cancel_requested = JobStatus.QUEUED, False
    job.exit_code = job.error = job.result = job.finished_at = job.started_at = None
    job.progress_step = None
    return job


def delete_job(session: Session, job_id: int) -> None:
    job = get_job(session, job_id)
    if job.status in (JobStatus.RUNNING, JobStatus.QUEUED):
        raise Conflict(f"job {job_id} is {job.status}; cancel it first")
    run_dir = Path(job.run_dir)
    session.delete(job)
    shutil.rmtree(run_dir, ignore_errors=True)


def tail_log(job: Job, *, offset: int | None = None, max_bytes: int = 64_000) -> tuple[str, int, int]:
    """``(text, size, start)``: the log from ``offset`` (default: its last ``max_bytes``)."""
    path = log_path(job)
    if not path.exists():
        return "", 0, 0
    size = path.stat().st_size
    start = max(0, size - max_bytes) if offset is None else min(max(0, offset), size)
    with path.open("rb") as handle:
        handle.seek(start)
        data = handle.read(max_bytes)
    # Progress bars redraw with carriage returns; keep only each line's last state.
    text = "\n".join(line.rsplit("\r", 1)[-1] for line in data.decode(errors="replace").split("\n"))
    return text, size, start


def counts(session: Session) -> dict[str, int]:
    rows = session.execute(select(Job.status, func.count()).group_by(Job.status)).all()
    return {status: count for status, count in rows}

"""Sweeps on the queue: a base config crossed with axes (:mod:`reprdice.training.sweeps`),
one child job per cell. A sweep is a record of its own; the scheduler only ever sees its
children, and the sweep's state, progress and score table are derived from them.

Resumable as the shell's ``reprdice sweep`` is: retrying a sweep queues again only its
failed and cancelled children, so a finished cell is never run twice.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from app.jobs.kinds import ConfigError, job_kinds, validate_config
from app.services import jobs, submissions
from app.settings import Settings
from app.storage.metric_store import read_series
from app.storage.models import Job, JobStatus, Sweep
from reprdice.config import OptionError
from reprdice.training.sweeps import SCORE, Cell, expand, score_table


def _located(error: OptionError) -> ConfigError:
    # expand names ``axes.FIELD`` or ``base.FIELD``: under the body's ``config``, an axis
    # by its key in ``axes``, a base field by its path.
    where, _, field = error.field.partition(".")
    path = [field] if where == "axes" else field.split(".")
    return ConfigError([{"loc": ["config", where, *filter(None, path)], "msg": error.message,
                         "type": "value_error"}])


def _cell_errors(cell: Cell, error: ConfigError) -> ConfigError:
    """A child config's refusal, located at the axis that set the refused field, or else
    at the base config's field."""
    located = []
    for entry in error.errors:
        field = ".".join(map(str, entry["loc"][1:]))  # past the leading "config"
        axis = next((axis for axis in cell.values
                     if field == axis or field.startswith(axis + ".")), None)
        where = ["axes", axis] if axis else ["base", *entry["loc"][1:]]
        located.append({**entry, "loc": ["config", *where],
                        "msg": f"{entry['msg']} (cell {cell.index}: {cell.label})"})
    return ConfigError(located)


def plan_cells(settings: Settings, kind: str, base: dict[str, Any],
               axes: dict[str, list[Any]]) -> list[tuple[Cell, dict[str, Any]]]:
    """Every cell with its validated job config (paths confined as any job's); a
    :class:`ConfigError` at ``config.axes.FIELD`` or ``config.base.FIELD`` for the first
    cell refused."""
    entry = job_kinds().get(kind)
    if entry is None:
        raise ConfigError([{"loc": ["kind"], "msg": f"unknown job kind {kind!r}; choose from "
                            f"{', '.join(job_kinds())}", "type": "value_error"}])
    try:
        cells = expand(entry.options, base, axes)
    except OptionError as error:
        raise _located(error) from None
    planned = []
    for cell in cells:
        try:
            planned.append((cell, validate_config(kind, cell.config,
                                                  roots=settings.allowed_roots())))
        except ConfigError as error:
            raise _cell_errors(cell, error) from None
    return planned


def create_sweep(session: Session, *, settings: Settings, user: str, kind: str,
                 base: dict[str, Any], axes: dict[str, list[Any]], name: str = "",
                 tags: Sequence[str] = ()) -> Sweep:
    """The sweep and a queued child job per cell (the caller commits, so nothing is
    created when any cell is refused)."""
    tags = list(tags)
    submissions.check_sizes(settings, name=name, tags=tags, config={"base": base, "axes": axes})
    planned = plan_cells(settings, kind, base, axes)
    submissions.check_queue_room(session, settings, user, adding=len(planned))
    sweep = Sweep(name=name or f"{kind} sweep over {', '.join(axes)}", kind=kind, base=base,
                  axes=axes, launched_by=user)
    session.add(sweep)
    session.flush()
    for cell, config in planned:
        label = f"{sweep.name} [{cell.label}]"
        job = jobs.create_job(session, settings=settings, kind=kind, config=config,
                              name=label[:settings.max_name_length], tags=tags)
        job.sweep_id, job.launched_by = sweep.id, user
    return sweep


def get_sweep(session: Session, sweep_id: int) -> Sweep:
    sweep = session.get(Sweep, sweep_id)
    if sweep is None:
        raise jobs.NotFound(f"sweep {sweep_id} not found")
    return sweep


def children(session: Session, sweep_id: int) -> list[Job]:
    return list(session.scalars(select(Job).where(Job.sweep_id == sweep_id).order_by(Job.id)))


def _value_at(config: dict[str, Any], axis: str) -> Any:
    value: Any = config
    for part in axis.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


def cells_of(sweep: Sweep, members: Sequence[Job]) -> list[Cell]:
    """A cell per child job (indexed by the job's id), its axis values read off its
    config."""
    return [Cell(job.id, {axis: _value_at(job.config, axis) for axis in sweep.axes},
                 job.config) for job in members]


def status_of(members: Sequence[Job]) -> str:
    """The sweep's state from its children's: running while any runs (or some wait after
    others ended), queued while all wait, else failed, cancelled or succeeded."""
    states = Counter(job.status for job in members)
    if states[JobStatus.RUNNING] or (states[JobStatus.QUEUED]
                                     and states[JobStatus.QUEUED] < len(members)):
        return JobStatus.RUNNING
    if states[JobStatus.QUEUED]:
        return JobStatus.QUEUED
    for state in (JobStatus.FAILED, JobStatus.CANCELLED):
        if states[state]:
            return state
    return JobStatus.SUCCEEDED


@dataclass(frozen=True)
class SweepView:
    sweep: Sweep
    status: str
    counts: dict[str, int]
    members: list[Job]
    cells: list[Cell]
    table: list[dict[str, Any]]


def view(session: Session, engine: Engine, sweep_id: int) -> SweepView:
    """The sweep with its children, their states and the score table over their
    normalised-score curves."""
    sweep = get_sweep(session, sweep_id)
    members = children(session, sweep_id)
    cells = cells_of(sweep, members)
    curves = {series.job_id: list(zip(series.steps.tolist(), series.values.tolist(),
                                      strict=True))
              for series in read_series(engine, [job.id for job in members], [SCORE])}
    return SweepView(sweep, status_of(members) if members else JobStatus.SUCCEEDED,
                     dict(Counter(job.status for job in members)), members, cells,
                     score_table(cells, curves))


def summary(sweep: Sweep, members: Sequence[Job]) -> dict[str, Any]:
    """The sweep's record with its state and cell counts (derived from its children)."""
    return {"id": sweep.id, "name": sweep.name, "kind": sweep.kind, "base": sweep.base,
            "axes": sweep.axes, "launched_by": sweep.launched_by,
            "created_at": sweep.created_at, "total": len(members),
            "counts": dict(Counter(job.status for job in members)),
            "status": status_of(members) if members else JobStatus.SUCCEEDED}


def list_sweeps(session: Session, *, limit: int = 100,
                offset: int = 0) -> list[tuple[Sweep, list[Job]]]:
    sweeps = list(session.scalars(select(Sweep).order_by(Sweep.id.desc())
                                  .limit(limit).offset(offset)))
    return [(sweep, children(session, sweep.id)) for sweep in sweeps]


def retry_sweep(session: Session, *, settings: Settings, user: str, sweep_id: int) -> list[int]:
    """Queue again the failed and cancelled children (each resumes as a retried job does);
    finished, queued and running ones are left as they are. The ids retried."""
    get_sweep(session, sweep_id)
    again = [job for job in children(session, sweep_id)
             if job.status in (JobStatus.FAILED, JobStatus.CANCELLED)]
    submissions.check_queue_room(session, settings, user, adding=len(again))
    for job in again:
        jobs.retry_job(session, job.id)
    return [job.id for job in again]


def unfinished(session: Session, sweep_id: int) -> list[int]:
    """The children still queued or running (what cancelling the sweep cancels)."""
    get_sweep(session, sweep_id)
    return [job.id for job in children(session, sweep_id)
            if job.status in (JobStatus.QUEUED, JobStatus.RUNNING)]

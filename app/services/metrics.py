"""Metric curves of jobs, read from the metric store, and batch ingest for workers that
cannot reach the database directly (a cluster executor's remote processes)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.services import jobs
from app.storage.metric_store import MetricWriter, Series, job_keys, read_series


def series(engine: Engine, job_ids: Sequence[int], keys: Sequence[str] | None = None,
           max_points: int | None = None, *, with_wall_time: bool = False) -> list[Series]:
    """The curves of ``keys`` (default all) of the jobs, each downsampled to at most
    ``max_points`` points."""
    return read_series(engine, job_ids, keys, max_points, with_wall_time=with_wall_time)


def job_series(session: Session, engine: Engine, job_id: int,
               keys: Sequence[str] | None = None, max_points: int | None = None, *,
               with_wall_time: bool = False) -> list[Series]:
    """The curves of one job; :class:`jobs.NotFound` when there is no such job."""
    jobs.get_job(session, job_id)
    return series(engine, [job_id], keys, max_points, with_wall_time=with_wall_time)


def metric_keys(engine: Engine, job_ids: Sequence[int]) -> dict[int, list[str]]:
    """The metric names each job has points of."""
    return job_keys(engine, job_ids)


def ingest(session: Session, engine: Engine, job_id: int,
           points: Mapping[str, Sequence[tuple[int, float]]]) -> int:
    """Append a batch of a job's points (steps increasing per key); the number written.
    Like the database sink, it assumes one writer per job: the job's own process."""
    jobs.get_job(session, job_id)
    session.close()  # the write below takes a connection of its own
    return MetricWriter(engine, job_id).write(points)

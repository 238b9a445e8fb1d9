"""Database tables (SQLAlchemy 2.0 typed models). The API's pydantic schemas live in
:mod:`app.api.schemas`.

Metrics are stored compactly: a metric name gets a small integer id once
(``metric_keys``), and the points of one (job, key) pair are packed into chunks of up to
``CHUNK_POINTS`` points, each chunk one row holding two little-endian arrays (int64 steps,
float64 values). A point then costs its 16 bytes plus a share of one row's overhead,
instead of a row per point; the table has no rowid because its primary key is the order
it is always read in. Each chunk also keeps its min/max envelope (1/16 of its points), so
a plot of a curve much longer than the plot is wide never reads the raw points.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any

from sqlalchemy import (JSON, Boolean, DateTime, Dialect, ForeignKey, Index, Integer,
                        LargeBinary, String, Text)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

# 1024 points a chunk: a flush rewrites the open chunk of each key, so smaller chunks write
# less per flush, while a row still carries over a thousand points.
CHUNK_POINTS = 1024
ENVELOPE_BUCKET = 32


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class UTCDateTime(TypeDecorator):
    """A timestamp stored in UTC and always read back timezone-aware. PostgreSQL keeps the
    zone itself; SQLite keeps none, so its values (all written in UTC) come back naive and
    get UTC attached here, rows written before this type included."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            value = value.replace(tzinfo=timezone.utc)
        return value.astimezone(timezone.utc)

    def process_result_value(self, value: datetime | None,
                             dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=timezone.utc)
        return value.astimezone(timezone.utc)


class Base(DeclarativeBase):
    pass


class JobStatus:
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"
    ALL = (QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED)
    FINAL = (SUCCEEDED, FAILED, CANCELLED)


class Job(Base):
    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    status: Mapped[str] = mapped_column(String(16), default=JobStatus.QUEUED)
    name: Mapped[str] = mapped_column(String(200), default="")
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    tags: Mapped[list[str]] = mapped_column(JSON, default=list)
    # Copied out of config so the runs table can filter and sort without parsing JSON.
    algo: Mapped[str | None] = mapped_column(String(64))
    task: Mapped[str | None] = mapped_column(String(64))
    seed: Mapped[int | None] = mapped_column(Integer)
    dataset: Mapped[str | None] = mapped_column(String(500))
    run_dir: Mapped[str] = mapped_column(String(1000), default="")
    after_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    """Runs only once this job has succeeded (pretrain -> imitate -> render chains)."""
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    """The run an evaluate/render job looks at."""
    executor: Mapped[str] = mapped_column(String(32), default="local")
    handle: Mapped[str | None] = mapped_column(String(200))
    """Executor-specific id of the running job (a process group id for local)."""
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    exit_code: Mapped[int | None] = mapped_column(Integer)
    error: Mapped[str | None] = mapped_column(Text)
    progress_step: Mapped[int | None] = mapped_column(Integer)
    total_steps: Mapped[int | None] = mapped_column(Integer)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    launched_by: Mapped[str | None] = mapped_column(String(64))
    """The user whose token submitted the job (None: before users were recorded)."""
    sweep_id: Mapped[int | None] = mapped_column(ForeignKey("sweeps.id", ondelete="SET NULL"))
    """The sweep this job is a cell of."""
    notes: Mapped[str] = mapped_column(Text, default="")
    """The user's notes on the run (markdown)."""
    archived: Mapped[bool] = mapped_column(Boolean, default=False)
    """Hidden from the runs table unless asked for; restorable."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)

    __table_args__ = (
        Index("ix_jobs_status", "status"),
        Index("ix_jobs_kind", "kind"),
        Index("ix_jobs_updated_at", "updated_at"),
        Index("ix_jobs_sweep_id", "sweep_id"),
        # A deleted job's id never goes to a later job: after_id and parent_id links, and
        # anything outside that names a run by id, keep meaning the run they meant.
        # (PostgreSQL's sequences never hand an id out twice anyway.)
        {"sqlite_autoincrement": True},
    )


class Sweep(Base):
    """A base config of one job kind crossed with axes of values; its cells are jobs
    (``Job.sweep_id``), and its state and scores are derived from them."""

    __tablename__ = "sweeps"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    kind: Mapped[str] = mapped_column(String(32))
    base: Mapped[dict[str, Any]] = mapped_column(JSON)
    axes: Mapped[dict[str, Any]] = mapped_column(JSON)
    """axis (a field, dotted when nested) -> the values it takes, in the order given."""
    launched_by: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    __table_args__ = ({"sqlite_autoincrement": True},)


class MetricKey(Base):
    __tablename__ = "metric_keys"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)


class MetricChunk(Base):
    __tablename__ = "metric_chunks"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"),
                                        primary_key=True)
    key_id: Mapped[int] = mapped_column(ForeignKey("metric_keys.id"), primary_key=True)
    chunk: Mapped[int] = mapped_column(Integer, primary_key=True)
    count: Mapped[int] = mapped_column(Integer)
    last_step: Mapped[int] = mapped_column(Integer)
    step_data: Mapped[bytes] = mapped_column(LargeBinary)
    value_data: Mapped[bytes] = mapped_column(LargeBinary)
    envelope_steps: Mapped[bytes | None] = mapped_column(LargeBinary)
    envelope_values: Mapped[bytes | None] = mapped_column(LargeBinary)
    """Min and max of every ENVELOPE_BUCKET points of the chunk (in step order): a
    downsampled read of a long curve reads these instead of the raw points."""

    __table_args__ = ({"sqlite_with_rowid": False},)

"""The worker's metric sink: the library's ``MetricSink`` protocol onto the database.

Points are buffered and written in one transaction at most every ``flush_every_s``
seconds (or when the buffer is large), so a job that logs thousands of points a second
costs the database a few transactions a second; the job row's ``progress_step`` moves with
each flush so the dashboard knows fresh points are there.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

from sqlalchemy import Engine, update

from app.storage.metric_store import MetricWriter
from app.storage.models import Job, utcnow


class DatabaseSink:
    """``track_progress=False`` stores points without moving the job's ``progress_step``:
    for the metrics of a phase with steps of its own (an imitation job's inline
    pre-training), which the job's progress against its updates must not count."""

    def __init__(self, engine: Engine, job_id: int, flush_every_s: float = 0.5,
                 max_buffered: int = 50_000, track_progress: bool = True) -> None:
        self.engine, self.job_id, self.track_progress = engine, job_id, track_progress
        self.flush_every_s, self.max_buffered = flush_every_s, max_buffered
        self._writer = MetricWriter(engine, job_id)
        self._buffer: dict[str, list[tuple[int, float]]] = {}
        self._buffered = 0
        self._last_step: int | None = None
        self._last_flush = time.monotonic()

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        step = int(step)
        for key, value in metrics.items():
            value = float(value)
            self._buffer.setdefault(key, []).append((step, value if math.isfinite(value)
                                                     else math.nan))
        self._buffered += len(metrics)
        self._last_step = step if self._last_step is None else max(self._last_step, step)
        if (self._buffered >= self.max_buffered
                or time.monotonic() - self._last_flush >= self.flush_every_s):
            self.flush()

    def flush(self) -> None:
        self._last_flush = time.monotonic()
        if not self._buffered:
            return
        # Points and the job's progress in one transaction: one commit per flush.
        with self.engine.begin() as connection:
            self._writer.write(self._buffer, connection)
            progress = {"progress_step": self._last_step} if self.track_progress else {}
            connection.execute(update(Job).where(Job.id == self.job_id)
                               .values(**progress, updated_at=utcnow()))
        self._buffer, self._buffered = {}, 0

    def close(self) -> None:
        self.flush()

    def without_progress(self) -> "DatabaseSink":
        """A sink of the same job that leaves its ``progress_step`` alone."""
        return DatabaseSink(self.engine, self.job_id, self.flush_every_s, self.max_buffered,
                            track_progress=False)

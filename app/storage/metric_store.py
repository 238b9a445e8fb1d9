"""Chunked metric storage: batched writes from job processes, fast downsampled reads.

See :mod:`app.storage.models` for the layout. Each job has exactly one writer (its own
process), so a writer keeps the open chunk of each of its keys in memory and rewrites that
one row per flush; readers concatenate a series' chunks in primary-key order and downsample
with a min/max envelope, which keeps spikes visible where an average would hide them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Connection, Engine, select
from sqlalchemy.dialects import postgresql, sqlite

from app.storage.models import CHUNK_POINTS, ENVELOPE_BUCKET, MetricChunk, MetricKey

STEP_DTYPE = np.dtype("<i8")
VALUE_DTYPE = np.dtype("<f8")
WALL_KEY = "wall_time_s"


def _insert(connection: Connection, table):
    return (postgresql.insert(table) if connection.dialect.name == "postgresql"
            else sqlite.insert(table))


def key_ids(connection: Connection, names: Iterable[str]) -> dict[str, int]:
    """Ids of metric names, creating the missing ones."""
    wanted = sorted(set(names))
    if not wanted:
        return {}
    table = MetricKey.__table__
    connection.execute(_insert(connection, table).on_conflict_do_nothing(
        index_elements=["name"]), [{"name": n} for n in wanted])
    rows = connection.execute(select(table.c.name, table.c.id).where(table.c.name.in_(wanted)))
    return dict(rows.all())


@dataclass
class _OpenChunk:
    chunk: int
    steps: np.ndarray
    values: np.ndarray


class MetricWriter:
    """Appends points of one job. A step at or before a key's last stored step replaces
    the stored points from that step on, which is what a run resumed from its checkpoint
    needs (it logs again the steps after the checkpoint)."""

    def __init__(self, engine: Engine, job_id: int) -> None:
        self.engine, self.job_id = engine, job_id
        self._key_ids: dict[str, int] = {}
        self._open: dict[int, _OpenChunk] = {}
        self._statement = None

    def write(self, points: Mapping[str, Sequence[tuple[int, float]]],
              connection: Connection | None = None) -> int:
        """Store ``{key: [(step, value), ...]}`` (steps increasing per key) in one
        transaction (``connection``'s, when given); returns the number of points written."""
        points = {k: v for k, v in points.items() if v}
        if not points:
            return 0
        if connection is None:
            with self.engine.begin() as own:
                return self.write(points, own)
        written = 0
        missing = [k for k in points if k not in self._key_ids]
        if missing:
            self._key_ids.update(key_ids(connection, missing))
        rows = []
        for name, series in points.items():
            key_id = self._key_ids[name]
            steps = np.fromiter((p[0] for p in series), STEP_DTYPE, len(series))
            values = np.fromiter((p[1] for p in series), VALUE_DTYPE, len(series))
            rows += self._append(connection, key_id, steps, values)
            written += len(series)
        connection.execute(self._upsert(connection), rows)
        return written

    def _upsert(self, connection: Connection):
        # Built once per writer: constructing the statement costs more than running it.
        if self._statement is None:
            statement = _insert(connection, MetricChunk.__table__)
            self._statement = statement.on_conflict_do_update(
                index_elements=["job_id", "key_id", "chunk"],
                set_={c: statement.excluded[c] for c in
                      ("count", "last_step", "step_data", "value_data", "envelope_steps",
                       "envelope_values")})
        return self._statement

    def _append(self, connection: Connection, key_id: int, steps: np.ndarray,
                values: np.ndarray) -> list[dict]:
        current = self._open.get(key_id) or self._load_tail(connection, key_id, int(steps[0]))
        if current.steps.size and steps[0] <= current.steps[-1]:
            current = self._truncate(connection, key_id, int(steps[0]))
        rows = []
        offset = 0
        while offset < len(steps):
            room = CHUNK_POINTS - current.steps.size
            if room <= 0:  # full (or written when chunks were larger)
                current = _OpenChunk(current.chunk + 1, steps[:0], values[:0])
                continue
            take = slice(offset, offset + room)
            current = _OpenChunk(current.chunk, np.concatenate([current.steps, steps[take]]),
                                 np.concatenate([current.values, values[take]]))
            offset += room
            envelope_steps, envelope_values = envelope(current.steps, current.values)
            rows.append({"job_id": self.job_id, "key_id": key_id, "chunk": current.chunk,
                         "count": int(current.steps.size), "last_step": int(current.steps[-1]),
                         "step_data": current.steps.tobytes(),
                         "value_data": current.values.tobytes(),
                         "envelope_steps": envelope_steps.tobytes(),
                         "envelope_values": envelope_values.tobytes()})
        self._open[key_id] = current
        return rows

    def _load_tail(self, connection: Connection, key_id: int, first_new_step: int) -> _OpenChunk:
        table = MetricChunk.__table__
        row = connection.execute(
            select(table.c.chunk, table.c.step_data, table.c.value_data)
            .where(table.c.job_id == self.job_id, table.c.key_id == key_id)
            .order_by(table.c.chunk.desc()).limit(1)).first()
        if row is None:
            return _OpenChunk(0, np.empty(0, STEP_DTYPE), np.empty(0, VALUE_DTYPE))
        return _OpenChunk(row.chunk, np.frombuffer(row.step_data, STEP_DTYPE),
                          np.frombuffer(row.value_data, VALUE_DTYPE))

    def _truncate(self, connection: Connection, key_id: int, from_step: int) -> _OpenChunk:
        """Drop stored points at or after ``from_step``; returns the new open chunk."""
        table = MetricChunk.__table__
        where = (table.c.job_id == self.job_id) & (table.c.key_id == key_id)
        rows = connection.execute(
            select(table.c.chunk, table.c.step_data, table.c.value_data)
            .where(where, table.c.last_step >= from_step).order_by(table.c.chunk)).all()
        connection.execute(table.delete().where(where, table.c.last_step >= from_step))
        if not rows:
            return self._load_tail(connection, key_id, from_step)
        first = rows[0]
        steps = np.frombuffer(first.step_data, STEP_DTYPE)
        keep = steps < from_step
        return _OpenChunk(first.chunk, steps[keep],
                          np.frombuffer(first.value_data, VALUE_DTYPE)[keep])


def delete_job_metrics(connection: Connection, job_id: int) -> None:
    table = MetricChunk.__table__
    connection.execute(table.delete().where(table.c.job_id == job_id))


@dataclass
class Series:
    job_id: int
    key: str
    steps: np.ndarray
    values: np.ndarray
    total_points: int
    wall_time_s: np.ndarray | None = None


def job_keys(engine: Engine, job_ids: Sequence[int]) -> dict[int, list[str]]:
    """Metric names each job has points for."""
    if not job_ids:
        return {}
    chunks, keys = MetricChunk.__table__, MetricKey.__table__
    with engine.connect() as connection:
        rows = connection.execute(
            select(chunks.c.job_id, keys.c.name).distinct()
            .join(keys, keys.c.id == chunks.c.key_id)
            .where(chunks.c.job_id.in_(list(job_ids)), chunks.c.chunk == 0)).all()
    result: dict[int, list[str]] = {job_id: [] for job_id in job_ids}
    for job_id, name in rows:
        result[job_id].append(name)
    for names in result.values():
        names.sort()
    return result


def read_series(engine: Engine, job_ids: Sequence[int], keys: Sequence[str] | None = None,
                max_points: int | None = None, with_wall_time: bool = False) -> list[Series]:
    """The series of ``keys`` (all keys when None) of each job, downsampled to at most
    ``max_points`` points each; ``with_wall_time`` adds each point's wall time, read off
    the job's ``wall_time_s`` curve.

    A series whose chunk envelopes alone hold at least ``max_points`` points is
    downsampled from them (the min of minima and max of maxima are the same extremes);
    only shorter series read their raw points.
    """
    if not job_ids:
        return []
    chunks, key_table = MetricChunk.__table__, MetricKey.__table__
    wanted = None if keys is None else set(keys) | ({WALL_KEY} if with_wall_time else set())
    with engine.connect() as connection:
        names = dict(connection.execute(select(key_table.c.id, key_table.c.name)).all())
        where = [chunks.c.job_id.in_(list(job_ids))]
        if wanted is not None:
            where.append(chunks.c.key_id.in_([i for i, n in names.items() if n in wanted]))
        order = (chunks.c.job_id, chunks.c.key_id, chunks.c.chunk)
        columns = (chunks.c.job_id, chunks.c.key_id, chunks.c.count)
        if max_points is None:
            rows = connection.execute(select(*columns, chunks.c.step_data, chunks.c.value_data)
                                      .where(*where).order_by(*order)).all()
            coarse = {}
        else:
            rows = connection.execute(select(*columns, chunks.c.envelope_steps,
                                             chunks.c.envelope_values)
                                      .where(*where).order_by(*order)).all()
            coarse = _group(rows)
            short = [pair for pair, (steps, _, _) in coarse.items() if len(steps) < max_points]
            rows = []
            for job_id, key_id in short:
                rows += connection.execute(
                    select(*columns, chunks.c.step_data, chunks.c.value_data)
                    .where(chunks.c.job_id == job_id, chunks.c.key_id == key_id)
                    .order_by(chunks.c.chunk)).all()
    full = {**coarse, **_group(rows)}
    result = []
    order_of = {job_id: i for i, job_id in enumerate(job_ids)}
    for (job_id, key_id), (steps, values, total) in sorted(
            full.items(), key=lambda item: (order_of[item[0][0]], names[item[0][1]])):
        name = names[key_id]
        if keys is not None and name not in keys:
            continue
        kept_steps, kept_values = downsample(steps, values, max_points)
        wall = None
        wall_id = next((i for i, n in names.items() if n == WALL_KEY), None)
        if with_wall_time and (job_id, wall_id) in full:
            wall_steps, wall_values, _ = full[(job_id, wall_id)]
            wall = np.interp(kept_steps, wall_steps, wall_values)
        result.append(Series(job_id, name, kept_steps, kept_values, total, wall))
    return result


def _group(rows) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray, int]]:
    """Rows of (job_id, key_id, count, steps bytes, values bytes) in chunk order ->
    {(job_id, key_id): (steps, values, points stored)}."""
    parts: dict[tuple[int, int], tuple[list[bytes], list[bytes], list[int]]] = {}
    for job_id, key_id, count, step_data, value_data in rows:
        entry = parts.setdefault((job_id, key_id), ([], [], []))
        entry[0].append(step_data)
        entry[1].append(value_data)
        entry[2].append(count)
    return {pair: (np.frombuffer(b"".join(steps), STEP_DTYPE),
                   np.frombuffer(b"".join(values), VALUE_DTYPE), sum(counts))
            for pair, (steps, values, counts) in parts.items()}


def envelope(steps: np.ndarray, values: np.ndarray,
             bucket: int = ENVELOPE_BUCKET) -> tuple[np.ndarray, np.ndarray]:
    """The minimum and maximum of every ``bucket`` consecutive points, in step order
    (NaNs are skipped; an all-NaN bucket keeps its first point)."""
    n = len(steps)
    if n == 0:
        return steps, values
    buckets = -(-n // bucket)
    padded = np.full(buckets * bucket, np.nan)
    padded[:n] = values
    grid = padded.reshape(buckets, bucket)
    finite = np.isfinite(grid)
    lows = np.where(finite, grid, np.inf).argmin(axis=1)
    highs = np.where(finite, grid, -np.inf).argmax(axis=1)
    base = np.arange(buckets) * bucket
    # Each bucket's two picks in step order; a bucket whose min and max are one point
    # (or all-NaN) keeps it once. Indices are increasing, so no sort is needed.
    pairs = np.stack([base + np.minimum(lows, highs), base + np.maximum(lows, highs)], axis=1)
    keep = np.ones(pairs.shape, dtype=bool)
    keep[:, 1] = pairs[:, 1] != pairs[:, 0]
    index = pairs[keep]
    index = index[index < n]
    return steps[index], values[index]


def downsample(steps: np.ndarray, values: np.ndarray,
               max_points: int | None) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_points`` points: the first, the last, and the minimum and maximum of
    each of ``(max_points - 2) // 2`` equal buckets (in step order)."""
    n = len(steps)
    if max_points is None or n <= max_points:
        return steps, values
    buckets = max(1, (max_points - 2) // 2)
    kept_steps, kept_values = envelope(steps, values, math.ceil(n / buckets))
    if kept_steps[0] != steps[0]:
        kept_steps, kept_values = np.r_[steps[:1], kept_steps], np.r_[values[:1], kept_values]
    if kept_steps[-1] != steps[-1]:
        kept_steps, kept_values = np.r_[kept_steps, steps[-1:]], np.r_[kept_values, values[-1:]]
    return kept_steps, kept_values

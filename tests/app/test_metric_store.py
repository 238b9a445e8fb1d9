"""The chunked metric store: round trips, chunk boundaries, resume, downsampling, size."""

from __future__ import annotations

import numpy as np
import pytest

from app.jobs.sink import DatabaseSink
from app.storage.engine import make_engine, migrate, make_session_factory
from app.storage.metric_store import MetricWriter, downsample, job_keys, read_series
from app.storage.models import CHUNK_POINTS, Job


@pytest.fixture(params=["sqlite", "postgresql"])
def engine(request, tmp_path):
    # The same store on the embedded database and on the cluster's (PostgreSQL).
    url = (f"sqlite:///{tmp_path / 'm.db'}" if request.param == "sqlite"
           else request.getfixturevalue("postgres_database"))
    engine = make_engine(url)
    migrate(engine)
    with make_session_factory(engine)() as session:
        for job_id in (1, 2):
            session.add(Job(id=job_id, kind="imitate", config={}, tags=[], run_dir="",
                            attempts=0, cancel_requested=False, executor="local", name=""))
        session.commit()
    yield engine
    engine.dispose()


def test_round_trip_across_chunk_boundaries(engine):
    writer = MetricWriter(engine, 1)
    steps = np.arange(1, CHUNK_POINTS * 2 + 500)
    for start in range(0, len(steps), 1000):  # batches that straddle chunk ends
        batch = steps[start:start + 1000]
        writer.write({"loss": [(int(s), float(s) * 0.5) for s in batch], "other": [(int(batch[0]), 1.0)]})
    (loss, other) = sorted(read_series(engine, [1]), key=lambda s: s.key)
    assert loss.key == "loss" and other.key == "other"
    np.testing.assert_array_equal(loss.steps, steps)
    np.testing.assert_allclose(loss.values, steps * 0.5)
    assert loss.total_points == len(steps)
    assert job_keys(engine, [1, 2]) == {1: ["loss", "other"], 2: []}


def test_a_fresh_writer_continues_and_a_resumed_run_replaces_later_points(engine):
    MetricWriter(engine, 1).write({"loss": [(s, 1.0) for s in range(1, 11)]})
    MetricWriter(engine, 1).write({"loss": [(s, 2.0) for s in range(11, 21)]})
    # A run resumed from its step-15 checkpoint logs 16.. again: the old 16..20 go.
    MetricWriter(engine, 1).write({"loss": [(s, 3.0) for s in range(16, 18)]})
    (series,) = read_series(engine, [1])
    assert series.steps.tolist() == list(range(1, 18))
    assert series.values.tolist() == [1.0] * 10 + [2.0] * 5 + [3.0] * 2


def test_sink_batches_and_reads_back_nan(engine):
    sink = DatabaseSink(engine, 2, flush_every_s=3600)
    for step in range(1, 101):
        sink.log(step, {"a": step, "b": float("nan") if step == 50 else 1.0, "wall_time_s": step / 10})
    assert read_series(engine, [2]) == []  # nothing flushed before the interval
    sink.close()
    series = {s.key: s for s in read_series(engine, [2], keys=["a", "b"], with_wall_time=True)}
    assert set(series) == {"a", "b"}
    assert np.isnan(series["b"].values[49])
    np.testing.assert_allclose(series["a"].wall_time_s, np.arange(1, 101) / 10)


def test_downsample_keeps_extremes_and_ends():
    steps = np.arange(100_000)
    values = np.sin(steps / 1000.0)
    values[12_345] = 50.0
    kept_steps, kept_values = downsample(steps, values, 1000)
    assert len(kept_steps) <= 1000
    assert kept_steps[0] == 0 and kept_steps[-1] == 99_999
    assert 50.0 in kept_values
    assert np.all(np.diff(kept_steps) > 0)
    assert downsample(steps[:10], values[:10], 1000)[0].tolist() == list(range(10))


def test_bytes_per_point_under_sixty(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'size.db'}")
    migrate(engine)
    with make_session_factory(engine)() as session:
        session.add(Job(id=1, kind="imitate", config={}, tags=[], run_dir="", attempts=0,
                        cancel_requested=False, executor="local", name=""))
        session.commit()
    sink = DatabaseSink(engine, 1, flush_every_s=0.0)
    points = 0
    for step in range(0, 20_000, 10):  # flushed every record: the worst case for chunking
        sink.log(step, {"loss": 1.0, "q": 2.0, "wall_time_s": 3.0})
        points += 3
    sink.close()
    with engine.connect() as connection:
        connection.exec_driver_sql("VACUUM")
        size = connection.exec_driver_sql(
            "SELECT SUM(pgsize) FROM dbstat WHERE name LIKE 'metric_chunks%'").scalar()
    engine.dispose()
    assert size / points < 60, size / points


def test_long_curves_are_downsampled_from_envelopes_with_the_same_extremes(engine):
    steps = np.arange(100_000)
    values = np.cos(steps / 777.0)
    values[54_321], values[99_000] = 9.0, -9.0
    MetricWriter(engine, 1).write({"long": list(zip(steps.tolist(), values.tolist(), strict=True)),
                                   "short": [(0, 1.0), (5, 2.0)]})
    series = {s.key: s for s in read_series(engine, [1], max_points=1000)}
    long = series["long"]
    assert len(long.steps) <= 1000 and long.total_points == 100_000
    assert long.values.max() == 9.0 and long.values.min() == -9.0
    assert long.steps[0] == 0 and long.steps[-1] == 99_999
    assert series["short"].steps.tolist() == [0, 5]  # read raw: fewer points than asked for


def test_migration_0002_fills_envelopes_of_existing_chunks(tmp_path):
    from alembic import command
    from alembic.config import Config

    from app.storage.engine import MIGRATIONS_DIR

    url = f"sqlite:///{tmp_path / 'old.db'}"
    engine = make_engine(url)
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    with engine.begin() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, "0001")
        connection.exec_driver_sql(
            "INSERT INTO jobs (id, kind, status, name, config, tags, run_dir, executor, attempts, "
            "cancel_requested, created_at, updated_at) VALUES (1, 'imitate', 'succeeded', '', '{}', "
            "'[]', '', 'local', 0, 0, '2025-01-01', '2025-01-01')")
        connection.exec_driver_sql("INSERT INTO metric_keys (id, name) VALUES (1, 'loss')")
        steps = np.arange(100, dtype="<i8")
        connection.exec_driver_sql(
            "INSERT INTO metric_chunks VALUES (1, 1, 0, 100, 99, ?, ?)",
            (steps.tobytes(), (steps * 2.0).astype("<f8").tobytes()))
    migrate(engine)  # to head, as the server does at start-up
    (series,) = read_series(engine, [1], max_points=4)
    assert series.total_points == 100 and series.values.max() == 198.0
    engine.dispose()

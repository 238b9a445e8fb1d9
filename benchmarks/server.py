"""Benchmark of the dashboard server's storage and API, against raw SQLite in the same run.

    python benchmarks/server.py            # the full run (a few minutes on 2 cores)
    python benchmarks/server.py --quick    # smaller sizes, for a smoke test
    python benchmarks/server.py --db postgresql+psycopg://USER@HOST/DB   # the cluster's store

Measures, each beside a plain-SQLite baseline (WAL, one narrow row per point):
  * ingest: metric points/s written the way job processes write them (DatabaseSink
    batches), from 1 and from 4 concurrent writer processes;
  * the downsampled read of 20 runs x 100k points (what a compare plot asks for), in
    the store and end to end over HTTP;
  * GET /api/jobs latency under 50 concurrent keep-alive clients on loopback (bounded
    request count), p50/p99 and non-2xx count;
  * bytes per stored point;
  * the runs table's search over 10,000 runs (``--search-runs``): the filter
    ``algo = bc and score > 50``, a sort by a config field and by the late score, each
    against the unfiltered first page measured in the same run, server-side (the app in
    this process, no sockets; ``--search-only`` runs this case alone).
Everything runs on 127.0.0.1 in a temporary directory and stops by itself. With ``--db`` the
store (and the server) use that database instead of the embedded SQLite, which must be
empty: a PostgreSQL database made for the run. The baseline stays raw SQLite.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import secrets
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

KEYS = ("loss", "q_value", "grad_norm", "entropy", "wall_time_s")


# ------------------------------------------------------------------ set-up helpers
def make_jobs(url: str, count: int) -> list[int]:
    from app.storage.engine import make_engine, make_session_factory, migrate
    from app.storage.models import Job

    engine = make_engine(url)
    migrate(engine)
    with make_session_factory(engine)() as session:
        jobs = [Job(kind="imitate", status="succeeded", name=f"bench {i}", tags=["bench"],
                    config={"algo": "bc", "task": "hopper", "seed": i % 5, "steps": 100_000},
                    algo="bc", task="hopper", seed=i % 5, dataset="hopper/expert",
                    run_dir=f"/tmp/bench/{i}", attempts=1, cancel_requested=False,
                    executor="local", total_steps=100_000, progress_step=100_000,
                    result={"return_mean": 1000.0 + i, "normalized_score": 50.0})
                for i in range(count)]
        session.add_all(jobs)
        session.commit()
        ids = [j.id for j in jobs]
    engine.dispose()
    return ids


def raw_connect(path: Path) -> sqlite3.Connection:
    connection = sqlite3.connect(path, timeout=60, isolation_level=None)
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("PRAGMA synchronous=NORMAL")
    connection.execute("CREATE TABLE IF NOT EXISTS points (run INTEGER, key TEXT, step INTEGER, "
                       "value REAL)")
    connection.execute("CREATE INDEX IF NOT EXISTS ix_points ON points (run, key, step)")
    return connection


# ------------------------------------------------------------------ ingest
def _ingest_store(url: str, job_id: int, steps: int, records_per_flush: int, queue) -> None:
    from app.storage.engine import make_engine
    from app.jobs.sink import DatabaseSink

    engine = make_engine(url)
    # flush_every_s=inf with max_buffered: a flush every `records_per_flush` records.
    sink = DatabaseSink(engine, job_id, flush_every_s=float("inf"),
                        max_buffered=records_per_flush * len(KEYS))
    started = time.perf_counter()
    for step in range(steps):
        sink.log(step, {k: 0.5 + step * 1e-6 for k in KEYS})
    sink.close()
    queue.put((steps * len(KEYS), time.perf_counter() - started))
    engine.dispose()


def _ingest_raw(path: str, run: int, steps: int, records_per_flush: int, queue) -> None:
    connection = raw_connect(Path(path))
    started = time.perf_counter()
    batch = []
    for step in range(steps):
        batch += [(run, k, step, 0.5 + step * 1e-6) for k in KEYS]
        if len(batch) >= records_per_flush * len(KEYS) or step == steps - 1:
            connection.execute("BEGIN")
            connection.executemany("INSERT INTO points VALUES (?, ?, ?, ?)", batch)
            connection.execute("COMMIT")
            batch = []
    queue.put((steps * len(KEYS), time.perf_counter() - started))
    connection.close()


def ingest(target, args_of, clients: int) -> float:
    """Points per second over all clients (total points / wall time of the slowest)."""
    context = mp.get_context("spawn")
    queue = context.Queue()
    processes = [context.Process(target=target, args=(*args_of(i), queue)) for i in range(clients)]
    for process in processes:
        process.start()
    results = [queue.get(timeout=600) for _ in processes]
    for process in processes:
        process.join()
    points = sum(r[0] for r in results)
    return points / max(r[1] for r in results)


# ------------------------------------------------------------------ reads
def fill_curves(url: str, raw: sqlite3.Connection, job_ids: list[int], points: int) -> None:
    from app.storage.engine import make_engine
    from app.storage.metric_store import MetricWriter

    engine = make_engine(url)
    steps = np.arange(points, dtype=np.int64) * 10
    values = np.sin(steps / 5000.0) + np.random.default_rng(0).normal(0, 0.1, points)
    series = list(zip(steps.tolist(), values.tolist(), strict=True))
    for run, job_id in enumerate(job_ids):
        MetricWriter(engine, job_id).write({"curve": series})
        raw.execute("BEGIN")
        raw.executemany("INSERT INTO points VALUES (?, ?, ?, ?)",
                        [(10_000 + run, "curve", s, v) for s, v in series])
        raw.execute("COMMIT")
    engine.dispose()


def time_best(fn, repeats: int = 5) -> float:
    """Median of ``repeats`` timed calls after one warm-up (page cache, imports)."""
    fn()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


# ------------------------------------------------------------------ HTTP load
async def _client(port: int, path: str, requests: int, latencies: list[float],
                  failures: list[int]) -> None:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    message = (f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: keep-alive\r\n"
               f"Authorization: Bearer {TOKEN}\r\n\r\n").encode()
    try:
        for _ in range(requests):
            started = time.perf_counter()
            writer.write(message)
            await writer.drain()
            status_line = await reader.readline()
            length = 0
            while True:
                line = await reader.readline()
                if line in (b"\r\n", b""):
                    break
                name, _, value = line.decode().partition(":")
                if name.lower() == "content-length":
                    length = int(value)
            await reader.readexactly(length)
            latencies.append(time.perf_counter() - started)
            code = int(status_line.split()[1])
            if code >= 300:
                failures.append(code)
    finally:
        writer.close()


async def load(port: int, path: str, clients: int, per_client: int) -> tuple[list[float], list[int]]:
    latencies: list[float] = []
    failures: list[int] = []
    await asyncio.wait_for(asyncio.gather(*(_client(port, path, per_client, latencies, failures)
                                            for _ in range(clients))), timeout=600)
    return latencies, failures


def raw_list_latencies(path: Path, clients: int, per_client: int) -> list[float]:
    """The same query over plain sqlite3 from ``clients`` threads (no HTTP, no JSON)."""
    import threading

    latencies: list[float] = []
    lock = threading.Lock()

    def run() -> None:
        connection = sqlite3.connect(path, timeout=60)
        for _ in range(per_client):
            started = time.perf_counter()
            connection.execute("SELECT * FROM jobs ORDER BY id DESC LIMIT 100").fetchall()
            elapsed = time.perf_counter() - started
            with lock:
                latencies.append(elapsed)
        connection.close()

    threads = [threading.Thread(target=run) for _ in range(clients)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return latencies


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


TOKEN = secrets.token_hex(16)
"""The token of the server the benchmark starts (every request carries it, as a user's would)."""


def _get(url: str) -> bytes:
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {TOKEN}"})
    return urllib.request.urlopen(request, timeout=60).read()


def start_server(runs_dir: Path, url: str) -> tuple[subprocess.Popen, int]:
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--runs-dir",
         str(runs_dir), "--db", url, "--viewer-port", str(free_port())],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "OMP_NUM_THREADS": "1", "REPRDICE_VIEWER_ENABLED": "0",
             "REPRDICE_TOKENS": f"bench:{TOKEN}"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            _get(f"http://127.0.0.1:{port}/api/health")
            return process, port
        except OSError:
            time.sleep(0.3)
    process.kill()
    raise RuntimeError("server did not start")


# ------------------------------------------------------------------ runs-table search
SEARCH_ALGOS = ("bc", "valuedice", "reprdice", "demodice")
SEARCH_TARGET_MS = 100.0
"""What the filtered runs page may take server-side."""


def make_search_runs(url: str, count: int, curve_points: int) -> None:
    """``count`` finished imitation runs: algorithms in turn, a normalised score spread
    over 0-100, BC's learning rate varied, and an evaluation curve of ``curve_points``."""
    from app.storage.engine import make_engine, make_session_factory, migrate
    from app.storage.metric_store import MetricWriter
    from app.storage.models import Job

    engine = make_engine(url)
    migrate(engine)
    rng = np.random.default_rng(0)
    scores = rng.uniform(0, 100, count)
    with make_session_factory(engine)() as session:
        jobs = []
        for i in range(count):
            algo = SEARCH_ALGOS[i % len(SEARCH_ALGOS)]
            algo_config = {"lr": float(10 ** rng.uniform(-5, -2))} if algo == "bc" else {}
            jobs.append(Job(
                kind="imitate", status="succeeded", name=f"{algo} hopper seed {i % 10}",
                tags=["bench"], algo=algo, task="hopper", seed=i % 10,
                dataset="hopper/expert (shipped)", run_dir=f"/tmp/bench/{i}", attempts=1,
                cancel_requested=False, executor="local", total_steps=100_000,
                progress_step=100_000,
                config={"algo": algo, "task": "hopper", "seed": i % 10, "steps": 100_000,
                        "eval_every": 10_000, "algo_config": algo_config},
                result={"return_mean": 30.0 * scores[i], "normalized_score": float(scores[i])}))
        session.add_all(jobs)
        session.commit()
        ids = [job.id for job in jobs]
    for job_id, score in zip(ids, scores, strict=True):
        curve = [(10_000 * (k + 1), float(score) * (k + 1) / curve_points)
                 for k in range(curve_points)]
        MetricWriter(engine, job_id).write({"eval/normalized_score": curve})
    engine.dispose()


def search_case(runs: int, curve_points: int = 10,
                repeats: int = 5) -> list[tuple[str, str, str, str]]:
    """Rows of the runs-table search case: each query's median server-side time (ms)
    beside the unfiltered first page's, measured with the same app in this run."""
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings

    with tempfile.TemporaryDirectory(prefix="reprdice-search-") as tmp:
        runs_dir = Path(tmp) / "runs"
        runs_dir.mkdir()
        url = f"sqlite:///{runs_dir / 'reprdice.db'}"
        started = time.perf_counter()
        make_search_runs(url, runs, curve_points)
        print(f"search case: {runs:,} runs written in {time.perf_counter() - started:.0f} s",
              flush=True)
        settings = Settings(runs_dir=runs_dir, database_url=url, viewer_enabled=False,
                            tokens=[f"bench:{TOKEN}"], allowed_hosts=["testserver"])
        with TestClient(create_app(settings),
                        headers={"Authorization": f"Bearer {TOKEN}"}) as client:
            def timed(params: dict[str, str]) -> tuple[float, int]:
                answers: list[dict] = []

                def call() -> None:
                    response = client.get("/api/jobs/search", params=params)
                    assert response.status_code == 200, response.text
                    answers.append(response.json())

                return time_best(call, repeats), answers[-1]["total"]

            baseline, total = timed({"limit": "100"})
            assert total == runs, (total, runs)
            rows = [(f"first page of {runs:,} runs, unfiltered (ms)", f"{baseline * 1e3:.1f}",
                     f"{baseline * 1e3:.1f}", "1.00")]
            for label, params in (
                    ("filter algo = bc and score > 50", {"where": "algo = bc and score > 50"}),
                    ("the same, sorted by -algo_config.lr",
                     {"where": "algo = bc and score > 50", "sort": "-algo_config.lr"}),
                    ("the same, sorted by -score_late (curves)",
                     {"where": "algo = bc and score > 50", "sort": "-score_late"}),
                    ("all runs sorted by -score_late (curves)", {"sort": "-score_late"})):
                elapsed, matched = timed({"limit": "100", **params})
                rows.append((f"{label}: {matched:,} match (ms)", f"{elapsed * 1e3:.1f}",
                             f"{baseline * 1e3:.1f}", f"{elapsed / baseline:.2f}"))
    return rows


def print_table(title: str, rows: list[tuple[str, str, str, str]], base_name: str) -> None:
    width = max(len(r[0]) for r in rows)
    print(f"\n{title}")
    print(f"\n{'measure':{width}s}  {'reprdice':>12s}  {base_name:>12s}  {'ratio':>7s}")
    print("-" * (width + 37))
    for name, ours, base, ratio in rows:
        print(f"{name:{width}s}  {ours:>12s}  {base:>12s}  {ratio:>7s}")


# ------------------------------------------------------------------ main
def dbstat_bytes(path: Path, table_prefix: str) -> int:
    connection = sqlite3.connect(path)
    try:
        connection.execute("VACUUM")
        return int(connection.execute("SELECT SUM(pgsize) FROM dbstat WHERE name LIKE ?",
                                      (f"{table_prefix}%",)).fetchone()[0] or 0)
    finally:
        connection.close()


def store_bytes(url: str, db_path: Path) -> int:
    """On-disk size of the metric store's table (and its indexes and TOAST, on PostgreSQL)."""
    if url.startswith("sqlite"):
        return dbstat_bytes(db_path, "metric_chunks")
    from sqlalchemy import create_engine, text

    engine = create_engine(url, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as connection:
            connection.execute(text("VACUUM FULL metric_chunks"))
            return int(connection.execute(
                text("SELECT pg_total_relation_size('metric_chunks')")).scalar_one())
    finally:
        engine.dispose()


def check_empty(url: str) -> None:
    from sqlalchemy import create_engine, inspect

    engine = create_engine(url)
    try:
        tables = inspect(engine).get_table_names()
    except Exception as error:  # noqa: BLE001 - any driver error: the URL is unusable
        raise SystemExit(f"--db: cannot connect: {error}") from None
    finally:
        engine.dispose()
    if tables:
        raise SystemExit(f"--db: the database must be empty (it has {', '.join(sorted(tables))})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    parser.add_argument("--jobs", type=int, default=1000,
                        help="jobs in the table while GET /api/jobs?limit=100 is loaded (default 1000)")
    parser.add_argument("--db", default=None, metavar="URL",
                        help="an empty database for the store and the server (e.g. PostgreSQL); "
                             "default: SQLite in the temporary directory")
    parser.add_argument("--search-runs", type=int, default=10_000,
                        help="runs in the runs-table search case (default 10000; 0 skips it)")
    parser.add_argument("--search-only", action="store_true",
                        help="run only the runs-table search case")
    options = parser.parse_args()
    if options.search_only:
        search_rows = search_case(options.search_runs)
        print_table(f"runs-table search on SQLite, server-side (target: the filter within "
                    f"{SEARCH_TARGET_MS:.0f} ms)", search_rows, "first page")
        return
    if options.db:
        check_empty(options.db)
    steps = 4_000 if options.quick else 40_000
    curve_points = 10_000 if options.quick else 100_000
    clients, per_client = 50, (4 if options.quick else 40)
    rows: list[tuple[str, str, str, str]] = []

    with tempfile.TemporaryDirectory(prefix="reprdice-bench-") as tmp:
        root = Path(tmp)
        runs_dir = root / "runs"
        runs_dir.mkdir()
        db_path = runs_dir / "reprdice.db"
        # The jobs-list baseline queries a jobs table in SQLite, the store's own when it is
        # SQLite, else a copy of the same rows.
        sqlite_url = f"sqlite:///{db_path}"
        url = options.db or sqlite_url
        raw_path = root / "raw.db"
        raw_connect(raw_path).close()
        job_ids = make_jobs(url, 5)
        records_per_flush = 200  # 1000 points a transaction

        for count in (1, 4):
            # Each writer its own run, as each job process is: 1 writer on run 0, 4 on runs 1-4.
            first = 0 if count == 1 else 1
            ours = ingest(_ingest_store, lambda i, first=first: (url, job_ids[first + i], steps,
                                                    records_per_flush), count)
            base = ingest(_ingest_raw, lambda i, first=first: (str(raw_path), first + i, steps,
                                                  records_per_flush), count)
            rows.append((f"ingest, {count} writer{'s' * (count > 1)} (points/s)", f"{ours:,.0f}",
                         f"{base:,.0f}", f"{ours / base:.2f}"))

        points_stored = 5 * steps * len(KEYS)  # 1 + 4 writers
        ours_bytes = store_bytes(url, db_path) / points_stored
        base_bytes = (dbstat_bytes(raw_path, "points") + dbstat_bytes(raw_path, "ix_points")) / points_stored
        rows.append(("bytes per stored point", f"{ours_bytes:.1f}", f"{base_bytes:.1f}",
                     f"{ours_bytes / base_bytes:.2f}"))

        from app.storage.engine import make_engine
        from app.storage.metric_store import downsample, read_series

        curve_jobs = make_jobs(url, 20)
        raw = raw_connect(raw_path)
        fill_curves(url, raw, curve_jobs, curve_points)
        engine = make_engine(url)
        store_read = time_best(lambda: read_series(engine, curve_jobs, ["curve"], max_points=1000))

        def raw_read() -> None:
            for run in range(20):
                data = np.asarray(raw.execute(
                    "SELECT step, value FROM points WHERE run = ? AND key = 'curve' ORDER BY step",
                    (10_000 + run,)).fetchall())
                downsample(data[:, 0], data[:, 1], 1000)

        base_read = time_best(raw_read)
        rows.append((f"20 runs x {curve_points // 1000}k points, downsampled, store (ms)",
                     f"{store_read * 1e3:.1f}", f"{base_read * 1e3:.1f}",
                     f"{store_read / base_read:.2f}"))
        raw.close()
        engine.dispose()

        process, port = start_server(runs_dir, url)
        try:
            query = "&".join(f"ids={i}" for i in curve_jobs)
            http_url = f"http://127.0.0.1:{port}/api/metrics?{query}&keys=curve&max_points=1000"

            def http_read() -> None:
                body = json.loads(_get(http_url))
                assert len(body["series"]) == 20

            http_time = time_best(http_read)
            rows.append((f"20 runs x {curve_points // 1000}k points, downsampled, HTTP (ms)",
                         f"{http_time * 1e3:.1f}", f"{base_read * 1e3:.1f}",
                         f"{http_time / base_read:.2f}"))

            # A realistic table: the list pages through many finished jobs, not just the 25 above.
            make_jobs(url, max(0, options.jobs - len(job_ids) - len(curve_jobs)))
            if url != sqlite_url:
                make_jobs(sqlite_url, options.jobs)
            asyncio.run(load(port, "/api/jobs?limit=100", 5, 5))  # warm-up
            latencies, failures = asyncio.run(load(port, "/api/jobs?limit=100", clients, per_client))
        finally:
            process.terminate()
            process.wait(timeout=30)
        base_latencies = raw_list_latencies(db_path, clients, per_client)
        for q in (50, 99):
            ours_q, base_q = percentile(latencies, q), percentile(base_latencies, q)
            rows.append((f"GET /api/jobs p{q}, {clients} clients, {options.jobs} jobs (ms)", f"{ours_q * 1e3:.1f}",
                         f"{base_q * 1e3:.2f}", f"{ours_q / base_q:.2f}"))
        rows.append((f"GET /api/jobs non-2xx of {len(latencies)}", str(len(failures)), "-", "-"))

    dialect = url.split(":", 1)[0].split("+", 1)[0]
    print_table(f"store: reprdice on {dialect}", rows, "raw SQLite")
    print("\nraw SQLite: one row per point (run, key, step, value) with an index, WAL, the same "
          "batches; the jobs-list baseline is the bare query from threads (no HTTP, no JSON).")
    if options.search_runs:
        search_rows = search_case(options.search_runs if not options.quick else 1000)
        print_table(f"runs-table search on SQLite, server-side (target: the filter within "
                    f"{SEARCH_TARGET_MS:.0f} ms)", search_rows, "first page")


if __name__ == "__main__":
    main()

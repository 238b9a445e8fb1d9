"""Shared fixtures. Tests run on one torch thread (two collapse when the other core is busy)
and write into temporary directories only. Web-stack fixtures import the app lazily so the
library's tests run without the 'app' extra installed."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import torch

# The library's test helpers (algo_support) serve the app's, the benchmarks' and the lab's
# tests too: importable from every test folder, as this file is (pytest's rootdir conftest).
sys.path.insert(0, str(Path(__file__).resolve().parent / "reprdice"))

os.environ.setdefault("MUJOCO_GL", "egl")
# Jobs started by tests must not fight the machine's other work for threads.
os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _isolated_runs_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Nothing a test does lands in the repository's runs/ directory."""
    runs = tmp_path / "runs"
    monkeypatch.setenv("REPRDICE_RUNS_DIR", str(runs))
    return runs


@pytest.fixture(scope="session")
def hopper_expert_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three episodes of the shipped Hopper expert, collected once per test session."""
    from reprdice.data import save_dataset
    from reprdice.experts.collect import collect

    path = tmp_path_factory.mktemp("data") / "hopper_expert_3.npz"
    save_dataset(collect("hopper", "expert", episodes=3, seed=0), path)
    return path


@pytest.fixture(scope="session")
def tiny_expert_dataset(tmp_path_factory) -> Path:
    """Two expert episodes of Hopper (a few hundred steps): enough to train BC for a test."""
    from reprdice.data import save_dataset
    from reprdice.experts.collect import collect

    path = tmp_path_factory.mktemp("data") / "datasets" / "hopper" / "expert_2ep_seed0.npz"
    save_dataset(collect("hopper", "expert", 2, seed=0), path)
    return path


# The user and token every app test authenticates as (TestClient's requests carry Host
# "testserver", which the test settings allow).
TEST_USER = "tester"
TEST_TOKEN = "test-token-0123456789abcdef"
AUTH_HEADERS = {"Authorization": f"Bearer {TEST_TOKEN}"}


def server_settings(tmp_path: Path, **overrides):
    """Server settings for a test: its own runs dir, the test user's token, no inspector."""
    from app.settings import Settings

    values = {"runs_dir": tmp_path / "runs", "workers": 2, "viewer_enabled": False,
              "poll_interval_s": 0.05, "tokens": [f"{TEST_USER}:{TEST_TOKEN}"],
              "allowed_hosts": ["testserver"], **overrides}
    return Settings(**values)


def authenticated_client(app):
    """A TestClient of ``app`` that sends the test user's token with every request
    (enter it with ``with`` to run the app's lifespan)."""
    from fastapi.testclient import TestClient

    return TestClient(app, headers=AUTH_HEADERS)


class HeldExecutor:
    """An executor that starts nothing: every job it is given stays running until
    cancelled (tests of the API that need no training)."""

    name = "held"

    def __init__(self) -> None:
        self.running: set[str] = set()
        self.cancelled: set[str] = set()

    def start(self, spec) -> str:
        handle = f"held-{spec.job_id}"
        self.running.add(handle)
        return handle

    def poll(self, handle: str) -> int | None:
        return None if handle in self.running else -15

    def failure(self, handle: str) -> str | None:
        return None

    def cancel(self, handle: str) -> None:
        self.running.discard(handle)
        self.cancelled.add(handle)

    def shutdown(self) -> None:
        self.running.clear()


@pytest.fixture
def app_settings(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory):
    # The session's shared datasets live under pytest's base temporary directory: a data
    # root, as a lab's shared data directory would be.
    return server_settings(tmp_path, data_roots=[tmp_path_factory.getbasetemp()])


@pytest.fixture
def client(app_settings) -> Iterator:
    from app.main import create_app

    with authenticated_client(create_app(app_settings)) as test_client:
        yield test_client


# A behaviour-cloning job of a few seconds on Hopper (the API tests' workhorse).
TINY_BC = {"algo": "bc", "task": "hopper", "steps": 200, "log_every": 50,
           "checkpoint_every": 100, "eval_every": 0, "eval_episodes": 2}


def submit_tiny_bc(client, **config) -> int:
    """Submit :data:`TINY_BC` (with ``config``'s changes) through ``client``; its job id."""
    response = client.post("/api/jobs", json={"kind": "imitate",
                                              "config": {**TINY_BC, **config}})
    assert response.status_code == 201, response.text
    return response.json()["id"]


def job_of(client, job_id: int) -> dict:
    """GET /api/jobs/ID through a test client, which must answer 200."""
    response = client.get(f"/api/jobs/{job_id}")
    assert response.status_code == 200, response.text
    return response.json()


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def wait_for(predicate: Callable[[], object], timeout_s: float = 120.0,
             interval_s: float = 0.1, what: str = "condition") -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """A throw-away PostgreSQL server (Debian's postgresql package) for this test session,
    on a free loopback port; its SQLAlchemy URL. PostgreSQL refuses to run as root, so
    under root the server runs as the package's ``postgres`` user."""
    import shutil
    import subprocess
    import tempfile

    binaries = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    initdb = shutil.which("initdb") or (str(binaries[-1]) if binaries else None)
    if initdb is None:
        pytest.skip("PostgreSQL server binaries not installed (Debian package postgresql)")
    pg_ctl = str(Path(initdb).with_name("pg_ctl"))
    as_user: list[str] = []
    base = Path(tempfile.mkdtemp(prefix="reprdice-pg-"))
    if os.geteuid() == 0:
        import pwd

        user = pwd.getpwnam("postgres")
        os.chown(base, user.pw_uid, user.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]
    data, port = base / "data", free_port()
    run = lambda *argv: subprocess.run([*as_user, *argv], check=True, capture_output=True,
                                       timeout=120)
    run(initdb, "-D", str(data), "-A", "trust", "-U", "reprdice", "-E", "UTF8", "--no-sync")
    # fsync off: a test database need not survive a power cut, and it is much faster.
    run(pg_ctl, "-D", str(data), "-l", str(base / "server.log"), "-w", "start", "-o",
        f"-p {port} -k {base} -c listen_addresses=127.0.0.1 -c fsync=off")
    try:
        yield f"postgresql+psycopg://reprdice@127.0.0.1:{port}/postgres"
    finally:
        run(pg_ctl, "-D", str(data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture
def postgres_database(postgres_url: str) -> Iterator[str]:
    """A fresh, empty database on the session's PostgreSQL server; its URL."""
    import uuid

    from sqlalchemy import create_engine, text

    name = f"test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(postgres_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield f"{postgres_url.rsplit('/', 1)[0]}/{name}"
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
        admin.dispose()


def load_script(path: Path, module_name: str):
    """A benchmark or lab script imported by its path (they are not packages), registered
    in sys.modules under ``module_name`` (dataclasses look their module up there)."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module

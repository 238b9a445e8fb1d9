"""The cluster set-up: jobs on a Ray cluster with the database on PostgreSQL, through the
same REST API as the local process pool. The cluster is a real one of a single node, a Ray
head started here (``ray start --head``); PostgreSQL is a throw-away server of Debian's
package (conftest.postgres_url)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import (AUTH_HEADERS, TEST_TOKEN, TEST_USER, TINY_BC, authenticated_client, free_port,
                      group_alive, job_of, server_settings, wait_for)

pytest.importorskip("ray", reason="the Ray executor needs the 'cluster' extra")

REPOSITORY = Path(__file__).resolve().parents[2]


def _benchmark(name: str):
    import importlib.util

    path = REPOSITORY / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[str]:
    """The address of a one-node Ray cluster (2 CPUs) with token authentication on, which
    lives as long as this module, started as the executor benchmark starts its own. This
    process holds the token in its environment, as a server joining the cluster would."""
    ray = pytest.importorskip("ray")
    # Ray's socket paths must stay short: a directory of its own under /tmp.
    temp_dir = Path(tempfile.mkdtemp(prefix="reprdice-ray-"))
    head, address, auth_env = _benchmark("executors").start_ray_head(temp_dir)
    saved = {name: os.environ.get(name) for name in auth_env}
    os.environ.update(auth_env)
    try:
        yield address
    finally:
        if ray.is_initialized():
            ray.shutdown()
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        # The head and every process it started share its process group. A throw-away
        # cluster needs no graceful stop (SIGTERM alone takes the head 35 s here).
        os.killpg(head.pid, signal.SIGKILL)
        head.wait(timeout=60)


def test_the_cluster_refuses_a_client_without_its_token(ray_cluster, tmp_path):
    # A server started without the token (none in the environment, none in ~/.ray) is
    # refused by the head, and `RayExecutor` says in one line how to pass the token.
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH_TOKEN")}
    env.update(HOME=str(tmp_path), RAY_AUTH_MODE="token")
    probe = ("from app.jobs.executors.ray_cluster import RayExecutor\n"
             "try:\n"
             f"    RayExecutor(address={ray_cluster!r})\n"
             "except RuntimeError as error:\n"
             "    print('refused:', error)\n")
    result = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                            text=True, timeout=120, cwd=REPOSITORY)
    assert "refused:" in result.stdout, result.stdout + result.stderr[-2000:]
    message = result.stdout.split("refused:", 1)[1].strip()
    assert "RAY_AUTH_TOKEN" in message and "\n" not in message


@pytest.fixture
def cluster_client(tmp_path, postgres_database, ray_cluster, tiny_expert_dataset):
    from app.jobs.executors import make_executor
    from app.main import create_app

    settings = server_settings(tmp_path, database_url=postgres_database, executor="ray",
                               ray_address=ray_cluster, data_roots=[tiny_expert_dataset.parent])
    # Made here, on the main thread, as `reprdice serve` does (see RayExecutor._connect).
    with authenticated_client(create_app(settings, make_executor(settings))) as client:
        yield client


def test_jobs_run_cancel_and_resume_on_ray_with_postgresql(cluster_client, tiny_expert_dataset):
    client = cluster_client
    health = client.get("/api/health").json()
    assert health["executor"] == "ray" and health["database"] == "postgresql"

    done_id = client.post("/api/jobs", json={"kind": "imitate", "config": {
        **TINY_BC, "expert_dataset": str(tiny_expert_dataset)}}).json()["id"]
    long_config = {**TINY_BC, "expert_dataset": str(tiny_expert_dataset), "steps": 10_000_000,
                   "log_every": 100, "checkpoint_every": 100}
    long_id = client.post("/api/jobs", json={"kind": "imitate", "config": long_config}).json()["id"]

    done = wait_for(lambda: (j := job_of(client, done_id))["status"] in
                    ("succeeded", "failed", "cancelled") and j, timeout_s=180, what="the short job")
    log = client.get(f"/api/jobs/{done_id}/logs").json()["text"]
    assert done["status"] == "succeeded", (done["error"], log[-3000:])
    assert done["executor"] == "ray" and done["result"]["steps"] == 200
    (loss,) = client.get(f"/api/jobs/{done_id}/metrics",
                         params={"keys": ["bc/loss"]}).json()["series"]
    assert loss["steps"] == [50, 100, 150, 200]  # written by the worker into PostgreSQL

    running = wait_for(lambda: (j := job_of(client, long_id))["progress_step"] and j,
                       timeout_s=180, what="the long job's first metrics")
    assert running["status"] == "running"
    from app.storage.models import Job

    with client.app.state.sessions() as session:
        handle = session.get(Job, long_id).handle
    executor = client.app.state.scheduler.executor
    worker = executor.node_of(handle)
    assert worker is not None and worker["node_id"] and group_alive(worker["pid"])
    assert client.post(f"/api/jobs/{long_id}/cancel").json()["status"] == "cancelled"
    assert not group_alive(worker["pid"])
    assert executor.node_of(handle) is None  # the job's actor is gone with it
    steps_before = client.get(f"/api/jobs/{long_id}/metrics",
                              params={"keys": ["bc/loss"]}).json()["series"][0]["steps"]

    assert client.post(f"/api/jobs/{long_id}/retry").json()["status"] == "queued"
    wait_for(lambda: (j := job_of(client, long_id))["attempts"] == 2 and
             (j["progress_step"] or 0) > steps_before[-1], timeout_s=180,
             what="the retried job to go on past its checkpoint")
    client.post(f"/api/jobs/{long_id}/cancel")
    log = client.get(f"/api/jobs/{long_id}/logs").json()["text"]
    assert log.count("reprdice job") >= 2
    steps_after = client.get(f"/api/jobs/{long_id}/metrics",
                             params={"keys": ["bc/loss"]}).json()["series"][0]["steps"]
    assert steps_after == sorted(set(steps_after))  # the resumed run wrote no step twice


def test_a_job_no_node_can_take_waits_then_fails_saying_why(tmp_path, postgres_database,
                                                            ray_cluster, tiny_expert_dataset):
    from app.jobs.executors.ray_cluster import RayExecutor
    from app.main import create_app

    settings = server_settings(tmp_path, database_url=postgres_database, executor="ray",
                               ray_address=ray_cluster, data_roots=[tiny_expert_dataset.parent])
    # The cluster has 2 CPUs; these jobs ask for 3, so no node can ever take them.
    executor = RayExecutor(address=ray_cluster, cpus_per_job=3, start_timeout_s=3)
    with authenticated_client(create_app(settings, executor)) as client:
        config = {**TINY_BC, "expert_dataset": str(tiny_expert_dataset)}
        waiting_id, cancelled_id = (
            client.post("/api/jobs", json={"kind": "imitate", "config": config}).json()["id"]
            for _ in range(2))
        # Both are handed to Ray at once: starting one does not hold up the queue.
        wait_for(lambda: job_of(client, cancelled_id)["status"] == "running", timeout_s=5,
                 interval_s=0.02, what="the second job to be handed to Ray")
        assert job_of(client, waiting_id)["status"] == "running"
        assert client.post(f"/api/jobs/{cancelled_id}/cancel").json()["status"] == "cancelled"

        failed = wait_for(lambda: (j := job_of(client, waiting_id))["status"] != "running" and j,
                          timeout_s=30, what="the waiting job to give up")
        assert failed["status"] == "failed" and failed["progress_step"] is None
        assert failed["error"] == "could not start: no Ray node had 3 CPUs and 0 GPUs free for 3 s"
        log = client.get(f"/api/jobs/{waiting_id}/logs").json()["text"]
        assert "could not start on Ray: no Ray node had 3 CPUs" in log
        assert job_of(client, cancelled_id)["status"] == "cancelled"
    import ray

    named = ray.util.list_named_actors(all_namespaces=True)
    assert not [a for a in named if a["namespace"] == "reprdice"]  # neither actor is left


def test_a_cluster_address_with_the_embedded_database_is_refused(tmp_path, capsys):
    from pydantic import ValidationError

    from app.cli import main
    from app.settings import Settings

    with pytest.raises(ValidationError, match="database every node reaches"):
        Settings(runs_dir=tmp_path, executor="ray", ray_address="auto")
    # With no address Ray runs on this machine only, where SQLite is fine.
    assert Settings(runs_dir=tmp_path, executor="ray").executor == "ray"

    assert main(["serve", "--runs-dir", str(tmp_path), "--executor", "ray",
                 "--ray-address", "auto"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("reprdice serve: error: database_url:") and "\n" not in error
    assert not (tmp_path / "reprdice.db").exists()  # refused before anything was written


def _serve(runs_dir: Path, database_url: str, address: str, port: int,
           data_root: Path) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "REPRDICE_TOKENS": f"{TEST_USER}:{TEST_TOKEN}"}
    server = subprocess.Popen(
        [str(Path(sys.executable).with_name("reprdice")), "serve", "--port", str(port),
         "--runs-dir", str(runs_dir), "--db", database_url, "--executor", "ray",
         "--ray-address", address, "--workers", "2", "--viewer-port", "0",
         "--data-root", str(data_root)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    import httpx

    def healthy() -> bool:
        try:
            return httpx.get(f"http://127.0.0.1:{port}/api/health", headers=AUTH_HEADERS,
                             timeout=2).status_code == 200
        except httpx.HTTPError:
            return False

    wait_for(lambda: healthy() or server.poll() is not None, timeout_s=120, what="the server")
    assert server.poll() is None, "the server exited at start-up"
    return server


@pytest.mark.slow
def test_a_job_outlives_a_crashed_server_and_the_next_server_follows_it(
        tmp_path, postgres_database, ray_cluster, tiny_expert_dataset):
    import httpx

    port = free_port()
    base = f"http://127.0.0.1:{port}/api"
    first = _serve(tmp_path / "runs", postgres_database, ray_cluster, port,
                   tiny_expert_dataset.parent)
    try:
        job_id = httpx.post(f"{base}/jobs", headers=AUTH_HEADERS, json={
            "kind": "imitate", "config": {**TINY_BC, "expert_dataset": str(tiny_expert_dataset),
                                          "steps": 10_000_000, "log_every": 100}}).json()["id"]
        wait_for(lambda: httpx.get(f"{base}/jobs/{job_id}",
                                   headers=AUTH_HEADERS).json()["progress_step"],
                 timeout_s=180, what="the job's first metrics")
    finally:
        os.killpg(first.pid, signal.SIGKILL)  # a crash: no shutdown, no cancel
        first.wait(timeout=30)
    time.sleep(1)
    second = _serve(tmp_path / "runs", postgres_database, ray_cluster, port,
                   tiny_expert_dataset.parent)
    try:
        job_of_server = lambda: httpx.get(f"{base}/jobs/{job_id}", headers=AUTH_HEADERS).json()
        step = job_of_server()["progress_step"]
        later = wait_for(lambda: (j := job_of_server())["progress_step"] > step and j,
                         timeout_s=60, what="more progress")
        assert later["status"] == "running" and later["attempts"] == 1  # the same process
        cancelled = httpx.post(f"{base}/jobs/{job_id}/cancel", headers=AUTH_HEADERS).json()
        assert cancelled["status"] == "cancelled"
    finally:
        os.killpg(second.pid, signal.SIGTERM)
        second.wait(timeout=60)

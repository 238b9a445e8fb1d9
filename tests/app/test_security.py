"""Safe to share: tokens on every call (and the browser's login cookie), same-origin checks
on every change, the Host allow-list, files that never leave the job directory, limits on
sizes, the queue and the submission rate, a contract that holds at the edges (ids, NUL,
time zones, documented status codes), ids never reused, and orphaned workers matched by
start time as well as pid.

Jobs here never run: a stand-in executor takes them and keeps them "running", so the
tests need no training and no worker processes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import (AUTH_HEADERS, TEST_TOKEN, TEST_USER, HeldExecutor, authenticated_client,
                      group_alive, server_settings, wait_for)

READER_TOKEN = "reader-token-0123456789abcdef"
OTHER_TOKEN = "other-token-0123456789abcdefg"
EVIL = "http://evil.example"
# A config that validates without any file: BC on the shipped Hopper demonstration.
QUICK = {"kind": "imitate", "config": {"algo": "bc", "task": "hopper", "expert_episodes": 1,
                                       "steps": 100}}


def _app(tmp_path: Path, **overrides):
    from app.main import create_app

    values = {"tokens": [f"{TEST_USER}:{TEST_TOKEN}", f"reader:{READER_TOKEN}:read",
                         f"other:{OTHER_TOKEN}"], "workers": 1, **overrides}
    return create_app(server_settings(tmp_path, **values), HeldExecutor())


@pytest.fixture
def app(tmp_path):
    return _app(tmp_path)


@pytest.fixture
def anonymous(app):
    """A client of the app with no credentials at all."""
    from fastapi.testclient import TestClient

    with TestClient(app) as client:
        yield client


@pytest.fixture
def client(app):
    with authenticated_client(app) as authenticated:
        yield authenticated


def _submit(client, **extra) -> int:
    response = client.post("/api/jobs", json={**QUICK, **extra})
    assert response.status_code == 201, response.text
    return response.json()["id"]


# ------------------------------------------------------------------ authentication
@pytest.mark.parametrize("method, path", [
    ("get", "/api/jobs"), ("get", "/api/jobs/1"), ("get", "/api/health"),
    ("get", "/api/events"), ("get", "/api/jobs/1/artifacts"),
    ("get", "/api/jobs/1/artifacts/config.json"), ("get", "/api/jobs/1/logs"),
    ("get", "/api/metrics?ids=1"), ("get", "/api/datasets"), ("get", "/api/viewer"),
    ("get", "/api/session"), ("post", "/api/jobs/1/cancel"), ("post", "/api/demo"),
    ("get", "/viewer/")])
def test_a_request_without_a_token_gets_401(anonymous, method, path):
    # The dashboard's own header passes the origin check: what stops these is the token.
    response = getattr(anonymous, method)(path, headers={"X-Requested-With": "reprdice"})
    assert response.status_code == 401, response.text
    assert response.headers["www-authenticate"] == "Bearer"


def test_a_wrong_token_gets_401_and_a_right_one_names_its_user(anonymous):
    wrong = anonymous.get("/api/jobs", headers={"Authorization": "Bearer not-a-token-at-all"})
    assert wrong.status_code == 401
    me = anonymous.get("/api/session", headers=AUTH_HEADERS).json()
    assert me == {"user": TEST_USER, "can_write": True, "auth": True}


def test_the_browser_logs_in_once_with_an_httponly_strict_cookie(anonymous):
    own = {"Origin": "http://testserver"}  # what a browser sends with the login page's POST
    assert anonymous.post("/api/session", json={"token": TEST_TOKEN}).status_code == 403
    assert anonymous.post("/api/session", json={"token": "nope-nope-nope-nope"},
                          headers=own).status_code == 401
    page = anonymous.get("/ui/index.html", follow_redirects=False)
    assert page.status_code == 303 and page.headers["location"].startswith("/ui/login.html?next=")
    assert anonymous.get("/ui/login.html").status_code == 200  # the login page itself is open

    login = anonymous.post("/api/session", json={"token": TEST_TOKEN}, headers=own)
    assert login.status_code == 200 and login.json()["user"] == TEST_USER
    cookie = login.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/" in cookie
    # From now on the cookie alone is enough, for pages, the API and the live events.
    assert anonymous.get("/ui/index.html", follow_redirects=False).status_code == 200
    assert anonymous.get("/api/jobs").status_code == 200
    assert anonymous.get("/api/session").json()["user"] == TEST_USER
    logout = anonymous.delete("/api/session", headers={"X-Requested-With": "reprdice"})
    assert logout.status_code == 200
    assert anonymous.get("/api/jobs").status_code == 401


def test_the_start_up_link_logs_in_and_drops_the_token_from_the_address(anonymous):
    response = anonymous.get(f"/ui/run.html?id=3&token={TEST_TOKEN}", follow_redirects=False)
    assert response.status_code == 303
    assert response.headers["location"] == "/ui/run.html?id=3"
    assert "HttpOnly" in response.headers["set-cookie"]
    assert anonymous.get("/api/jobs").status_code == 200
    stale = anonymous.get("/?token=stale-token-0123456789", follow_redirects=False)
    assert "refused=1" in stale.headers["location"]


def test_a_generated_token_when_none_is_configured(tmp_path):
    from app.main import create_app

    app = create_app(server_settings(tmp_path, tokens=[]), HeldExecutor())
    generated = app.state.tokens.generated
    assert generated and len(generated) >= 32
    from fastapi.testclient import TestClient

    with TestClient(app) as client:
        assert client.get("/api/jobs").status_code == 401
        assert client.get("/api/jobs", headers={"Authorization": f"Bearer {generated}"}
                          ).status_code == 200


def test_without_tokens_on_loopback_every_request_is_the_local_user(tmp_path):
    from fastapi.testclient import TestClient

    with TestClient(_app(tmp_path, auth=False)) as anonymous:
        me = anonymous.get("/api/session").json()
        assert me["auth"] is False and me["can_write"]
        job_id = anonymous.post("/api/jobs", json=QUICK,
                                headers={"X-Requested-With": "reprdice"}).json()["id"]
        assert anonymous.get(f"/api/jobs/{job_id}").json()["launched_by"] == me["user"]
        # The origin check does not depend on tokens.
        assert anonymous.post("/api/demo", headers={"Origin": EVIL}).status_code == 403


def test_a_read_only_token_reads_everything_and_changes_nothing(client):
    job_id = _submit(client)
    reader = {"Authorization": f"Bearer {READER_TOKEN}"}
    assert client.get(f"/api/jobs/{job_id}", headers=reader).status_code == 200
    assert client.get("/api/session", headers=reader).json()["can_write"] is False
    for path in (f"/api/jobs/{job_id}/cancel", "/api/demo", "/api/jobs"):
        response = client.post(path, headers=reader, json=QUICK)
        assert response.status_code == 403 and "read-only" in response.json()["detail"]
    assert client.get(f"/api/jobs/{job_id}").json()["status"] != "cancelled"


def test_jobs_record_the_user_who_launched_them(client):
    mine = _submit(client)
    theirs = client.post("/api/jobs", json=QUICK,
                         headers={"Authorization": f"Bearer {OTHER_TOKEN}"}).json()["id"]
    assert client.get(f"/api/jobs/{mine}").json()["launched_by"] == TEST_USER
    assert client.get(f"/api/jobs/{theirs}").json()["launched_by"] == "other"
    demo = client.post("/api/demo").json()["id"]
    assert client.get(f"/api/jobs/{demo}").json()["launched_by"] == TEST_USER


# ------------------------------------------------------------------ origin and host
@pytest.mark.parametrize("action", ["cancel", "retry", "demo", "tags", "delete", "submit"])
def test_a_cross_site_request_that_changes_something_gets_403(client, action):
    job_id = _submit(client)
    client.post(f"/api/jobs/{job_id}/cancel")  # cancelled: retry and delete could act
    before = client.get("/api/jobs").json()
    call = {"cancel": ("post", f"/api/jobs/{job_id}/cancel", None),
            "retry": ("post", f"/api/jobs/{job_id}/retry", None),
            "demo": ("post", "/api/demo", None),
            "tags": ("put", f"/api/jobs/{job_id}/tags", {"tags": ["x"]}),
            "delete": ("delete", f"/api/jobs/{job_id}", None),
            "submit": ("post", "/api/jobs", QUICK)}[action]
    method, path, body = call
    for headers in ({"Origin": EVIL}, {"Referer": f"{EVIL}/page.html"}, {"Origin": "null"}):
        response = client.request(method, path, json=body, headers=headers)
        assert response.status_code == 403, (headers, response.text)
    assert client.get("/api/jobs").json() == before  # nothing changed


def test_cookie_credentials_need_an_origin_of_this_server(anonymous):
    anonymous.post("/api/session", json={"token": TEST_TOKEN},
                   headers={"Origin": "http://testserver"})
    # A form or fetch of another site without Origin or Referer: the cookie alone is not
    # enough to change anything ...
    assert anonymous.post("/api/demo").status_code == 403
    # ... while the dashboard's own requests (same Origin, or its header) go through.
    assert anonymous.post("/api/demo", headers={"Origin": "http://testserver"}).status_code == 201
    assert anonymous.post("/api/demo", headers={"X-Requested-With": "reprdice"}).status_code == 201
    assert anonymous.post("/api/demo", headers={"Referer": "http://testserver/ui/index.html"}
                          ).status_code == 201


def test_a_host_header_not_on_the_allow_list_gets_403(client):
    # DNS rebinding: the browser sends the attacker's name as Host.
    response = client.get("/api/jobs", headers={"Host": "rebound.evil.example"})
    assert response.status_code == 403 and "allowed_hosts" in response.json()["detail"]
    for host in ("localhost:8000", "127.0.0.1", "[::1]:8000", "testserver"):
        assert client.get("/api/jobs", headers={"Host": host}).status_code == 200, host
    response = client.get("/ui/index.html", headers={"Host": "rebound.evil.example"})
    assert response.status_code == 403


def test_the_host_allow_list_of_an_address_on_every_interface(tmp_path):
    from app.api.guards import HostAllowList
    from app.settings import Settings

    settings = Settings(runs_dir=tmp_path, host="0.0.0.0", tokens=[f"a:{TEST_TOKEN}"],
                        allowed_hosts=["lab.example.org"])
    hosts = HostAllowList(settings)
    assert hosts.allows("192.0.2.7:8000") and hosts.allows("[2001:db8::1]:8000")
    assert hosts.allows("lab.example.org:8000") and hosts.allows("localhost")
    assert not hosts.allows("evil.example") and not hosts.allows("")
    loopback = HostAllowList(Settings(runs_dir=tmp_path))
    assert not loopback.allows("192.0.2.7") and loopback.allows("127.0.0.1:8000")


def test_pages_may_not_be_framed_by_other_sites(client):
    response = client.get("/api/health")
    assert response.headers["x-frame-options"] == "SAMEORIGIN"


# ------------------------------------------------------------------ start-up refusals
def test_a_bind_beyond_loopback_without_a_token_refuses_to_start_in_one_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--host", "0.0.0.0", "--port", "0",
         "--runs-dir", str(tmp_path / "runs")], capture_output=True, text=True, timeout=120,
        env={k: v for k, v in os.environ.items() if not k.startswith("REPRDICE_TOKEN")})
    assert result.returncode == 2, result.stdout + result.stderr
    error = result.stderr.strip()
    assert "\n" not in error and error.startswith("reprdice serve: error:")
    assert "REPRDICE_TOKENS=NAME:TOKEN" in error and "--token-file" in error
    assert not (tmp_path / "runs").exists()  # refused before anything was written


def test_no_auth_and_bad_token_files_are_refused_in_one_line(tmp_path, capsys):
    from app.cli import main

    assert main(["serve", "--host", "0.0.0.0", "--no-auth", "--runs-dir", str(tmp_path)]) == 2
    assert "beyond loopback" in capsys.readouterr().err
    tokens = tmp_path / "tokens"
    tokens.write_text("# lab tokens\nalice:short\n")
    assert main(["serve", "--token-file", str(tokens), "--runs-dir", str(tmp_path),
                 "--viewer-port", "0"]) == 2
    error = capsys.readouterr().err.strip()
    assert "\n" not in error and "token_file" in error and "short" not in error.split(":", 2)[2]


def test_a_token_file_and_roles(tmp_path):
    from app.services.auth import TokenRegistry

    path = tmp_path / "tokens"
    path.write_text(f"# lab\nalice:{TEST_TOKEN}\nbob:{READER_TOKEN}:read\n")
    registry = TokenRegistry.from_settings(server_settings(tmp_path, tokens=[], token_file=path))
    assert registry.lookup(TEST_TOKEN).name == "alice" and registry.lookup(TEST_TOKEN).can_write
    assert registry.lookup(READER_TOKEN).can_write is False
    assert registry.lookup("x" * 30) is None and registry.lookup(None) is None
    assert registry.generated is None


# ------------------------------------------------------------------ files
def test_a_symlink_planted_in_a_job_directory_is_neither_listed_nor_served(client, app):
    job_id = _submit(client)
    run_dir = Path(client.get(f"/api/jobs/{job_id}").json()["run_dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "notes.txt").write_text("mine")
    (run_dir / "passwd").symlink_to("/etc/passwd")
    (run_dir / "etc").symlink_to("/etc", target_is_directory=True)
    listed = {a["path"] for a in client.get(f"/api/jobs/{job_id}/artifacts").json()["items"]}
    assert "notes.txt" in listed
    assert not {"passwd", "etc/passwd", "etc/hostname"} & listed
    for name in ("passwd", "etc/passwd", "../../../../etc/passwd", "etc/hostname"):
        assert client.get(f"/api/jobs/{job_id}/artifacts/{name}").status_code == 404, name
    assert client.get(f"/api/jobs/{job_id}/artifacts/notes.txt").text == "mine"


def test_outputs_outside_the_runs_directory_and_data_roots_are_not_served(client, app):
    from app.storage.models import Job

    job_id = _submit(client)
    with app.state.sessions() as session:
        session.get(Job, job_id).result = {"outputs": ["/etc/passwd"]}
        session.commit()
    assert client.get(f"/api/jobs/{job_id}/artifacts").json()["items"] == []
    assert client.get(f"/api/jobs/{job_id}/artifacts/outputs/passwd").status_code == 404


# ------------------------------------------------------------------ limits
def test_a_body_over_the_limit_gets_413(client):
    huge = {**QUICK, "tags": ["x" * 50] * 40_000}  # about 2 MB
    response = client.post("/api/jobs", json=huge)
    assert response.status_code == 413
    assert client.get("/api/jobs").json()["total"] == 0


def test_names_tags_and_configs_over_the_limits_get_422_naming_the_field(tmp_path):
    app = _app(tmp_path, max_name_length=20, max_tags=2, max_tag_length=8,
               max_config_bytes=300)
    with authenticated_client(app) as client:
        cases = [({"name": "n" * 21}, ["body", "name"]),
                 ({"tags": ["a", "b", "c"]}, ["body", "tags"]),
                 ({"tags": ["ok", "much-too-long"]}, ["body", "tags", 1]),
                 ({"config": {**QUICK["config"], "pad": "p" * 400}}, ["body", "config"]),
                 ({"name": "x\x00y"}, ["body", "name"])]
        for extra, loc in cases:
            response = client.post("/api/jobs", json={**QUICK, **extra})
            assert response.status_code == 422, response.text
            assert loc in [e["loc"] for e in response.json()["detail"]], response.json()
        job_id = _submit(client)
        tagged = client.put(f"/api/jobs/{job_id}/tags", json={"tags": ["a", "b", "c"]})
        assert tagged.status_code == 422


def test_a_full_queue_gets_429_with_retry_after(tmp_path):
    app = _app(tmp_path, max_queued_jobs=3, max_queued_jobs_per_user=2)
    with authenticated_client(app) as client:
        first = _submit(client)
        wait_for(lambda: client.get(f"/api/jobs/{first}").json()["status"] == "running",
                 timeout_s=10, what="the first job to start")
        _submit(client)
        _submit(client)  # two queued: this user's share
        refused = client.post("/api/jobs", json=QUICK)
        assert refused.status_code == 429 and int(refused.headers["retry-after"]) > 0
        assert "tester has 2 jobs queued" in refused.json()["detail"]
        other = {"Authorization": f"Bearer {OTHER_TOKEN}"}
        assert client.post("/api/jobs", json=QUICK, headers=other).status_code == 201
        full = client.post("/api/jobs", json=QUICK, headers=other)
        assert full.status_code == 429 and "3 jobs are queued" in full.json()["detail"]
        assert client.post("/api/demo", headers=other).status_code == 429  # needs two places


def test_submissions_over_the_rate_get_429_with_retry_after(tmp_path):
    app = _app(tmp_path, submission_rate_limit="3/minute")
    with authenticated_client(app) as client:
        for _ in range(3):
            _submit(client)
        refused = client.post("/api/jobs", json=QUICK)
        assert refused.status_code == 429
        assert 0 < int(refused.headers["retry-after"]) <= 60
        # Per client: another user still submits.
        other = {"Authorization": f"Bearer {OTHER_TOKEN}"}
        assert client.post("/api/jobs", json=QUICK, headers=other).status_code == 201


def test_the_jobs_list_carries_no_unbounded_field(client, app):
    from app.storage.models import Job

    job_id = _submit(client)
    # Once the job is over, nothing else writes its row: the long error stays as set here.
    client.post(f"/api/jobs/{job_id}/cancel")
    wait_for(lambda: client.get(f"/api/jobs/{job_id}").json()["status"] == "cancelled",
             timeout_s=60, what="the job to be cancelled")
    with app.state.sessions() as session:
        session.get(Job, job_id).error = "e" * 100_000
        session.commit()
    (listed,) = client.get("/api/jobs").json()["items"]
    assert len(listed["error"]) == 1000
    assert len(client.get(f"/api/jobs/{job_id}").json()["error"]) == 100_000


# ------------------------------------------------------------------ contract
@pytest.mark.parametrize("path", [
    f"/api/jobs/{2**63}", f"/api/jobs/{2**64}/logs", "/api/jobs/0",
    f"/api/jobs?ids={2**63}", f"/api/jobs?parent_id={2**70}", "/api/jobs?limit=-1",
    "/api/jobs?offset=-5", f"/api/jobs?offset={2**63}", f"/api/metrics?ids={2**63}",
    f"/api/jobs/1/logs?offset={2**63}", "/api/datasets/detail?path=a%00b",
    "/api/jobs?q=a%00b", "/api/events?interval_s=nan", "/api/events?interval_s=0"])
def test_out_of_range_numbers_and_nul_bytes_are_422(client, path):
    response = client.get(path)
    assert response.status_code == 422, response.text


@pytest.mark.parametrize("path", ["/api/jobs/-1", "/api/jobs/abc/logs", "/api/sweeps/1.5"])
def test_a_path_that_is_no_id_names_no_resource(client, path):
    # Ids are whole numbers in the routes' paths: anything else matches no route (404),
    # and another method on /api/jobs/bulk or /search is a 405, never a 422 about an id.
    assert client.get(path).status_code == 404
    assert client.get("/api/jobs/bulk").status_code == 405
    assert client.delete("/api/jobs/search").status_code == 405


def test_bodies_with_out_of_range_ids_are_422(client):
    for body in ({**QUICK, "after_id": 2**63}, {**QUICK, "parent_id": -3}):
        assert client.post("/api/jobs", json=body).status_code == 422
    assert client.post("/api/viewer/load", json={"job_id": 2**64}).status_code == 422
    points = {"points": {"loss": [[2**63, 1.0]]}}
    assert client.post("/api/jobs/1/metrics", json=points).status_code == 422


def test_timestamps_are_timezone_aware_iso_8601(client):
    from datetime import datetime

    job_id = _submit(client)
    wait_for(lambda: client.get(f"/api/jobs/{job_id}").json()["started_at"], timeout_s=10,
             what="the job to start")
    job = client.get(f"/api/jobs/{job_id}").json()
    for field in ("created_at", "started_at", "updated_at"):
        parsed = datetime.fromisoformat(job[field].replace("Z", "+00:00"))
        assert parsed.utcoffset() is not None and parsed.utcoffset().total_seconds() == 0
    (listed,) = client.get("/api/jobs").json()["items"]
    assert listed["created_at"] == job["created_at"]


def test_every_status_code_is_documented(client):
    schema = client.get("/openapi.json").json()
    submit = schema["paths"]["/api/jobs"]["post"]["responses"]
    assert {"201", "401", "403", "413", "422", "429"} <= set(submit)
    cancel = schema["paths"]["/api/jobs/{job_id}/cancel"]["post"]["responses"]
    assert {"200", "401", "403", "404", "413", "422"} <= set(cancel)
    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            assert {"401", "403"} <= set(operation["responses"]) or path == "/api/session" \
                and method == "post", (method, path)
    assert {"token", "session"} <= set(schema["components"]["securitySchemes"])


def test_job_ids_are_never_reused(client):
    first = _submit(client)
    second = _submit(client)
    for job_id in (second, first):
        client.post(f"/api/jobs/{job_id}/cancel")
        assert client.delete(f"/api/jobs/{job_id}").status_code == 200
    assert _submit(client) == second + 1


def test_migration_0003_keeps_ids_metrics_and_never_reuses_an_id(tmp_path):
    import numpy as np
    from alembic import command
    from alembic.config import Config
    from sqlalchemy.orm import Session

    from app.storage.engine import MIGRATIONS_DIR, make_engine, migrate
    from app.storage.metric_store import read_series
    from app.storage.models import Job

    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    with engine.begin() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, "0002")
    with engine.begin() as connection:
        for job_id in (1, 2, 7):
            connection.exec_driver_sql(
                "INSERT INTO jobs (id, kind, status, name, config, tags, run_dir, executor, "
                "attempts, cancel_requested, created_at, updated_at, after_id) VALUES "
                f"({job_id}, 'imitate', 'succeeded', '', '{{}}', '[]', '', 'local', 0, 0, "
                "'2025-01-01 10:00:00.000000', '2025-01-01 10:00:00.000000', 1)")
        connection.exec_driver_sql("INSERT INTO metric_keys (id, name) VALUES (1, 'loss')")
        steps = np.arange(100, dtype="<i8")
        connection.exec_driver_sql(
            "INSERT INTO metric_chunks VALUES (7, 1, 0, 100, 99, ?, ?, NULL, NULL)",
            (steps.tobytes(), (steps * 2.0).astype("<f8").tobytes()))
    migrate(engine)
    (series,) = read_series(engine, [7])
    assert series.total_points == 100  # the rebuild cascaded into no metric chunk
    with Session(engine) as session:
        assert [job.id for job in session.query(Job).order_by(Job.id)] == [1, 2, 7]
        old = session.get(Job, 7)
        assert old.after_id == 1 and old.launched_by is None
        assert old.created_at.utcoffset().total_seconds() == 0  # an old row reads as UTC
        session.delete(old)
        session.commit()
        new = Job(kind="imitate", config={}, tags=[], run_dir="", executor="local",
                  status="queued", attempts=0, cancel_requested=False)
        session.add(new)
        session.commit()
        assert new.id == 8
    with engine.connect() as connection:
        assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    engine.dispose()


# ------------------------------------------------------------------ orphaned workers
def _sleeper() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                            start_new_session=True)


def test_an_orphan_is_followed_and_signalled_only_while_its_start_time_matches():
    from app.jobs.executors import UNKNOWN_EXIT
    from app.jobs.executors.local import LocalProcessExecutor
    from app.jobs.executors.process_group import process_start_time

    worker = _sleeper()
    try:
        started = process_start_time(worker.pid)
        assert started is not None
        # The next server knows the job only by its handle.
        restarted = LocalProcessExecutor(kill_grace_s=1)
        assert restarted.poll(f"{worker.pid}@{started}") is None  # still its worker
        # The same pid with another start time is another process (after a reboot, or
        # pids wrapping round): the job is over, and that process is left alone.
        stranger = f"{worker.pid}@{started}0"
        assert restarted.poll(stranger) == UNKNOWN_EXIT
        restarted.cancel(stranger)
        time.sleep(0.2)
        assert worker.poll() is None and group_alive(worker.pid)
        # A pid alone (an earlier server's handle) cannot be told apart either.
        assert restarted.poll(str(worker.pid)) == UNKNOWN_EXIT
        restarted.cancel(str(worker.pid))
        assert worker.poll() is None
        restarted.cancel(f"{worker.pid}@{started}")  # its own handle: this one is ended
        assert worker.wait(timeout=10) == -signal.SIGTERM
    finally:
        if worker.poll() is None:
            os.killpg(worker.pid, signal.SIGKILL)
            worker.wait()


def test_the_local_executor_records_the_workers_start_time(tmp_path):
    from app.jobs.executors import LaunchSpec
    from app.jobs.executors.local import LocalProcessExecutor, parse_handle

    executor = LocalProcessExecutor(kill_grace_s=1)
    handle = executor.start(LaunchSpec(job_id=1, argv=[sys.executable, "-c",
                                                       "import time; time.sleep(60)"],
                                       log_path=tmp_path / "job.log"))
    try:
        pid, started = parse_handle(handle)
        from app.jobs.executors.process_group import process_start_time

        assert started == process_start_time(pid)
        assert executor.poll(handle) is None
    finally:
        executor.cancel(handle)
    assert executor.poll(handle) is not None

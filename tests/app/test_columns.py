"""The runs table's columns through the API: a running job's time left from its measured
rate, columns of config fields (with their defaults where a run left them unset) and of
score summaries, and the server-side sort by any of them, paginated."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from conftest import HeldExecutor, authenticated_client, server_settings, submit_tiny_bc


@pytest.fixture(params=["sqlite", "postgresql"])
def held(request, tmp_path, tmp_path_factory):
    """A client of an app whose jobs never run (they stay running until cancelled), on
    SQLite and on PostgreSQL (whose JSON operators the sorts are written for as well)."""
    from app.main import create_app

    database = ({"database_url": request.getfixturevalue("postgres_database")}
                if request.param == "postgresql" else {})
    settings = server_settings(tmp_path, data_roots=[tmp_path_factory.getbasetemp()],
                               **database)
    with authenticated_client(create_app(settings, HeldExecutor())) as client:
        yield client




def _set(client, job_id: int, **values) -> None:
    """Write fields of a job's row, as its worker would have."""
    from sqlalchemy.orm import Session

    from app.storage.models import Job

    with Session(client.app.state.engine) as session:
        job = session.get(Job, job_id)
        for name, value in values.items():
            setattr(job, name, value)
        session.commit()


def _ids(client, **params) -> list[int]:
    response = client.get("/api/jobs/search", params=params)
    assert response.status_code == 200, response.text
    return [job["id"] for job in response.json()["items"]]


def test_time_left_at_the_measured_rate_with_a_fixed_clock():
    from app.services.jobs import eta_seconds
    from app.storage.models import Job

    started = datetime(2025, 3, 1, 12, 0, tzinfo=UTC)
    job = Job(status="running", started_at=started, progress_step=250, total_steps=1000)
    # 250 steps in 100 s: 2.5 steps a second, 750 steps left.
    assert eta_seconds(job, now=started + timedelta(seconds=100)) == pytest.approx(300.0)
    assert eta_seconds(job, now=started + timedelta(seconds=40)) == pytest.approx(120.0)
    job.progress_step = 1000
    assert eta_seconds(job, now=started + timedelta(seconds=100)) == 0.0
    for change in ({"status": "succeeded"}, {"progress_step": None}, {"total_steps": None},
                   {"started_at": None}):
        other = Job(status="running", started_at=started, progress_step=250,
                    total_steps=1000)
        for name, value in change.items():
            setattr(other, name, value)
        assert eta_seconds(other, now=started + timedelta(seconds=100)) is None, change
    # A clock behind the start (another machine's) gives no estimate, not a negative one.
    assert eta_seconds(job, now=started - timedelta(seconds=5)) is None


def test_the_lists_and_the_run_carry_the_time_left(held):
    running, waiting = submit_tiny_bc(held), submit_tiny_bc(held, seed=1)
    _set(held, running, status="running", progress_step=50, total_steps=200,
         started_at=datetime.now(UTC) - timedelta(seconds=100))
    _set(held, waiting, status="queued", started_at=None)
    for path in ("/api/jobs", "/api/jobs/search"):
        items = {job["id"]: job for job in held.get(path).json()["items"]}
        # 50 steps in 100 s, 150 left: 300 s (the request itself takes a moment).
        assert items[running]["eta_s"] == pytest.approx(300.0, abs=5.0), path
        assert items[waiting]["eta_s"] is None, path
    assert held.get(f"/api/jobs/{running}").json()["eta_s"] == pytest.approx(300.0, abs=5.0)


def test_sort_and_show_a_config_field_with_its_defaults(held):
    slow = submit_tiny_bc(held, algo_config={"lr": 1e-5})
    fast = submit_tiny_bc(held, algo_config={"lr": 1e-2, "hidden": [64, 64]})
    default = submit_tiny_bc(held)  # BC's lr: 1e-3
    other = submit_tiny_bc(held, algo="valuedice")  # no lr at all: last either way

    assert _ids(held, sort="algo_config.lr") == [slow, default, fast, other]
    assert _ids(held, sort="-algo_config.lr") == [fast, default, slow, other]
    assert _ids(held, sort="lr") == [slow, default, fast, other]  # a bare name
    # Paginated on the server: the second page of two holds the next two in order.
    page = held.get("/api/jobs/search", params={"sort": "-algo_config.lr", "limit": 2,
                                                "offset": 2}).json()
    assert [job["id"] for job in page["items"]] == [slow, other] and page["total"] == 4
    # A filter and the sort together.
    assert _ids(held, sort="-lr", where="algo = bc") == [fast, default, slow]
    # A list sorts as text, a default (everyone's 256,256) beside a set value.
    assert _ids(held, sort="algo_config.hidden") == [other, default, slow, fast]

    listed = held.get("/api/jobs/search", params={
        "sort": "id", "columns": "algo_config.lr,steps,algo_config.actor_lr"}).json()["items"]
    columns = {job["id"]: job["columns"] for job in listed}
    assert columns[slow] == {"algo_config.lr": 1e-5, "steps": 200}
    assert columns[default] == {"algo_config.lr": 0.001, "steps": 200}
    assert columns[other] == {"steps": 200, "algo_config.actor_lr": 1e-5}  # its default

    unknown = held.get("/api/jobs/search", params={"sort": "-algo_config.nope"})
    assert unknown.status_code == 422
    assert unknown.json()["detail"][0]["loc"] == ["query", "sort"]
    assert "nope" in unknown.json()["detail"][0]["msg"]
    bad_column = held.get("/api/jobs/search", params={"columns": "lr,warp_factor"})
    assert bad_column.status_code == 422
    assert bad_column.json()["detail"][0]["loc"] == ["query", "columns"]


def test_sort_and_show_the_end_and_late_scores(held, monkeypatch):
    # Curves are read in batches (a query's parameters are bounded): here one run a batch.
    monkeypatch.setattr("app.services.runs.SCORE_BATCH", 1)
    rising, falling, unscored = submit_tiny_bc(held), submit_tiny_bc(held, seed=1), submit_tiny_bc(held, seed=2)
    # End: the last evaluation; late: the mean of the last 40 % (2 of 3 points).
    for job_id, scores in ((rising, [10.0, 20.0, 90.0]), (falling, [80.0, 70.0, 60.0])):
        points = {"eval/normalized_score": [[100 * (i + 1), s] for i, s in enumerate(scores)]}
        assert held.post(f"/api/jobs/{job_id}/metrics", json={"points": points}).status_code == 200

    assert _ids(held, sort="-score_end") == [rising, falling, unscored]
    assert _ids(held, sort="-score_late") == [falling, rising, unscored]
    assert _ids(held, sort="score_late") == [rising, falling, unscored]  # unscored last
    page = held.get("/api/jobs/search", params={"sort": "-score_late", "limit": 1,
                                                "offset": 1}).json()
    assert [job["id"] for job in page["items"]] == [rising] and page["total"] == 3
    assert _ids(held, sort="-score_late", where="seed >= 1") == [falling, unscored]

    listed = held.get("/api/jobs/search", params={"columns": "score_end,score_late"}).json()
    columns = {job["id"]: job["columns"] for job in listed["items"]}
    assert columns[rising] == {"score_end": 90.0, "score_late": pytest.approx(55.0)}
    assert columns[falling] == {"score_end": 60.0, "score_late": pytest.approx(65.0)}
    assert columns[unscored] == {}

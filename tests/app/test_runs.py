"""Run management through the API: rename, notes, archive, tags added and removed, delete,
one run and many; the runs table's query language over config values and scores; the
migration that added the columns, on a database with rows."""

from __future__ import annotations

import pytest

from conftest import (HeldExecutor, authenticated_client, job_of, server_settings,
                      submit_tiny_bc)


@pytest.fixture
def held(tmp_path, tmp_path_factory):
    """A client of an app whose jobs never run (they stay running until cancelled)."""
    from app.main import create_app

    settings = server_settings(tmp_path, data_roots=[tmp_path_factory.getbasetemp()])
    with authenticated_client(create_app(settings, HeldExecutor())) as client:
        yield client




def _finish(client, job_id: int, score: float | None = None) -> None:
    """Mark a held job finished (cancelled, then its row given a result), as a run that
    ended would be."""
    from sqlalchemy.orm import Session

    from app.storage.models import Job

    client.post(f"/api/jobs/{job_id}/cancel")
    with Session(client.app.state.engine) as session:
        job = session.get(Job, job_id)
        job.status = "succeeded"
        job.result = None if score is None else {"normalized_score": score}
        session.commit()


def test_rename_notes_tags_and_archive_one_run(held):
    job_id = submit_tiny_bc(held)
    response = held.patch(f"/api/jobs/{job_id}", json={
        "name": "baseline <b>", "notes": "# why\n*wide* net", "add_tags": ["a", "b"]})
    assert response.status_code == 200, response.text
    job = job_of(held, job_id)
    assert (job["name"], job["notes"], job["tags"]) == ("baseline <b>", "# why\n*wide* net",
                                                        ["a", "b"])
    held.patch(f"/api/jobs/{job_id}", json={"remove_tags": ["a"], "archived": True})
    job = job_of(held, job_id)
    assert job["tags"] == ["b"] and job["archived"] and job["name"] == "baseline <b>"
    # Archived runs leave the default search, come back when asked for, and restore.
    assert held.get("/api/jobs/search").json()["total"] == 0
    assert [j["id"] for j in held.get("/api/jobs/search?archived=true").json()["items"]] == [job_id]
    assert held.get("/api/jobs/search?all=true").json()["total"] == 1
    held.patch(f"/api/jobs/{job_id}", json={"archived": False})
    assert held.get("/api/jobs/search").json()["total"] == 1
    assert held.patch("/api/jobs/999", json={"name": "x"}).status_code == 404
    assert held.patch(f"/api/jobs/{job_id}", json={"name": ""}).status_code == 422
    too_long = held.patch(f"/api/jobs/{job_id}", json={"notes": "x" * 20_001})
    assert too_long.status_code == 422 and too_long.json()["detail"][0]["loc"] == ["body", "notes"]


def test_bulk_archive_tag_and_delete(held):
    ids = [submit_tiny_bc(held, seed=seed) for seed in range(3)]
    for job_id in ids[:2]:
        _finish(held, job_id)
    response = held.post("/api/jobs/bulk", json={"ids": ids, "action": "add_tags",
                                                 "tags": ["grid"]})
    assert response.json() == {"done": ids, "refused": {}}
    assert all(job_of(held, i)["tags"] == ["grid"] for i in ids)
    held.post("/api/jobs/bulk", json={"ids": ids[:2], "action": "remove_tags",
                                      "tags": ["grid"]})
    assert [job_of(held, i)["tags"] for i in ids] == [[], [], ["grid"]]
    held.post("/api/jobs/bulk", json={"ids": ids, "action": "archive"})
    assert all(job_of(held, i)["archived"] for i in ids)
    held.post("/api/jobs/bulk", json={"ids": ids[:1], "action": "unarchive"})
    assert not job_of(held, ids[0])["archived"]
    # A running job is not deleted; the finished ones are, with their directories.
    run_dir = job_of(held, ids[0])["run_dir"]
    outcome = held.post("/api/jobs/bulk", json={"ids": [*ids, 999], "action": "delete"}).json()
    assert outcome["done"] == ids[:2]
    assert set(outcome["refused"]) == {str(ids[2]), "999"}
    assert "cancel it first" in outcome["refused"][str(ids[2])]
    assert held.get(f"/api/jobs/{ids[0]}").status_code == 404
    assert held.get(f"/api/jobs/{ids[2]}").status_code == 200
    from pathlib import Path
    assert not Path(run_dir).exists()
    assert held.post("/api/jobs/bulk", json={"ids": ids, "action": "add_tags"}).status_code == 422
    assert held.post("/api/jobs/bulk", json={"ids": ids, "action": "explode"}).status_code == 422


def test_search_by_config_value_and_score(held):
    slow = submit_tiny_bc(held, algo="bc", algo_config={"lr": 1e-5})
    fast = submit_tiny_bc(held, algo="bc", algo_config={"lr": 1e-2})
    other = submit_tiny_bc(held, algo="valuedice", seed=3)
    _finish(held, slow, score=80.0)
    _finish(held, fast, score=20.0)

    def found(where: str, sort: str = "id") -> list[int]:
        response = held.get("/api/jobs/search", params={"where": where, "sort": sort})
        assert response.status_code == 200, response.text
        return [job["id"] for job in response.json()["items"]]

    assert found("lr < 1e-4") == [slow]  # a bare name found in the algorithm's config
    assert found("algo_config.lr >= 1e-4") == [fast]
    assert found("algo = bc and score > 50") == [slow]
    assert found("score > 10", sort="-score") == [slow, fast]
    assert found("score > 10", sort="score") == [fast, slow]
    assert found("algo != bc") == [other]
    assert found("seed = 3") == [other]
    assert found("task = hopper and seed >= 0") == [slow, fast, other]
    assert found("name ~ VALUEDICE") == [other]
    bad = held.get("/api/jobs/search", params={"where": "score > high"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "where"]
    assert held.get("/api/jobs/search", params={"where": "lr"}).status_code == 422


def test_new_routes_need_a_token_and_the_same_site(tmp_path):
    from fastapi.testclient import TestClient

    from app.main import create_app

    with TestClient(create_app(server_settings(tmp_path), HeldExecutor())) as anonymous:
        for method, path in (("get", "/api/jobs/search"), ("patch", "/api/jobs/1"),
                             ("post", "/api/jobs/bulk"), ("get", "/api/sweeps"),
                             ("post", "/api/sweeps"), ("get", "/api/sweeps/1"),
                             ("post", "/api/sweeps/1/retry")):
            # As the dashboard's own fetches send it: past the same-site check, then 401.
            headers = {"X-Requested-With": "fetch"} if method != "get" else {}
            assert getattr(anonymous, method)(path, headers=headers).status_code == 401, path
        # A cross-site request is refused before anything else.
        crossed = anonymous.post("/api/jobs/bulk", headers={"Origin": "https://evil.example"},
                                 json={"ids": [1], "action": "archive"})
        assert crossed.status_code == 403


def test_migration_0004_keeps_rows_of_a_database_at_0003(tmp_path):
    import numpy as np
    from alembic import command
    from alembic.config import Config
    from sqlalchemy.orm import Session

    from app.storage.engine import MIGRATIONS_DIR, make_engine, migrate
    from app.storage.metric_store import read_series
    from app.storage.models import Job, Sweep

    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    with engine.begin() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, "0003")
    with engine.begin() as connection:
        for job_id in (1, 4):
            connection.exec_driver_sql(
                "INSERT INTO jobs (id, kind, status, name, config, tags, run_dir, executor, "
                "attempts, cancel_requested, created_at, updated_at, launched_by) VALUES "
                f"({job_id}, 'imitate', 'succeeded', 'run {job_id}', '{{\"seed\": {job_id}}}', "
                "'[\"old\"]', '', 'local', 0, 0, '2025-01-01 10:00:00.000000', "
                "'2025-01-01 10:00:00.000000', 'alice')")
        connection.exec_driver_sql("INSERT INTO metric_keys (id, name) VALUES (1, 'loss')")
        steps = np.arange(10, dtype="<i8")
        connection.exec_driver_sql(
            "INSERT INTO metric_chunks VALUES (4, 1, 0, 10, 9, ?, ?, NULL, NULL)",
            (steps.tobytes(), (steps * 2.0).astype("<f8").tobytes()))
    migrate(engine)
    assert read_series(engine, [4])[0].total_points == 10
    with Session(engine) as session:
        rows = session.query(Job).order_by(Job.id).all()
        assert [(j.id, j.name, j.tags, j.config, j.launched_by) for j in rows] == [
            (1, "run 1", ["old"], {"seed": 1}, "alice"), (4, "run 4", ["old"], {"seed": 4},
                                                          "alice")]
        assert [(j.notes, j.archived, j.sweep_id) for j in rows] == [("", False, None)] * 2
        sweep = Sweep(kind="imitate", base={}, axes={"seed": [0]})
        session.add(sweep)
        session.flush()
        rows[0].sweep_id = sweep.id
        session.commit()
        session.delete(sweep)
        session.commit()
        session.refresh(rows[0])
        assert rows[0].sweep_id is None  # a deleted sweep leaves its jobs
        new = Job(kind="imitate", config={}, tags=[], run_dir="", executor="local",
                  status="queued", attempts=0, cancel_requested=False)
        session.add(new)
        session.commit()
        assert new.id == 5  # AUTOINCREMENT kept through the rebuild
    engine.dispose()

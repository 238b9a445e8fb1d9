"""Sweeps through the API: a base config crossed with axes becomes one queued job per cell,
the sweep's table fills with each cell's seeds as they finish, a refused cell creates
nothing, and a retry reruns only the cells that did not finish."""

from __future__ import annotations

import pytest

from conftest import TINY_BC, HeldExecutor, authenticated_client, job_of, server_settings, wait_for

# Two evaluations of one episode each, so every cell has a normalised-score curve.
SWEEP_BC = {**TINY_BC, "eval_every": 100, "eval_episodes": 1}


def _sweep(client, base: dict, axes: dict, **extra):
    return client.post("/api/sweeps", json={"kind": "imitate",
                                            "config": {"base": base, "axes": axes}, **extra})


def test_a_2x2_sweep_runs_and_fills_its_table(client, tiny_expert_dataset):
    base = {**SWEEP_BC, "expert_dataset": str(tiny_expert_dataset)}
    response = _sweep(client, base, {"seed": [0, 1], "algo_config.lr": [1e-3, 3e-4]},
                      name="lr grid", tags=["grid"])
    assert response.status_code == 201, response.text
    created = response.json()
    assert len(created["job_ids"]) == 4
    jobs = [job_of(client, job_id) for job_id in created["job_ids"]]
    assert [job["name"] for job in jobs] == [
        "lr grid [seed=0 algo_config.lr=0.001]", "lr grid [seed=0 algo_config.lr=0.0003]",
        "lr grid [seed=1 algo_config.lr=0.001]", "lr grid [seed=1 algo_config.lr=0.0003]"]
    assert {job["sweep_id"] for job in jobs} == {created["id"]}
    assert [job["config"]["seed"] for job in jobs] == [0, 0, 1, 1]
    assert jobs[1]["config"]["algo_config"] == {"lr": 0.0003}
    assert all(job["tags"] == ["grid"] and job["launched_by"] for job in jobs)

    def finished():
        sweep = client.get(f"/api/sweeps/{created['id']}").json()
        return sweep if sweep["status"] not in ("queued", "running") else None

    sweep = wait_for(finished, timeout_s=300, interval_s=0.5, what="the sweep to finish")
    assert sweep["status"] == "succeeded", [job_of(client, i)["error"] for i in created["job_ids"]]
    assert sweep["counts"] == {"succeeded": 4} and sweep["total"] == 4
    assert [cell["values"] for cell in sweep["cells"]] == [
        {"seed": s, "algo_config.lr": lr} for s in (0, 1) for lr in (0.001, 0.0003)]
    rows = {row["values"]["algo_config.lr"]: row for row in sweep["table"]}
    assert set(rows) == {"0.001", "0.0003"}
    for row in rows.values():
        assert (row["finished"], row["total"]) == (2, 2)
        assert row["end"]["n"] == 2 and row["late"]["n"] == 2
        assert row["end"]["std"] >= 0
    listed = client.get("/api/sweeps").json()["items"]
    assert [(s["id"], s["status"], s["total"]) for s in listed] == [(created["id"], "succeeded", 4)]
    # Nothing failed, so a retry queues nothing again.
    assert client.post(f"/api/sweeps/{created['id']}/retry").json() == {"retried": []}
    assert all(job_of(client, i)["attempts"] == 1 for i in created["job_ids"])


@pytest.fixture
def held(tmp_path, tmp_path_factory):
    from app.main import create_app

    settings = server_settings(tmp_path, data_roots=[tmp_path_factory.getbasetemp()])
    with authenticated_client(create_app(settings, HeldExecutor())) as client:
        yield client


@pytest.mark.parametrize("axes, base, where", [
    ({"seed": [0, 1], "algo_config.lr": [1e-3, -1.0]}, {}, ["config", "axes", "algo_config.lr"]),
    ({"seed": [0, 1]}, {"steps": 0}, ["config", "base", "steps"]),
    ({"seed": [0], "no_such_field": [1]}, {}, ["config", "axes", "no_such_field"]),
    ({"seed": [0, 1]}, {"expert_dataset": "/etc/passwd"}, ["config", "base", "expert_dataset"]),
    ({"expert_dataset": ["/etc/passwd"]}, {}, ["config", "axes", "expert_dataset"]),
])
def test_a_refused_cell_creates_nothing(held, axes, base, where):
    response = _sweep(held, {**TINY_BC, **base}, axes)
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"] == ["body", *where]
    assert held.get("/api/jobs").json()["total"] == 0
    assert held.get("/api/sweeps").json()["items"] == []


def test_retry_reruns_only_the_cells_that_did_not_finish(held):
    from sqlalchemy.orm import Session

    from app.storage.models import Job

    created = _sweep(held, TINY_BC, {"seed": [0, 1, 2]}).json()
    first, second, third = created["job_ids"]
    assert held.get(f"/api/sweeps/{created['id']}").json()["status"] in ("queued", "running")
    with Session(held.app.state.engine) as session:
        session.get(Job, first).status = "succeeded"
        session.commit()
    held.post(f"/api/sweeps/{created['id']}/cancel")
    wait_for(lambda: job_of(held, third)["status"] == "cancelled", what="cancellation")
    sweep = held.get(f"/api/sweeps/{created['id']}").json()
    assert sweep["status"] == "cancelled"
    assert sweep["counts"] == {"succeeded": 1, "cancelled": 2}
    before = job_of(held, first)
    assert held.post(f"/api/sweeps/{created['id']}/retry").json() == {"retried": [second, third]}
    after = job_of(held, first)
    # The finished cell never went back on the queue; the others did.
    assert (after["status"], after["attempts"], after["finished_at"]) == (
        "succeeded", before["attempts"], before["finished_at"])
    assert job_of(held, second)["status"] in ("queued", "running")
    assert held.get("/api/sweeps/999").status_code == 404

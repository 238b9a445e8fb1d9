"""The REST API through FastAPI's TestClient on a temporary database, with real job
processes: submit, run to completion, metrics, artifacts, cancel, retry, errors."""

from __future__ import annotations

import pytest

from conftest import TINY_BC, authenticated_client, group_alive, job_of, wait_for


def _wait_final(client, job_id: int, timeout_s: float = 180.0) -> dict:
    return wait_for(lambda: (j := job_of(client, job_id))["status"] in
                    ("succeeded", "failed", "cancelled") and j,
                    timeout_s=timeout_s, what=f"job {job_id} to end")


def test_submit_run_metrics_and_artifacts(client, tiny_expert_dataset):
    response = client.post("/api/jobs", json={
        "kind": "imitate", "tags": ["test"],
        "config": {**TINY_BC, "expert_dataset": str(tiny_expert_dataset)}})
    assert response.status_code == 201, response.text
    job_id = response.json()["id"]
    job = _wait_final(client, job_id)
    log = client.get(f"/api/jobs/{job_id}/logs").json()
    assert job["status"] == "succeeded", (job["error"], log["text"][-3000:])
    assert job["algo"] == "bc" and job["task"] == "hopper" and job["seed"] == 0
    assert job["result"]["steps"] == 200 and job["progress_step"] == 200
    assert "reprdice job" in log["text"]

    metrics = client.get(f"/api/jobs/{job_id}/metrics").json()["series"]
    by_key = {s["key"]: s for s in metrics}
    assert by_key["bc/loss"]["steps"] == [50, 100, 150, 200]
    assert by_key["eval/return_mean"]["steps"] == [200]
    assert by_key["eval/return_mean"]["values"][0] == pytest.approx(job["result"]["return_mean"])
    several = client.get("/api/metrics", params={"ids": [job_id], "keys": ["bc/loss"],
                                                 "max_points": 4, "wall_time": True}).json()
    (loss,) = several["series"]
    assert len(loss["steps"]) <= 4 and loss["total_points"] == 4 and len(loss["wall_time_s"]) == len(loss["steps"])

    items = {a["path"]: a for a in client.get(f"/api/jobs/{job_id}/artifacts").json()["items"]}
    assert {"policy.pt", "summary.json", "config.json", "metrics.jsonl", "job.log"} <= set(items)
    assert items["policy.pt"]["kind"] == "policy"
    download = client.get(items["policy.pt"]["url"])
    assert download.status_code == 200 and len(download.content) == items["policy.pt"]["size"]
    assert client.get(f"/api/jobs/{job_id}/artifacts/../../etc/passwd").status_code == 404

    listed = client.get("/api/jobs", params={"tag": "test", "status": "succeeded"}).json()
    assert [j["id"] for j in listed["items"]] == [job_id] and listed["total"] == 1
    assert client.get("/api/jobs", params={"algo": "nothing"}).json()["total"] == 0
    assert client.post(f"/api/jobs/{job_id}/retry").status_code == 409


def test_cancel_kills_the_process_group_and_retry_resumes(client, tiny_expert_dataset):
    config = {**TINY_BC, "expert_dataset": str(tiny_expert_dataset), "steps": 10_000_000,
              "log_every": 100, "checkpoint_every": 100}
    job_id = client.post("/api/jobs", json={"kind": "imitate", "config": config}).json()["id"]
    running = wait_for(lambda: (j := job_of(client, job_id))["progress_step"] and j,
                       what="first metrics")
    assert running["status"] == "running"
    from app.storage.models import Job

    with client.app.state.sessions() as session:
        pgid = int(session.get(Job, job_id).handle.partition("@")[0])
    assert group_alive(pgid)
    cancelled = client.post(f"/api/jobs/{job_id}/cancel").json()
    assert cancelled["status"] == "cancelled"
    assert not group_alive(pgid)
    steps_before = client.get(f"/api/jobs/{job_id}/metrics",
                              params={"keys": ["bc/loss"]}).json()["series"][0]["steps"]
    assert steps_before

    retried = client.post(f"/api/jobs/{job_id}/retry").json()
    assert retried["status"] == "queued"
    wait_for(lambda: job_of(client, job_id)["attempts"] == 2 and job_of(client, job_id)["progress_step"],
             what="retried job to log")
    client.post(f"/api/jobs/{job_id}/cancel")
    log = client.get(f"/api/jobs/{job_id}/logs").json()["text"]
    assert log.count("reprdice job") >= 2


def test_a_retried_pretrain_job_resumes_from_its_checkpoint(client, tiny_expert_dataset):
    config = {"task": "hopper", "expert_dataset": str(tiny_expert_dataset), "steps": 10_000_000,
              "log_every": 100, "checkpoint_every": 100,
              "representation_config": {"feature_dim": 16, "hidden": [32, 32], "batch_size": 32}}
    job_id = client.post("/api/jobs", json={"kind": "pretrain", "config": config}).json()["id"]
    wait_for(lambda: (job_of(client, job_id)["progress_step"] or 0) >= 300,
             what="pre-training past its first checkpoints")
    client.post(f"/api/jobs/{job_id}/cancel")
    assert client.post(f"/api/jobs/{job_id}/retry").json()["status"] == "queued"
    wait_for(lambda: "resuming the pre-training" in
             client.get(f"/api/jobs/{job_id}/logs").json()["text"], what="the retry to resume")
    client.post(f"/api/jobs/{job_id}/cancel")
    series = client.get(f"/api/jobs/{job_id}/metrics",
                        params={"keys": ["repr/loss"]}).json()["series"][0]["steps"]
    assert series == list(range(100, 100 * len(series) + 1, 100))  # no step twice, none lost


def test_a_zero_step_pretrain_job_writes_the_untrained_control(client, tiny_expert_dataset):
    # steps=0 is the CLI's untrained phi, mu (an ablation's control); the form allows it.
    config = {"task": "hopper", "expert_dataset": str(tiny_expert_dataset), "steps": 0,
              "representation_config": {"feature_dim": 16, "hidden": [32, 32], "batch_size": 32}}
    response = client.post("/api/jobs", json={"kind": "pretrain", "config": config})
    assert response.status_code == 201, response.text
    job = _wait_final(client, response.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    paths = {a["path"] for a in client.get(f"/api/jobs/{job['id']}/artifacts").json()["items"]}
    assert {"representation.json", "weights.pt"} <= paths
    metrics = client.get(f"/api/jobs/{job['id']}/metrics",
                         params={"keys": ["repr/ranking_accuracy"]}).json()["series"]
    assert metrics and metrics[0]["steps"] == [0]


def test_an_imitation_job_shows_and_resumes_its_inline_pretraining(client, tiny_expert_dataset):
    config = {"algo": "reprdice", "task": "hopper", "expert_dataset": str(tiny_expert_dataset),
              "steps": 200, "log_every": 100, "checkpoint_every": 100, "eval_every": 0,
              "algo_config": {"actor_hidden": [32, 32], "f_hidden": [32, 32]},
              "representation_config": {"feature_dim": 16, "hidden": [32, 32],
                                        "batch_size": 32, "steps": 10_000_000}}
    job_id = client.post("/api/jobs", json={"kind": "imitate", "config": config}).json()["id"]

    def pretraining_steps() -> list[int]:
        series = client.get(f"/api/jobs/{job_id}/metrics",
                            params={"keys": ["repr/loss"]}).json()["series"]
        return series[0]["steps"] if series else []
    wait_for(lambda: len(pretraining_steps()) >= 3, what="the inline pre-training's curve")
    # Its points are the job's, but its updates are not the job's progress (imitation's).
    assert not job_of(client, job_id)["progress_step"]
    client.post(f"/api/jobs/{job_id}/cancel")
    assert client.post(f"/api/jobs/{job_id}/retry").json()["status"] == "queued"
    wait_for(lambda: "resuming the inline pre-training" in
             client.get(f"/api/jobs/{job_id}/logs").json()["text"], what="the retry to resume")
    before = len(pretraining_steps())
    wait_for(lambda: len(pretraining_steps()) > before, what="the resumed curve to grow")
    client.post(f"/api/jobs/{job_id}/cancel")
    series = pretraining_steps()
    assert series == list(range(100, 100 * len(series) + 1, 100))  # no step twice, none lost


def test_cancel_of_a_queued_job_and_dependencies(client):
    # 'after' a job that gets cancelled: the dependent fails without ever starting.
    first = client.post("/api/jobs", json={"kind": "imitate", "config": {
        **TINY_BC, "steps": 10_000_000}, "after_id": None}).json()["id"]
    client.post(f"/api/jobs/{first}/cancel")
    second = client.post("/api/jobs", json={"kind": "imitate", "config": TINY_BC,
                                            "after_id": first}).json()["id"]
    job = _wait_final(client, second, timeout_s=30)
    assert job["status"] == "failed" and "waits for" in job["error"] and job["attempts"] == 0


def test_a_policy_path_is_checked_at_submission_and_its_fit_by_the_worker(client, tmp_path):
    from reprdice.data.normalizer import Normalizer
    from reprdice.nets import TanhGaussianActor
    from reprdice.policies import ActorPolicy

    runs = client.app.state.settings.runs_dir
    policy_dir = runs / "uploaded"
    ActorPolicy(TanhGaussianActor(11, 3, hidden=(8,)), Normalizer.identity(11)).save(
        policy_dir / "policy.pt")
    before = client.get("/api/jobs").json()["total"]
    # A path that does not exist, and one outside the directories jobs may read, are
    # refused before anything is queued (the server never opens a policy file itself).
    for policy, message in ((runs / "missing", "does not exist"),
                            ("/etc", "outside the directories jobs may read")):
        response = client.post("/api/jobs", json={"kind": "evaluate", "config": {
            "task": "hopper", "policy": str(policy)}})
        assert response.status_code == 422, response.text
        (error,) = response.json()["detail"]
        assert error["loc"] == ["body", "config", "policy"] and message in error["msg"]
    assert client.get("/api/jobs").json()["total"] == before
    # A policy of another task is the worker's to refuse, naming both sizes.
    job_id = client.post("/api/jobs", json={"kind": "evaluate", "config": {
        "task": "halfcheetah", "policy": str(policy_dir), "episodes": 1, "render_episodes": 0,
        "projection": False}}).json()["id"]
    job = _wait_final(client, job_id)
    assert job["status"] == "failed" and "has 17 and 6" in job["error"], job["error"]
    # A policy the job it waits for will write is accepted before it exists.
    first = client.post("/api/jobs", json={"kind": "imitate", "config": {
        **TINY_BC, "steps": 10_000_000}}).json()["id"]
    later = client.post("/api/jobs", json={"kind": "evaluate", "after_id": first, "config": {
        "task": "hopper", "policy": job_of(client, first)["run_dir"], "episodes": 1}})
    assert later.status_code == 201, later.text
    for pending in (first, later.json()["id"]):
        client.post(f"/api/jobs/{pending}/cancel")


@pytest.mark.parametrize("body, field", [
    ({"kind": "imitate", "config": {**TINY_BC, "steps": 0}}, ["body", "config", "steps"]),
    ({"kind": "imitate", "config": {**TINY_BC, "algo": "nope"}}, ["body", "config", "algo"]),
    ({"kind": "imitate", "config": {**TINY_BC, "task": "moon"}}, ["body", "config", "task"]),
    ({"kind": "imitate", "config": {**TINY_BC, "out": "/tmp/x"}}, ["body", "config", "out"]),
    ({"kind": "imitate", "config": {**TINY_BC, "checkpoint_every": 75}},
     ["body", "config", "checkpoint_every"]),
    ({"kind": "pretrain", "config": {"task": "hopper", "log_every": 100, "checkpoint_every": 150}},
     ["body", "config", "checkpoint_every"]),
    # The pretrain form and the CLI's parser come from one declaration, minimums included.
    ({"kind": "pretrain", "config": {"task": "hopper", "steps": -1}}, ["body", "config", "steps"]),
    ({"kind": "pretrain", "config": {"task": "hopper", "expert_episodes": 0}},
     ["body", "config", "expert_episodes"]),
    ({"kind": "imitate", "config": {**TINY_BC, "algo_config": {"lr": "fast"}}},
     ["body", "config", "algo_config", "lr"]),
    ({"kind": "imitate", "config": {**TINY_BC, "algo_config": {"hidden": []}}},
     ["body", "config", "algo_config", "hidden"]),
    ({"kind": "imitate", "config": {**TINY_BC, "algo_config": {"hidden": [64, 0]}}},
     ["body", "config", "algo_config", "hidden"]),
    ({"kind": "imitate", "config": {**TINY_BC, "algo": "valuedice",
                                    "algo_config": {"actor_lr": -1}}},
     ["body", "config", "algo_config", "actor_lr"]),
    ({"kind": "imitate", "config": {**TINY_BC, "algo_config": {"zzz": 1}}},
     ["body", "config", "algo_config", "zzz"]),
    ({"kind": "imitate", "config": {**TINY_BC, "representation_config": {"feature_dim": 8}}},
     ["body", "config", "representation_config"]),  # BC pre-trains no representation
    ({"kind": "imitate", "config": {**TINY_BC, "algo": "reprdice",
                                    "representation": "/no/such/artifact"}},
     ["body", "config", "representation"]),
    ({"kind": "imitate", "config": {**TINY_BC, "steps": 10**30}}, ["body", "config", "steps"]),
    ({"kind": "imitate", "config": {**TINY_BC, "seed": 2**64}}, ["body", "config", "seed"]),
    ({"kind": "imitate", "config": {**TINY_BC, "expert_dataset": "/etc/passwd"}},
     ["body", "config", "expert_dataset"]),
    # A pretrain job's representation fields are checked at submission too.
    ({"kind": "pretrain", "config": {"task": "hopper",
                                     "representation_config": {"feature_dim": "big"}}},
     ["body", "config", "representation_config", "feature_dim"]),
    ({"kind": "pretrain", "config": {"task": "hopper", "representation_config": {"width": 3}}},
     ["body", "config", "representation_config", "width"]),
    ({"kind": "collect", "config": {"task": "hopper", "quality": "great"}},
     ["body", "config", "quality"]),
    ({"kind": "evaluate", "config": {"task": "hopper"}}, ["body", "config", "policy"]),
    ({"kind": "teleport", "config": {}}, ["body", "kind"]),
    ({"kind": "imitate", "config": {**TINY_BC, "dynamics": "real"}},  # hopper is not a Go2
     ["body", "config", "dynamics"]),
    ({"kind": "collect", "config": {"task": "go2-walk", "quality": "expert", "dynamics": "moon"}},
     ["body", "config", "dynamics"]),
    ({"kind": "collect", "config": {"task": "hopper", "quality": "random", "actions": "sampled"}},
     ["body", "config", "actions"]),
    ({"kind": "imitate", "config": TINY_BC, "after_id": 999}, ["body", "after_id"]),
    ({"config": TINY_BC}, ["body", "kind"]),
])
def test_bad_configs_get_422_naming_the_field(client, body, field):
    response = client.post("/api/jobs", json=body)
    assert response.status_code == 422, response.text
    locations = [e["loc"] for e in response.json()["detail"]]
    assert field in locations, locations


@pytest.mark.parametrize("method, path", [
    ("get", "/api/jobs/999"), ("post", "/api/jobs/999/cancel"), ("post", "/api/jobs/999/retry"),
    ("get", "/api/jobs/999/logs"), ("get", "/api/jobs/999/metrics"),
    ("get", "/api/jobs/999/artifacts"), ("get", "/api/jobs/999/artifacts/policy.pt"),
    ("delete", "/api/jobs/999"), ("get", "/api/datasets/detail?path=/nope.npz"),
])
def test_unknown_ids_are_404(client, method, path):
    assert getattr(client, method)(path).status_code == 404


def test_health_kinds_and_openapi_contract(client):
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["database"] == "sqlite"
    kinds = {k["name"]: k for k in client.get("/api/kinds").json()["items"]}
    assert {"collect", "pretrain", "imitate", "evaluate"} <= set(kinds)
    assert "algo" in kinds["imitate"]["config_schema"]["properties"]
    schema = client.get("/openapi.json").json()
    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            success = {c: r for c, r in operation["responses"].items() if c.startswith("2")}
            assert success, (method, path)
            for code, response in success.items():
                assert response.get("content"), (method, path, code)
                if path != "/api/events" and "artifacts/{name}" not in path:
                    media = response["content"]["application/json"]["schema"]
                    assert "$ref" in media or media.get("type") == "object", (method, path)


def test_algorithms_endpoint_gives_each_config_field_the_cli_would_take(client):
    from reprdice.algos import ALGORITHMS

    items = {a["name"]: a for a in client.get("/api/algorithms").json()["items"]}
    assert set(items) == {*ALGORITHMS, "representation"}
    valuedice = client.get("/api/algorithms/valuedice").json()
    assert valuedice == items["valuedice"]
    fields = {f["name"]: f for f in valuedice["fields"]}
    assert fields["bc_weight"]["default"] == 0.0 and fields["bc_weight"]["type"] == "float"
    assert fields["update_order"]["choices"] == ["simultaneous", "alternating"]
    assert items["reprdice"]["uses_representation"] and not items["bc"]["uses_representation"]
    # Every field it lists is one a job's config accepts, at the default it shows.
    from app.jobs.kinds import validate_config

    for name, entry in items.items():
        if name == "representation":
            validate_config("pretrain", {"task": "hopper", "representation_config": {
                f["name"]: f["default"] for f in entry["fields"] if f["name"] != "steps"}})
        else:
            validate_config("imitate", {**TINY_BC, "algo": name, "algo_config": {
                f["name"]: f["default"] for f in entry["fields"]}})
    missing = client.get("/api/algorithms/sac")
    assert missing.status_code == 404 and "'sac'" in missing.json()["detail"]


def _collect(client, **config) -> tuple[int, dict]:
    """Run a collect job to success; its id and the one dataset the datasets page lists."""
    job_id = client.post("/api/jobs", json={"kind": "collect", "config": config}).json()["id"]
    job = _wait_final(client, job_id)
    assert job["status"] == "succeeded", job["error"]
    (dataset,) = client.get("/api/datasets").json()["items"]
    return job_id, dataset


def test_collect_job_writes_a_dataset_the_datasets_page_lists(client):
    job_id, dataset = _collect(client, task="hopper", quality="random", episodes=3, seed=1)
    assert dataset["episodes"] == 3 and dataset["task"] == "hopper"
    detail = client.get("/api/datasets/detail", params={"path": dataset["path"]}).json()
    assert len(detail["episode_lengths"]) == 3 and len(detail["episode_returns"]) == 3
    artifacts = client.get(f"/api/jobs/{job_id}/artifacts").json()["items"]
    assert any(a["path"].startswith("outputs/") and a["kind"] == "dataset" for a in artifacts)
    returns = client.get(f"/api/jobs/{job_id}/metrics",
                         params={"keys": ["collect/episode_return"]}).json()["series"][0]
    assert returns["steps"] == [1, 2, 3]


def test_collect_job_records_sampled_expert_actions_under_its_own_name(client):
    _, dataset = _collect(client, task="hopper", quality="expert", actions="sampled", episodes=1)
    assert dataset["path"].endswith("expert_sampled_1ep_seed0.npz")
    detail = client.get("/api/datasets/detail", params={"path": dataset["path"]}).json()
    assert detail["metadata"]["deterministic_actions"] is False


def test_collect_job_on_the_real_go2_dynamics(client):
    _, dataset = _collect(client, task="go2-walk", quality="random", dynamics="real", episodes=1)
    assert dataset["task"] == "go2-walk" and "real" in dataset["path"]


def test_metric_ingest_over_http_for_remote_workers(client):
    job_id = client.post("/api/jobs", json={"kind": "imitate", "config": {
        **TINY_BC, "steps": 10_000_000}, "after_id": None}).json()["id"]
    client.post(f"/api/jobs/{job_id}/cancel")
    body = {"points": {"remote/loss": [[1, 0.5], [2, 0.25]], "remote/q": [[2, 3.0]]}}
    assert client.post(f"/api/jobs/{job_id}/metrics", json=body).json() == {"written": 3}
    series = {s["key"]: s for s in client.get(f"/api/jobs/{job_id}/metrics").json()["series"]}
    assert series["remote/loss"]["values"] == [0.5, 0.25] and series["remote/q"]["steps"] == [2]
    keys = client.get("/api/metrics/keys", params={"ids": [job_id]}).json()["keys"]
    assert keys == {str(job_id): ["remote/loss", "remote/q"]}
    assert client.post("/api/jobs/999/metrics", json=body).status_code == 404


def test_server_shutdown_records_running_jobs_as_cancelled(app_settings, tiny_expert_dataset):
    from app.main import create_app

    with authenticated_client(create_app(app_settings)) as first:
        job_id = first.post("/api/jobs", json={"kind": "imitate", "config": {
            **TINY_BC, "expert_dataset": str(tiny_expert_dataset), "steps": 10_000_000}}).json()["id"]
        wait_for(lambda: first.get(f"/api/jobs/{job_id}").json()["progress_step"], what="metrics")
    with authenticated_client(create_app(app_settings)) as second:
        job = second.get(f"/api/jobs/{job_id}").json()
        assert job["status"] == "cancelled" and "shut down" in job["error"]


def test_demo_queues_a_short_run_and_its_render(client):
    train_id = client.post("/api/demo").json()["id"]
    listed = client.get("/api/jobs", params={"tag": "demo", "sort": "id"}).json()["items"]
    assert [j["id"] for j in listed][0] == train_id and len(listed) == 2
    train, render = listed
    assert train["kind"] == "imitate" and train["config"]["steps"] <= 5000
    assert render["kind"] == "evaluate" and render["after_id"] == train_id
    assert render["parent_id"] == train_id and render["config"]["policy"] == train["run_dir"]
    for job in listed:
        client.post(f"/api/jobs/{job['id']}/cancel")

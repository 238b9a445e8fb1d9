"""Small pieces of the app: feature sources and PCA, the job-list cache, server-sent events
and the changes they report, a missing cluster extra."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch


class _StubRepresentation:
    """The artifact's interface: a normaliser over states with the absorbing flag, phi."""

    class nets:
        @staticmethod
        def phi(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
            return torch.cat([states, actions], -1) * 2.0

    @staticmethod
    def normalizer(states: np.ndarray) -> np.ndarray:
        assert states.shape[1] == 3 and np.all(states[:, -1] == 0)  # absorbing flag appended
        return states + 1.0


def test_feature_sources_and_pca():
    from app.viewer.projections import (ActorTrunkFeatures, RepresentationFeatures,
                                        choose_source, pca_3d)
    from reprdice.experts import load_policy

    observations = np.random.default_rng(0).normal(size=(50, 2)).astype(np.float32)
    actions = np.ones((50, 1), np.float32)
    phi = RepresentationFeatures(_StubRepresentation()).features(observations, actions)
    np.testing.assert_allclose(phi[:, :2], (observations + 1) * 2)

    policy = load_policy("hopper", "expert")
    source = choose_source(policy, representation=None)
    assert isinstance(source, ActorTrunkFeatures)
    features = source.features(np.zeros((4, 11), np.float32), np.zeros((4, 3), np.float32))
    assert features.shape == (4, policy.actor.hidden[-1])
    assert choose_source(load_policy("hopper", "random"), None) is None

    points, explained = pca_3d(np.random.default_rng(1).normal(size=(100, 8)) * [10, 5, 1, 0.1, 0, 0, 0, 0])
    assert points.shape == (100, 3) and np.abs(points).max() == pytest.approx(1.0)
    assert explained[0] > explained[1] > explained[2] and explained.sum() <= 1.0


def test_job_list_cache_serves_until_the_table_changes(client):
    first = client.get("/api/jobs").json()
    assert first == {"items": [], "total": 0}
    job_id = client.post("/api/jobs", json={"kind": "collect", "config": {
        "task": "hopper", "quality": "random", "episodes": 1}}).json()["id"]
    listed = client.get("/api/jobs").json()  # a submit through the API invalidates at once
    assert [j["id"] for j in listed["items"]] == [job_id]
    client.put(f"/api/jobs/{job_id}/tags", json={"tags": ["b", "a"]})
    assert client.get("/api/jobs", params={"tag": "a"}).json()["items"][0]["tags"] == ["a", "b"]


def test_events_stream_job_changes(client):
    job_id = client.post("/api/jobs", json={"kind": "collect", "config": {
        "task": "hopper", "quality": "random", "episodes": 1}}).json()["id"]
    with client.stream("GET", "/api/events?interval_s=0.1") as response:
        assert response.headers["content-type"].startswith("text/event-stream")
        for line in response.iter_lines():
            if line.startswith("data:"):
                event = json.loads(line[5:])
                assert event["id"] == job_id and event["status"] in ("queued", "running", "succeeded")
                break


def test_events_report_each_change_once(client):
    from app.services.events import changed_since

    sessions = client.app.state.sessions
    job_id = client.post("/api/jobs", json={"kind": "collect", "config": {
        "task": "hopper", "quality": "random", "episodes": 1}}).json()["id"]
    client.post(f"/api/jobs/{job_id}/cancel")
    first, since = changed_since(sessions, None)
    assert [c.id for c in first] == [job_id] and first[0].status == "cancelled"
    again, unchanged = changed_since(sessions, since)
    assert again == [] and unchanged == since
    client.put(f"/api/jobs/{job_id}/tags", json={"tags": ["x"]})  # touches updated_at
    later, newer = changed_since(sessions, since)
    assert [c.id for c in later] == [job_id] and newer > since


def test_a_runs_own_inline_representation_is_its_feature_source(tmp_path):
    from app.viewer.projections import _data_sources

    run = {"expert_dataset": "e.npz", "aux_datasets": ["m.npz"], "representation": None,
           "task": "hopper"}
    (tmp_path / "config.json").write_text(json.dumps({"run": run}))
    assert _data_sources(str(tmp_path))[2] is None
    (tmp_path / "representation").mkdir()  # a run still pre-training inline: no artifact yet
    assert _data_sources(str(tmp_path))[2] is None
    (tmp_path / "representation" / "representation.json").write_text("{}")  # finished
    assert _data_sources(str(tmp_path)) == ("e.npz", ["m.npz"], str(tmp_path / "representation"),
                                             "hopper")
    run["representation"] = "/elsewhere/rep"  # an artifact the run reused comes first
    (tmp_path / "config.json").write_text(json.dumps({"run": run}))
    assert _data_sources(str(tmp_path))[2] == "/elsewhere/rep"


def test_serve_on_ray_without_ray_installed_says_what_to_install(monkeypatch, tmp_path, capsys):
    import sys

    from app.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    assert main(["serve", "--runs-dir", str(tmp_path), "--executor", "ray"]) == 2
    error = capsys.readouterr().err.strip()
    assert "pip install 'reprdice[cluster]'" in error and "\n" not in error
    assert not (tmp_path / "reprdice.db").exists()


def test_representation_summary_reads_the_artifacts_rankings():
    from app.viewer.projections import representation_summary

    assert representation_summary({}) == ""
    summary = representation_summary({
        "repr/ranking_accuracy": 0.991, "repr/action_ranking_accuracy": 0.7,
        "repr/local_action_ranking_accuracy": 0.55, "repr/action_ranking_20": 0.61,
        "repr/action_ranking_50": 0.68, "repr/auxiliary_ranking_accuracy": 0.99,
        "repr/auxiliary_action_ranking_20": 0.83, "repr/auxiliary_swap_accuracy": 0.93})
    lines = summary.split("<br>")
    assert lines[1] == ("held-out rows: next state 0.99 · action uniform 0.70, 5 % 0.55, "
                        "20 % 0.61, 50 % 0.68")
    assert lines[2] == "auxiliary rows: next state 0.99 · action 20 % 0.83 · swap test 0.93"

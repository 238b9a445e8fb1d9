"""The viser inspector: started by the app on its own port, loads a job's rollout and
poses the robot frame by frame."""

from __future__ import annotations

import socket
import urllib.request

import numpy as np
import pytest

from conftest import wait_for


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def viewer_client(tmp_path):
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings

    settings = Settings(runs_dir=tmp_path / "runs", workers=1, poll_interval_s=0.05,
                        viewer_enabled=True, viewer_port=_free_port())
    with TestClient(create_app(settings)) as test_client:
        yield test_client


def test_inspector_plays_a_rendered_rollout(viewer_client):
    client = viewer_client
    state = client.get("/api/viewer").json()
    assert state["port"] and state["loaded"] is None
    page = urllib.request.urlopen(f"http://127.0.0.1:{state['port']}/", timeout=10).read()
    assert b"<html" in page.lower()  # viser serves its client itself, no CDN

    job_id = client.post("/api/jobs", json={"kind": "evaluate", "config": {
        "task": "hopper", "policy": "expert", "episodes": 1, "max_steps": 30,
        "width": 96, "height": 64}}).json()["id"]
    job = wait_for(lambda: (j := client.get(f"/api/jobs/{job_id}").json())["status"]
                   in ("succeeded", "failed") and j, timeout_s=240, what="render job")
    assert job["status"] == "succeeded", job["error"]

    loaded = client.post("/api/viewer/load", json={"job_id": job_id}).json()
    assert loaded["frames"] == 31 and loaded["loaded"].startswith(f"job {job_id}")
    assert loaded["export_url"].endswith("rollouts/episode_0.html")
    assert client.post("/api/viewer/load", json={"job_id": 999}).status_code == 404

    inspector = client.app.state.viewer.inspector
    inspector.playing.value = False
    (geom, handle) = inspector._robot.handles[1]
    inspector.frame_slider.value = 0
    start = np.array(handle.position)
    inspector.frame_slider.value = 30
    assert not np.allclose(start, handle.position)  # the slider moved the robot
    inspector.playing.value = True
    before = inspector.frame_slider.value
    wait_for(lambda: inspector.frame_slider.value != before, timeout_s=10, what="playback")

"""The viser inspector: started by the app on its own port, loads a job's rollout and
poses the robot frame by frame."""

from __future__ import annotations

import socket
import urllib.request

import numpy as np
import pytest

from conftest import authenticated_client, server_settings, wait_for


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def viewer_client(tmp_path):
    from app.main import create_app

    settings = server_settings(tmp_path, workers=1, viewer_enabled=True,
                               viewer_port=_free_port())
    with authenticated_client(create_app(settings)) as test_client:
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


def _listening_addresses(port: int) -> set[str]:
    """The local addresses a TCP port listens on (Linux's /proc/net/tcp, tcp6)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as handle:
            for line in list(handle)[1:]:
                local, state = line.split()[1], line.split()[3]
                address, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                    found.add(address)
    return found


def test_the_inspector_is_reached_only_through_the_authenticated_app(viewer_client):
    import viser
    from fastapi.testclient import TestClient
    from starlette.websockets import WebSocketDisconnect

    from conftest import TEST_TOKEN

    client = viewer_client
    state = client.get("/api/viewer").json()
    assert state["url"] == "/viewer/"
    # viser's own port listens on 127.0.0.1 alone, never on every interface.
    assert _listening_addresses(state["port"]) == {"0100007F"}

    anonymous = TestClient(client.app)
    assert anonymous.get("/viewer/").status_code == 401
    page = client.get("/viewer/")
    assert page.status_code == 200 and b"<html" in page.content.lower()

    own = {"Origin": "http://testserver"}
    protocol = [f"viser-v{viser.__version__}"]
    with pytest.raises(WebSocketDisconnect):  # no token: closed before it opens
        with anonymous.websocket_connect("/viewer", headers=own, subprotocols=protocol) as socket:
            socket.receive_bytes()
    anonymous.post("/api/session", json={"token": TEST_TOKEN}, headers=own)
    with pytest.raises(WebSocketDisconnect):  # a page of another site, with the cookie
        with anonymous.websocket_connect("/viewer", headers={"Origin": "http://evil.example"},
                                         subprotocols=protocol) as socket:
            socket.receive_bytes()
    with anonymous.websocket_connect("/viewer", headers=own, subprotocols=protocol) as socket:
        assert socket.accepted_subprotocol == protocol[0]
        assert len(socket.receive_bytes()) > 0  # viser's first scene messages, relayed

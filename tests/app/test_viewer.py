"""The viser inspector: one view per browser client (its own run, playback and camera),
a follow camera that keeps the body in frame, and the app's authenticated proxy as the
only way in.

Browsers are stood in for by websocket clients that speak viser's protocol: they send
the camera message a real client sends first (viser counts a client connected from it)
and read everything the server sends.
"""

from __future__ import annotations

import socket
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from conftest import authenticated_client, server_settings, wait_for

IMAGE_WIDTH, IMAGE_HEIGHT = 786, 560  # the run page's iframe
FOV = np.deg2rad(50.0)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _look_at_wxyz(position: np.ndarray, look_at: np.ndarray,
                  up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """The orientation of a camera at ``position`` looking at ``look_at`` (OpenCV axes:
    +z forward, -y up), as viser's client reports it."""
    import viser.transforms as tf

    forward = (look_at - position) / np.linalg.norm(look_at - position)
    down = -(up - (up @ forward) * forward)
    down /= np.linalg.norm(down)
    right = np.cross(down, forward)
    return tf.SO3.from_matrix(np.stack([right, down, forward], axis=1)).wxyz


def _camera_message(position=(-1.0, -4.8, 1.8), look_at=(-1.0, 0.0, 0.9)) -> bytes:
    import msgspec
    from viser import _messages

    position, look_at = np.asarray(position, float), np.asarray(look_at, float)
    message = _messages.ViewerCameraMessage(
        wxyz=tuple(_look_at_wxyz(position, look_at)), position=tuple(position), fov=FOV,
        near=0.01, far=1000.0, image_height=IMAGE_HEIGHT, image_width=IMAGE_WIDTH,
        look_at=tuple(look_at), up_direction=(0.0, 0.0, 1.0))
    return msgspec.msgpack.encode(message.as_serializable_dict())


class FakeBrowser:
    """A websocket client of viser's server that says hello like its browser client."""

    def __init__(self, url: str) -> None:
        import viser
        from websockets.sync.client import connect

        self.socket = connect(url, subprotocols=[f"viser-v{viser.__version__}"],
                              max_size=None, compression=None)
        self.socket.send(_camera_message())
        self.received = 0
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for _message in self.socket:
                self.received += 1
        except Exception:  # closed under it
            pass

    def close(self) -> None:
        self.socket.close()


def _hopper_rollout(path: Path, distance: float, steps: int = 60) -> Path:
    """A recorded Hopper episode whose body travels ``distance`` metres along x."""
    from reprdice.evaluation.recording import Rollout

    qpos = np.zeros((steps + 1, 6))
    qpos[:, 0] = np.linspace(0.0, distance, steps + 1)
    qpos[:, 1] = 0.1 * np.sin(np.linspace(0, 6 * np.pi, steps + 1))  # hopping
    rollout = Rollout(task="hopper", qpos=qpos, qvel=np.zeros((steps + 1, 6)),
                      observations=np.zeros((steps + 1, 11)), actions=np.zeros((steps, 3)),
                      rewards=np.ones(steps), dt=0.008, terminated=False, seed=0)
    return rollout.save(path)


def _projection(path: Path, steps: int) -> Path:
    rng = np.random.default_rng(0)
    expert = 40
    np.savez(path, points=rng.uniform(-1, 1, (expert + steps, 3)).astype(np.float32),
             source=np.r_[np.zeros(expert, np.int8), np.full(steps, 2, np.int8)],
             frame=np.r_[np.full(expert, -1), np.arange(steps)],
             source_names=np.array(["expert", "auxiliary", "policy"]),
             feature_source="actor_trunk")
    return path


@pytest.fixture
def inspector(tmp_path):
    from app.viewer.inspector import Inspector

    inspector = Inspector("127.0.0.1", _free_port())
    yield inspector
    inspector.stop()


@pytest.fixture
def two_runs(tmp_path):
    from app.viewer.client_view import RolloutSource

    runs = {}
    for name, distance, steps in (("near", 0.5, 40), ("far", 6.0, 60)):
        folder = tmp_path / name / "rollouts"
        folder.mkdir(parents=True)
        runs[name] = RolloutSource(
            label=f"run {name}",
            episodes={"rollouts/episode_0.npz": _hopper_rollout(folder / "episode_0.npz",
                                                                distance, steps)},
            projection=_projection(folder / "projection.npz", steps))
    return runs


def _open_view(inspector, source) -> tuple[FakeBrowser, object]:
    """Connect a client the way the proxy does (register, then connect); its view."""
    known = set(inspector.views)
    path = inspector.expect(source)
    browser = FakeBrowser(f"ws://127.0.0.1:{inspector.port}{path}")
    view = wait_for(lambda: next((v for k, v in list(inspector.views.items())
                                  if k not in known), None),
                    timeout_s=30, what="the client's view")
    return browser, view


def test_two_clients_on_two_runs_play_independently(inspector, two_runs):
    near_browser, near = _open_view(inspector, two_runs["near"])
    far_browser, far = _open_view(inspector, two_runs["far"])
    try:
        assert near.client.client_id != far.client.client_id
        assert "run near" in near.info.content and "run far" in far.info.content
        assert near.frame_slider.max == 40 and far.frame_slider.max == 60

        # One client's pause stays its own: the other keeps playing.
        near.playing.value = False
        paused_at = near.frame
        started = far.frame
        wait_for(lambda: far.frame != started, timeout_s=10, what="the other client playing")
        time.sleep(0.3)
        assert near.frame == paused_at and not near.playing.value and far.playing.value

        # Each scene is the client's own: posing one robot leaves the other where it is.
        near.show_frame(40)
        far.playing.value = False
        far.show_frame(0)
        assert near.root[0] == pytest.approx(0.5) and far.root[0] == pytest.approx(0.0)
        assert {id(handle) for _, handle in near._robot.handles}.isdisjoint(
            id(handle) for _, handle in far._robot.handles)
        assert near_browser.received > 0 and far_browser.received > 0

        # A client that leaves takes its view with it; the other is untouched.
        near_browser.close()
        wait_for(lambda: near.client.client_id not in inspector.views, timeout_s=10,
                 what="the view dropped")
        assert far.client.client_id in inspector.views and not far.closed
    finally:
        near_browser.close()
        far_browser.close()


def test_a_reconnecting_client_gets_a_fresh_view_of_its_run(inspector, two_runs):
    first, view = _open_view(inspector, two_runs["far"])
    view.playing.value = False
    view.show_frame(30)
    first.close()
    wait_for(lambda: view.client.client_id not in inspector.views, timeout_s=10,
             what="the old view dropped")
    again, rebuilt = _open_view(inspector, two_runs["far"])  # the proxy registers it anew
    try:
        assert rebuilt is not view and rebuilt.episode is not None
        assert "run far" in rebuilt.info.content and rebuilt._robot.handles
    finally:
        again.close()


def test_a_client_without_a_run_is_told_to_open_one(inspector):
    path = inspector.expect(None, message="job 9 has no recorded rollout")
    browser = FakeBrowser(f"ws://127.0.0.1:{inspector.port}{path}")
    try:
        view = wait_for(lambda: next(iter(inspector.views.values()), None), timeout_s=30,
                        what="the view")
        assert view.episode is None and "job 9 has no recorded rollout" in view.info.content
        # A path no proxy registered (someone on the machine, past the proxy) gets no run.
        stranger = FakeBrowser(f"ws://127.0.0.1:{inspector.port}/view/guessed")
        other = wait_for(lambda: next((v for k, v in list(inspector.views.items())
                                       if v is not view), None), timeout_s=30, what="view")
        assert other.source is None
        stranger.close()
    finally:
        browser.close()


def _pixel(camera, point: np.ndarray) -> tuple[float, float, float]:
    """Where ``point`` lands in the camera's image (u, v in pixels; depth)."""
    import viser.transforms as tf

    rotation = tf.SO3(np.asarray(camera.wxyz)).as_matrix()  # camera -> world, OpenCV axes
    in_camera = rotation.T @ (point - np.asarray(camera.position))
    focal = 0.5 * camera.image_height / np.tan(0.5 * camera.fov)
    return (camera.image_width / 2 + focal * in_camera[0] / in_camera[2],
            camera.image_height / 2 + focal * in_camera[1] / in_camera[2], in_camera[2])


def _in_image(camera, point: np.ndarray) -> bool:
    u, v, depth = _pixel(camera, point)
    return depth > 0 and 0 <= u <= camera.image_width and 0 <= v <= camera.image_height


def test_the_follow_camera_keeps_the_body_and_the_projection_in_frame(inspector, two_runs):
    from app.viewer.scene import CLOUD_OFFSET

    browser, view = _open_view(inspector, two_runs["far"])
    try:
        view.playing.value = False
        camera = view.client.camera
        assert view.follow.value  # on by default
        distance = np.linalg.norm(camera.position - camera.look_at)
        for frame in (0, 30, 60):
            view.show_frame(frame)
            body = view.root
            assert body[0] == pytest.approx(6.0 * frame / 60)
            assert _in_image(camera, body), (frame, _pixel(camera, body))
            cloud = np.array([body[0], body[1], 0.0]) + CLOUD_OFFSET
            assert _in_image(camera, cloud), (frame, _pixel(camera, cloud))
            # Following translates the camera: the user's distance and angle stay.
            assert np.linalg.norm(camera.position - camera.look_at) == pytest.approx(distance)

        # Without following, the body walks out of the fixed view: the check can fail.
        view.follow.value = False
        view.show_frame(0)
        camera.position = np.asarray(camera.position) + (np.array([-1.0, 0, 0.9])
                                                         - camera.look_at)
        view.show_frame(60)
        assert not _in_image(camera, view.root)
    finally:
        browser.close()


@pytest.fixture
def viewer_client(tmp_path):
    from app.main import create_app

    settings = server_settings(tmp_path, workers=1, viewer_enabled=True,
                               viewer_port=_free_port())
    with authenticated_client(create_app(settings)) as test_client:
        yield test_client


def test_a_run_page_opens_its_own_view_of_a_rendered_rollout(viewer_client):
    import viser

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

    described = client.post("/api/viewer/load", json={"job_id": job_id}).json()
    assert described["frames"] == 31 and described["loaded"] == f"job {job_id} episode_0"
    assert described["url"] == f"/viewer/jobs/{job_id}/"
    assert described["export_url"].endswith("rollouts/episode_0.html")
    assert client.post("/api/viewer/load", json={"job_id": 999}).status_code == 404
    assert client.get(described["url"]).status_code == 200  # viser's page, proxied

    inspector = client.app.state.viewer.inspector
    protocol = [f"viser-v{viser.__version__}"]
    with client.websocket_connect(f"/viewer/jobs/{job_id}", subprotocols=protocol,
                                  headers={"Origin": "http://testserver"}) as socket:
        socket.send_bytes(_camera_message())
        view = wait_for(lambda: next(iter(inspector.views.values()), None), timeout_s=30,
                        what="the page's view")
        assert view.source.label == f"job {job_id}" and len(view.episode.qpos) == 31
        view.playing.value = False
        (_geom, handle) = view._robot.handles[1]
        view.show_frame(0)
        start = np.array(handle.position)
        view.show_frame(30)
        assert not np.allclose(start, handle.position)  # the frame moved the robot
        view.playing.value = True
        before = view.frame
        wait_for(lambda: view.frame != before, timeout_s=10, what="playback")
        assert len(socket.receive_bytes()) > 0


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
    assert anonymous.get("/viewer/jobs/1/").status_code == 401
    page = client.get("/viewer/")
    assert page.status_code == 200 and b"<html" in page.content.lower()

    own = {"Origin": "http://testserver"}
    protocol = [f"viser-v{viser.__version__}"]
    for path in ("/viewer", "/viewer/jobs/1"):
        with pytest.raises(WebSocketDisconnect):  # no token: closed before it opens
            with anonymous.websocket_connect(path, headers=own, subprotocols=protocol) as ws:
                ws.receive_bytes()
    anonymous.post("/api/session", json={"token": TEST_TOKEN}, headers=own)
    for path in ("/viewer", "/viewer/jobs/1"):
        with pytest.raises(WebSocketDisconnect):  # a page of another site, with the cookie
            with anonymous.websocket_connect(path, headers={"Origin": "http://evil.example"},
                                             subprotocols=protocol) as ws:
                ws.receive_bytes()
    with anonymous.websocket_connect("/viewer", headers=own, subprotocols=protocol) as ws:
        assert ws.accepted_subprotocol == protocol[0]
        assert len(ws.receive_bytes()) > 0  # viser's first scene messages, relayed
    # A job that does not exist: the view opens and says so, rather than a dead socket.
    inspector = client.app.state.viewer.inspector
    with anonymous.websocket_connect("/viewer/jobs/999", headers=own,
                                     subprotocols=protocol) as ws:
        ws.send_bytes(_camera_message())
        view = wait_for(lambda: next(iter(inspector.views.values()), None), timeout_s=30,
                        what="the view")
        assert view.source is None and "999" in view.info.content

"""The live inspector: a viser server (its own loopback port, its own threads) where every
browser client gets its own view (:class:`app.viewer.client_view.ClientView`) of the run
it was opened on, played back by one shared clock.

Which run a client shows is settled before it connects: the app's proxy resolves the run
of the page's URL, registers it here under a fresh single-use key (:meth:`expect`), and
opens viser's websocket at ``/view/<key>``; the client's connection carries that path.
It runs in the server process but does no training: a view reads two .npz files, and a
frame is forward kinematics plus a batch of pose updates to one client.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from typing import Any

import mujoco

from app.viewer.client_view import (INITIAL_CAMERA_POSITION, INITIAL_LOOK_AT, ClientView,
                                    RolloutSource)
from app.viewer.scene import model_of

log = logging.getLogger(__name__)

# Pose updates per second while playing; each is one batch of messages to a client, and a
# slow (software-rendering) browser falls behind at higher rates.
DISPLAY_HZ = 20.0
VIEW_PREFIX = "/view/"
# A registered key whose websocket never arrives is forgotten after this long.
PENDING_TTL_S = 120.0


class Inspector:
    def __init__(self, host: str, port: int) -> None:
        import viser

        self.server = viser.ViserServer(host=host, port=port, label="reprdice inspector",
                                        verbose=False)
        self.port = self.server.get_port()
        self.server.initial_camera.position = INITIAL_CAMERA_POSITION
        self.server.initial_camera.look_at = INITIAL_LOOK_AT
        self._lock = threading.Lock()
        self._pending: dict[str, tuple[float, RolloutSource | None, str | None]] = {}
        self.views: dict[int, ClientView] = {}
        self._models: dict[str, mujoco.MjModel] = {}
        self.server.on_client_connect(self._connected)
        self.server.on_client_disconnect(self._disconnected)
        self._stop = threading.Event()
        self._player = threading.Thread(target=self._play_loop, name="inspector-playback",
                                        daemon=True)
        self._player.start()

    def expect(self, source: RolloutSource | None, message: str | None = None) -> str:
        """Register what the next client on the returned path shows (``source``, or only
        ``message`` when there is nothing to show); the path is single-use."""
        key = secrets.token_urlsafe(16)
        now = time.monotonic()
        with self._lock:
            for stale in [k for k, (at, *_) in self._pending.items()
                          if now - at > PENDING_TTL_S]:
                del self._pending[stale]
            self._pending[key] = (now, source, message)
        return VIEW_PREFIX + key

    def _request_path(self, client: Any) -> str:
        # viser gives a client handle no request details; its websocket server keeps each
        # client's connection (with the handshake's request) by client id.
        connections = getattr(self.server._websock_server, "_live_connections", {})
        request = getattr(connections.get(client.client_id), "request", None)
        return request.path if request is not None else "/"

    def _model_of(self, task: str) -> mujoco.MjModel:
        # Views read the model and never write it (each poses its own MjData).
        with self._lock:
            if task not in self._models:
                self._models[task] = model_of(task)
            return self._models[task]

    def _connected(self, client: Any) -> None:
        path = self._request_path(client)
        with self._lock:
            pending = self._pending.pop(path[len(VIEW_PREFIX):], None) \
                if path.startswith(VIEW_PREFIX) else None
        source, message = (pending[1], pending[2]) if pending else (None, None)
        view = ClientView(client, source, self._model_of, message=message)
        with self._lock:
            self.views[client.client_id] = view
        # A client that left while its view was being built has had its disconnect
        # callback already: drop the view it would otherwise leave ticking.
        if client.client_id not in self.server.get_clients():
            self._disconnected(client)

    def _disconnected(self, client: Any) -> None:
        with self._lock:
            view = self.views.pop(client.client_id, None)
        if view is not None:
            view.close()

    def _play_loop(self) -> None:
        period = 1.0 / DISPLAY_HZ
        last = time.monotonic()
        while not self._stop.wait(period):
            now = time.monotonic()
            elapsed, last = now - last, now
            with self._lock:
                views = list(self.views.values())
            for view in views:
                try:
                    view.tick(elapsed)
                except Exception:  # one client's failure must not stop the others' playback
                    log.exception("inspector playback failed for client %s",
                                  view.client.client_id)

    def state(self) -> dict[str, Any]:
        with self._lock:
            views = list(self.views.values())
        return {"port": self.port, "clients": [view.state() for view in views]}

    def stop(self) -> None:
        self._stop.set()
        self._player.join(timeout=5)
        self.server.stop()

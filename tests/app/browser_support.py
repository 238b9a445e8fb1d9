"""What the real-browser tests share: Debian's chromium and its flags, and a dashboard
served by ``reprdice serve`` on 127.0.0.1 with the token it printed at start-up."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import urllib.request
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

from conftest import wait_for

CHROMIUM = "/usr/bin/chromium"
# No network beyond loopback here: keep chromium from reaching for updates or sync.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass(frozen=True)
class Dashboard:
    url: str
    token: str
    """The token the server made and printed at start-up (none was configured)."""
    log: Path
    """The server's output."""

    def call(self, path: str, body: dict | None = None) -> dict:
        """The API the way a script calls it: the token as a bearer header."""
        return api_call(self.url, self.token, path, body)


def api_call(url: str, token: str, path: str, body: dict | None = None) -> dict:
    """GET ``url + path`` (POST ``body`` as JSON) with ``token`` as a bearer header; the
    JSON answer."""
    request = urllib.request.Request(
        f"{url}{path}", method="GET" if body is None else "POST",
        headers={"Content-Type": "application/json", "Authorization": f"Bearer {token}"},
        data=None if body is None else json.dumps(body).encode())
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.load(response)


def serve_dashboard(tmp_path: Path, extra_args: Sequence[str] = ()) -> Iterator[Dashboard]:
    """A fixture's body: ``reprdice serve`` with no token configured (it makes one and
    prints the login link), up and healthy, stopped with SIGINT afterwards."""
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing; .ci/run must install Debian's chromium")
        pytest.skip(f"{CHROMIUM} not installed")
    port, viewer_port = _free_port(), _free_port()
    log_path = tmp_path / "server.log"
    log = log_path.open("wb")
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port),
         "--viewer-port", str(viewer_port), "--runs-dir", str(tmp_path / "runs"),
         *extra_args],
        stdout=log, stderr=subprocess.STDOUT,
        env={**{k: v for k, v in os.environ.items() if not k.startswith("REPRDICE_TOKEN")},
             "OMP_NUM_THREADS": "1"})

    def printed_token() -> str | None:
        assert process.poll() is None, log_path.read_text()
        found = re.search(r"\?token=([A-Za-z0-9_-]+)", log_path.read_text())
        return found and found.group(1)

    dashboard = Dashboard(f"http://127.0.0.1:{port}",
                          wait_for(printed_token, timeout_s=60, what="the start-up line"),
                          log_path)

    def healthy() -> bool:
        try:
            return dashboard.call("/api/health")["status"] == "ok"
        except OSError:
            assert process.poll() is None, log_path.read_text()
            return False

    wait_for(healthy, timeout_s=60, what="server start")
    try:
        yield dashboard
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
        log.close()

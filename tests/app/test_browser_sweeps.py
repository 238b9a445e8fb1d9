"""A real browser against a real server (Debian's chromium, driven by Playwright): launch
a 2 x 2 sweep from the launch form's axes editor, watch its score table fill on the sweep
page, then manage its runs on the runs table: filter by a config value, rename one inline,
archive it (and find it under "archived"), delete it after the confirmation.

Select with ``-m browser``. CI installs chromium; elsewhere the test skips without it.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import pytest

from conftest import wait_for

pytestmark = pytest.mark.browser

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

    def call(self, path: str, body: dict | None = None) -> dict:
        """The API the way a script calls it: the token as a bearer header."""
        request = urllib.request.Request(
            f"{self.url}{path}", method="GET" if body is None else "POST",
            headers={"Content-Type": "application/json",
                     "Authorization": f"Bearer {self.token}"},
            data=None if body is None else json.dumps(body).encode())
        with urllib.request.urlopen(request, timeout=10) as response:
            return json.load(response)


@pytest.fixture
def server(tmp_path, tiny_expert_dataset):
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing; .ci/run must install Debian's chromium")
        pytest.skip(f"{CHROMIUM} not installed")
    port, viewer_port = _free_port(), _free_port()
    log = (tmp_path / "server.log").open("wb")
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port),
         "--viewer-port", str(viewer_port), "--runs-dir", str(tmp_path / "runs"),
         "--data-root", str(tiny_expert_dataset.parent)],
        stdout=log, stderr=subprocess.STDOUT,
        env={**{k: v for k, v in os.environ.items() if not k.startswith("REPRDICE_TOKEN")},
             "OMP_NUM_THREADS": "1"})
    base = f"http://127.0.0.1:{port}"

    def printed_token() -> str | None:
        assert process.poll() is None, (tmp_path / "server.log").read_text()
        found = re.search(r"\?token=([A-Za-z0-9_-]+)", (tmp_path / "server.log").read_text())
        return found and found.group(1)

    dashboard = Dashboard(base, wait_for(printed_token, timeout_s=60, what="the start-up line"))

    def healthy() -> bool:
        try:
            return dashboard.call("/api/health")["status"] == "ok"
        except OSError:
            assert process.poll() is None, (tmp_path / "server.log").read_text()
            return False

    wait_for(healthy, timeout_s=60, what="server start")
    yield dashboard
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
    log.close()


def test_sweep_from_the_form_and_manage_its_runs(server, tiny_expert_dataset):
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        errors: list[str] = []
        page = browser.new_page(viewport={"width": 1300, "height": 900})
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.on("dialog", lambda dialog: dialog.accept())  # the delete's confirmation
        page.goto(f"{server.url}/?token={server.token}")
        page.wait_for_url("**/ui/index.html")

        page.goto(f"{server.url}/ui/launch.html?kind=imitate")
        form = page.locator("#form")
        form.locator("[name=algo]").select_option("bc")
        form.locator("[name=task]").select_option("hopper")
        form.locator("[name=expert_dataset]").fill(str(tiny_expert_dataset))
        for name, value in (("steps", "200"), ("log_every", "50"), ("eval_every", "100"),
                            ("eval_episodes", "1"), ("checkpoint_every", "100")):
            form.locator(f"[name={name}]").fill(value)
        form.locator("[name=__name]").fill("lr grid")
        form.locator("#add-axis").click()
        rows = form.locator("#axis-rows .axis-row")
        rows.nth(0).locator(".axis-field").fill("seed")
        rows.nth(0).locator(".axis-values").fill("0, 1")
        rows.nth(1).locator(".axis-field").fill("algo_config.lr")
        rows.nth(1).locator(".axis-values").fill("0.001, -1")
        form.locator("#submit").click()  # a refused cell: nothing is launched
        expect(form.locator("#axes-error")).to_contain_text("algo_config.lr")
        assert server.call("/api/jobs")["total"] == 0
        rows.nth(1).locator(".axis-values").fill("0.001, 0.0003")
        form.locator("#submit").click()
        page.wait_for_url("**/ui/sweep.html?id=*")
        sweep_id = page.url.rsplit("=", 1)[1]
        expect(page.locator("#cells tbody tr")).to_have_count(4)
        table = page.locator("#table tbody tr")
        expect(table).to_have_count(2)
        for index in range(2):  # each row's end score over both seeds
            expect(table.nth(index).locator("td.end")).to_contain_text("(2)", timeout=240_000)
        expect(page.locator("#status")).to_have_text("succeeded", timeout=60_000)
        cells = server.call(f"/api/sweeps/{sweep_id}")["cells"]
        first = cells[0]["job_id"]

        page.goto(f"{server.url}/ui/index.html")
        page.locator("#where").fill("lr < 0.0005")
        expect(page.locator("#runs tbody tr")).to_have_count(2)
        assert "where=" in page.url  # the query is kept in the URL
        page.locator("#where").fill("")
        expect(page.locator("#runs tbody tr")).to_have_count(4)
        row = page.locator(f"#runs tbody tr[data-id='{first}']")
        row.locator("[data-action=rename]").click()
        row.locator("input.rename").fill("the <b>best</b> cell")
        row.locator("input.rename").press("Enter")
        expect(row.locator("td.name a").first).to_have_text("the <b>best</b> cell")
        assert server.call(f"/api/jobs/{first}")["name"] == "the <b>best</b> cell"
        row.locator("[data-action=archive]").click()
        expect(page.locator("#runs tbody tr")).to_have_count(3)
        page.locator("#archived").check()
        expect(page.locator("#runs tbody tr")).to_have_count(1)
        page.locator(f"#runs tbody tr[data-id='{first}'] [data-action=delete]").click()
        expect(page.locator("#runs tbody tr")).to_have_count(0)
        assert server.call("/api/jobs")["total"] == 3
        assert not errors, errors
        browser.close()

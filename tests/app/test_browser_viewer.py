"""The embedded inspector in a real browser (Debian's chromium, driven by Playwright)
against ``reprdice serve``: two pages on two runs, each switched between the runs again
and again, always show their own run in their own view.

Select with ``-m browser``. CI installs chromium; elsewhere the test skips without it.
"""

from __future__ import annotations


import pytest

from browser_support import CHROMIUM, CHROMIUM_ARGS, Dashboard, serve_dashboard
from conftest import wait_for

pytestmark = pytest.mark.browser

SWITCHES = 10


@pytest.fixture
def server(tmp_path):
    yield from serve_dashboard(tmp_path)


def _rendered_run(server: Dashboard, steps: int) -> int:
    job_id = server.call("/api/jobs", {"kind": "evaluate", "config": {
        "task": "hopper", "policy": "expert", "episodes": 1, "max_steps": steps,
        "width": 96, "height": 64, "projection": False}})["id"]

    def finished() -> bool:
        job = server.call(f"/api/jobs/{job_id}")
        assert job["status"] not in ("failed", "cancelled"), job.get("error")
        return job["status"] == "succeeded"

    wait_for(finished, timeout_s=240, what=f"render job {job_id}")
    return job_id


def test_two_pages_on_two_runs_keep_their_own_views(server):
    from playwright.sync_api import expect, sync_playwright

    # Two runs told apart by their length: 20 and 35 steps (21 and 36 frames).
    runs = {_rendered_run(server, 20): 20, _rendered_run(server, 35): 35}
    first, second = list(runs)

    def shows(page, job_id: int) -> None:
        expect(page.locator("#viewer-info")).to_contain_text(f"job #{job_id}", timeout=20_000)
        page.locator("#viewer").scroll_into_view_if_needed()
        viewer = page.frame_locator("#viewer")
        expect(viewer.locator("canvas").first).to_be_attached(timeout=60_000)
        # The panel starts collapsed so the scene gets the frame; a click opens it.
        viewer.get_by_role("button", name="Expand panel").click(timeout=60_000)
        # The view's own label and frame counter: this page's run, not the other's.
        body = viewer.locator("body")
        expect(body).to_contain_text(f"job {job_id} episode_0", timeout=60_000)
        expect(body).to_contain_text(f"/ {runs[job_id]} ·", timeout=30_000)
        other = second if job_id == first else first
        expect(body).not_to_contain_text(f"job {other} episode_0")

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        errors: list[str] = []
        # Two tabs of one browser: one login cookie, two views.
        context = browser.new_context(viewport={"width": 1300, "height": 900})
        pages = [context.new_page() for _ in range(2)]
        for page in pages:
            page.on("pageerror", lambda error: errors.append(str(error)))
        pages[0].goto(f"{server.url}/?token={server.token}")
        pages[0].wait_for_url("**/ui/index.html")

        for switch in range(SWITCHES):
            # Each page moves to the run the other one just showed.
            order = (first, second) if switch % 2 == 0 else (second, first)
            for page, job_id in zip(pages, order):
                page.goto(f"{server.url}/ui/run.html?id={job_id}")
            for page, job_id in zip(pages, order):
                shows(page, job_id)
        page_views = server.call("/api/viewer")
        browser.close()
    assert not errors, errors
    assert page_views["loaded"] is None  # nothing is loaded for everyone
    log = server.log.read_text()
    assert "already removed" not in log, log[-3000:]
    assert "Traceback" not in log, log[-3000:]

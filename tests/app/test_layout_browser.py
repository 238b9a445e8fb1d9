"""The dashboard's layout, theme and columns in a real browser (Debian's chromium, driven by
Playwright) against the app served over HTTP, its jobs held by a stand-in executor so that
nothing trains and every state is set by the test:

- from 1000 px up the page never scrolls sideways (the runs table scrolls in its panel),
  and a run's sixteen curves sit in a grid of several columns;
- the theme follows the system's light or dark scheme, the plotly charts with it;
- a running job shows its time left beside its progress bar, and an evaluation its
  results as tables instead of one-point curves;
- a column of a config field is picked, sorted by, kept through a reload and a saved view.

Select with ``-m browser``. CI installs chromium; elsewhere the tests skip without it.
"""

from __future__ import annotations

import os
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from browser_support import CHROMIUM, CHROMIUM_ARGS, api_call
from conftest import TEST_TOKEN, TINY_BC, HeldExecutor, server_settings, wait_for

pytestmark = pytest.mark.browser

CURVES = 16


@dataclass(frozen=True)
class Served:
    url: str
    app: object
    running: int
    """An imitation job held running, 50 of 200 steps done, with 16 curves."""
    evaluation: int
    """An evaluation of three episodes."""
    lr_runs: dict[str, int]
    """BC runs tagged ``lr`` by their learning rate: 1e-05, 0.01 and (the default) 0.001."""

    def call(self, path: str, body: dict | None = None) -> dict:
        return api_call(self.url, TEST_TOKEN, path, body)


def _set(app, job_id: int, **values) -> None:
    from sqlalchemy.orm import Session

    from app.storage.models import Job

    with Session(app.state.engine) as session:
        job = session.get(Job, job_id)
        for name, value in values.items():
            setattr(job, name, value)
        session.commit()


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> Iterator[Served]:
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing; .ci/run must install Debian's chromium")
        pytest.skip(f"{CHROMIUM} not installed")
    import uvicorn

    from app.main import create_app

    tmp_path = tmp_path_factory.mktemp("layout")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    app = create_app(server_settings(tmp_path, allowed_hosts=["127.0.0.1"], workers=1),
                     HeldExecutor())
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning", timeout_graceful_shutdown=2))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, timeout_s=60, what="the server to start")
    url = f"http://127.0.0.1:{port}"
    stub = Served(url, app, 0, 0, {})

    def submit(kind: str, config: dict, **extra) -> int:
        return stub.call("/api/jobs", {"kind": kind, "config": config, **extra})["id"]

    # A long name and many tags: the table is wider than 1000 px.
    running = submit("imitate", TINY_BC, name="a long descriptive run name " * 3,
                     tags=["baseline", "hopper-grid", "wide-network", "seed-sweep"])
    wait_for(lambda: stub.call(f"/api/jobs/{running}")["status"] == "running",
             timeout_s=30, what="the held job to run")
    _set(app, running, progress_step=50, total_steps=200,
         started_at=datetime.now(UTC) - timedelta(seconds=100))
    stub.call(f"/api/jobs/{running}/metrics", {"points": {
        f"train/metric_{index:02d}": [[10 * step, float((step * (index + 1)) % 17)]
                                      for step in range(100)] for index in range(CURVES)}})
    evaluation = submit("evaluate", {"task": "hopper", "policy": "random", "episodes": 3,
                                     "render_episodes": 0, "projection": False})
    stub.call(f"/api/jobs/{evaluation}/metrics", {"points": {
        "eval/episode_return": [[1, 11.5], [2, 12.5], [3, 13.0]],
        "eval/episode_length": [[1, 20.0], [2, 21.0], [3, 22.0]],
        "eval/return_mean": [[3, 12.33]], "eval/return_std": [[3, 0.62]]}})
    lr_runs = {label: submit("imitate", {**TINY_BC, "algo_config": config}, tags=["lr"])
               for label, config in (("1e-05", {"lr": 1e-5}), ("0.01", {"lr": 1e-2}),
                                     ("0.001", {}))}
    yield Served(url, app, running, evaluation, lr_runs)
    server.should_exit = True
    thread.join(timeout=30)


@pytest.fixture(scope="module")
def browser(served):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield launched
        launched.close()


def _page(browser, served: Served, errors: list[str], width: int = 1300, **options):
    page = browser.new_page(viewport={"width": width, "height": 900}, **options)
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{served.url}/?token={TEST_TOKEN}")
    page.wait_for_url("**/ui/index.html")
    return page


SCROLL_WIDTH = "document.scrollingElement.scrollWidth"
PLOT_TOPS = ("[...document.querySelectorAll('#plots .plot')]"
             ".map(d => Math.round(d.getBoundingClientRect().top))")


def test_no_sideways_scroll_from_1000_px_and_curves_in_a_grid(browser, served):
    from playwright.sync_api import expect

    errors: list[str] = []
    per_row = {}
    for width in (1000, 1600):
        page = _page(browser, served, errors, width)
        expect(page.locator("#runs tbody tr")).to_have_count(5)
        if width == 1000:  # the table is wider than its panel: it scrolls there...
            assert page.locator(".table-scroll").first.evaluate(
                "e => e.scrollWidth > e.clientWidth + 100")
        # ...and the page never does.
        assert page.evaluate(SCROLL_WIDTH) <= width, (width, page.evaluate(SCROLL_WIDTH))

        page.goto(f"{served.url}/ui/run.html?id={served.running}")
        expect(page.locator("#plots .plot .main-svg").first).to_be_attached(timeout=20_000)
        expect(page.locator("#plots .plot")).to_have_count(CURVES)
        page.wait_for_timeout(500)  # plotly's responsive resize
        assert page.evaluate(SCROLL_WIDTH) <= width, (width, page.evaluate(SCROLL_WIDTH))
        tops = page.evaluate(PLOT_TOPS)
        per_row[width] = tops.count(tops[0])
        # Whole rows of plots, so the page is a few rows tall, not sixteen.
        height = page.locator("#plots").evaluate("e => e.getBoundingClientRect().height")
        assert height < (CURVES / per_row[width] + 1) * 262, (width, height)
        page.close()
    assert per_row[1000] >= 2 and per_row[1600] >= 4, per_row
    assert not errors, errors


def _luminance(colour: str) -> float:
    """The mean of an ``rgb(r, g, b)``, ``#rrggbb`` or ``#rgb`` colour's channels, 0 to 255."""
    colour = colour.strip()
    if colour.startswith("#"):
        digits = colour[1:] if len(colour) == 7 else "".join(c * 2 for c in colour[1:4])
        channels = [int(digits[i:i + 2], 16) for i in (0, 2, 4)]
    else:
        channels = [float(c) for c in colour[colour.index("(") + 1:colour.index(")")]
                    .split(",")[:3]]
    return sum(channels) / 3


def test_the_theme_follows_the_system_and_the_charts_follow_the_theme(browser, served):
    from playwright.sync_api import expect

    errors: list[str] = []
    seen = {}
    for scheme in ("dark", "light"):
        page = _page(browser, served, errors, color_scheme=scheme)
        page.goto(f"{served.url}/ui/run.html?id={served.running}")
        plot = page.locator("#plots .plot").first
        expect(plot.locator(".main-svg").first).to_be_attached(timeout=20_000)
        seen[scheme] = {
            "body": page.evaluate("getComputedStyle(document.body).backgroundColor"),
            "panel": page.evaluate(
                "getComputedStyle(document.querySelector('.panel')).backgroundColor"),
            "paper": plot.evaluate("d => d._fullLayout.paper_bgcolor"),
            "plot": plot.evaluate("d => d._fullLayout.plot_bgcolor"),
            "font": plot.evaluate("d => d._fullLayout.font.color"),
            "grid": plot.evaluate("d => d._fullLayout.yaxis.gridcolor")}
        page.close()
    dark, light = seen["dark"], seen["light"]
    for part in ("body", "panel", "paper", "plot"):
        assert _luminance(dark[part]) < 60, (part, dark)
        assert _luminance(light[part]) > 220, (part, light)
    assert _luminance(dark["font"]) > 180 and _luminance(light["font"]) < 80, seen
    # Grid lines a little off the background, either way.
    assert 0 < _luminance(dark["grid"]) - _luminance(dark["plot"]) < 60, dark
    assert 0 < _luminance(light["plot"]) - _luminance(light["grid"]) < 60, light
    assert not errors, errors


def test_time_left_beside_progress_and_an_evaluation_as_tables(browser, served):
    from playwright.sync_api import expect

    errors: list[str] = []
    # 50 of 200 steps in 4000 s: 12,000 s left, 3.3 h (3.25 to 3.35 h: 20 s of slack for
    # the pages to load).
    _set(served.app, served.running, started_at=datetime.now(UTC) - timedelta(seconds=4000))
    page = _page(browser, served, errors)
    eta = page.locator(f"#runs tbody tr[data-id='{served.running}'] .eta")
    expect(eta).to_have_text(" 3.3 h left")
    page.goto(f"{served.url}/ui/run.html?id={served.running}")
    expect(page.locator("#details")).to_contain_text("50 / 200 3.3 h left")

    page.goto(f"{served.url}/ui/run.html?id={served.evaluation}")
    results = page.locator("#results tbody tr")
    expect(results).to_have_count(2)
    expect(results.nth(0)).to_have_text("eval/return_mean12.33")
    episodes = page.locator("#episodes")
    expect(episodes.locator("thead th")).to_have_text(["episode", "length", "return"])
    expect(episodes.locator("tbody tr")).to_have_count(3)
    expect(episodes.locator("tbody tr").nth(2)).to_have_text("32213")
    expect(page.locator("#curves-panel")).to_be_hidden()
    assert page.locator("#plots .plot").count() == 0  # no one-point curves
    assert not errors, errors


def test_a_config_column_sorted_kept_through_a_reload_and_a_saved_view(browser, served):
    from playwright.sync_api import expect

    errors: list[str] = []
    page = _page(browser, served, errors)
    page.on("dialog", lambda dialog: dialog.accept("by lr"))  # the view's name
    page.goto(f"{served.url}/ui/index.html?tag=lr")
    rows = page.locator("#runs tbody tr")
    expect(rows).to_have_count(3)
    page.locator("#columns summary").click()
    page.locator("#add-column").fill("algo_config.lr")
    page.locator("#add-column-button").click()
    header = page.locator("#runs th[data-column='algo_config.lr']")
    expect(header).to_have_text("lr")
    header.click()  # descending first
    expect(page.locator("#runs th.sorted")).to_have_attribute("data-column", "algo_config.lr")
    header.click()  # then ascending
    expect(page.locator("#runs th.sorted.asc")).to_have_count(1)
    ascending = [served.lr_runs[label] for label in ("1e-05", "0.001", "0.01")]
    values = page.locator("#runs tbody td[data-column='algo_config.lr']")

    def shown() -> None:
        expect(rows).to_have_count(3)
        expect(values).to_have_text(["1.00e-5", "0.001", "0.01"])
        assert [int(r.get_attribute("data-id")) for r in rows.all()] == ascending
        expect(page.locator("#runs th.sorted.asc")).to_have_attribute(
            "data-column", "algo_config.lr")

    shown()
    assert "cols=" in page.url and "sort=algo_config.lr" in page.url and "tag=lr" in page.url
    page.reload()
    shown()
    page.locator("#save-view").click()
    expect(page.locator("#views option[value='by lr']")).to_have_count(1)
    page.goto(f"{served.url}/ui/index.html")
    expect(rows).to_have_count(5)
    expect(page.locator("#runs th[data-column='algo_config.lr']")).to_have_count(0)
    page.locator("#views").select_option("by lr")
    page.wait_for_url("**/ui/index.html?*tag=lr*")
    shown()
    expect(page.locator("#delete-view")).to_be_visible()
    page.close()
    assert not errors, errors

"""A real browser against a real server (Debian's chromium, driven by Playwright): launch
a 2 x 2 sweep from the launch form's axes editor, watch its score table fill on the sweep
page, then manage its runs on the runs table: filter by a config value, rename one inline,
archive it (and find it under "archived"), delete it after the confirmation.

Select with ``-m browser``. CI installs chromium; elsewhere the test skips without it.
"""

from __future__ import annotations


import pytest

from browser_support import CHROMIUM, CHROMIUM_ARGS, serve_dashboard

pytestmark = pytest.mark.browser

@pytest.fixture
def server(tmp_path, tiny_expert_dataset):
    yield from serve_dashboard(tmp_path, ["--data-root", str(tiny_expert_dataset.parent)])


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

"""The dashboard's trial view and Fig. 5's evidence panel on a stored simulated study: the hybrid
guard's mode losses under theta, drawn in Debian's Chromium (Playwright) and by the REST figure.

Chromium missing: skipped with a message on a developer machine, a failure when CI is set.
"""

from __future__ import annotations

import json
import math

import pytest

from server.cli import main
from tests.studies.studies_live import ADMIN, serve
from server.devtools.chromium import CHROMIUM, CHROMIUM_ARGS
from tests.support import ARTIFACTS, require_chromium


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    data = tmp_path_factory.mktemp("sim-evidence")
    assert main(["simulate", "--data", str(data), "--participants", "2", "--seed", "4", "--quiet"]) == 0
    with serve(data) as live:
        yield live


def test_fig5_draws_the_losses_panel_of_a_stored_trial(simulated):
    with simulated.api() as c:
        sid = next(s["id"] for s in c.get("/api/studies").json() if s["name"].startswith("simulated"))
        trials = c.get(f"/api/studies/{sid}/trials").json()
        hybrid = next(t for t in trials if t["condition"] == "hybrid")
        ticks = [json.loads(line) for line in c.get(f"/api/trials/{hybrid['id']}/ticks").text.splitlines()]
        # the stored evidence the panel draws: every tick evaluated, losses finite or "inf", recoverable 0/1
        assert all(t["recoverable"] in (0.0, 1.0) for t in ticks)
        assert all(v == "inf" or (isinstance(v, float) and math.isfinite(v)) for t in ticks for v in t["losses"])
        default = c.get(f"/api/studies/{sid}/figures/fig5.png")
        chosen = c.get(f"/api/studies/{sid}/figures/fig5.svg", params={"trial": hybrid["id"]})
        assert default.status_code == 200 and default.content[:8] == b"\x89PNG\r\n\x1a\n"
        assert chosen.status_code == 200 and b"<svg" in chosen.content
        assert f"trial {hybrid['id']} (participant {hybrid['participant_id']})".encode() in chosen.content
        assert "not eligible".encode() in chosen.content
        assert c.get(f"/api/studies/{sid}/figures/fig5.png", params={"trial": 999_999}).status_code == 404
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "fig5-evidence.png").write_bytes(default.content)


def open_trial(page, trial_id, view, shows):
    """Click a trial's row until the view shows it (the table is re-rendered every second, so a
    click can land on a row being replaced)."""
    from playwright.sync_api import expect

    for attempt in range(5):
        page.locator(f"#trials tbody tr[data-id='{trial_id}']").click()
        try:
            expect(view).to_contain_text(shows, timeout=2000)
            return
        except AssertionError:
            if attempt == 4:
                raise


@pytest.mark.slow
@pytest.mark.browser
def test_the_trial_view_draws_a_hybrid_trials_evidence(simulated):
    require_chromium("the dashboard trial view")
    from playwright.sync_api import expect, sync_playwright

    with simulated.api() as c:
        sid = next(s["id"] for s in c.get("/api/studies").json() if s["name"].startswith("simulated"))
        trials = c.get(f"/api/studies/{sid}/trials").json()
    hybrid = next(t for t in trials if t["condition"] == "hybrid")
    manual = next(t for t in trials if t["condition"] == "manual")
    problems: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=[*CHROMIUM_ARGS, "--enable-unsafe-swiftshader"])
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
                if m.type == "error" and "Failed to load resource" not in m.text else None)
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        # failed requests by URL (the console names none): only the monitor's, off here, may fail
        page.on("response", lambda r: problems.append(f"{r.status} {r.url}")
                if r.status >= 400 and not r.url.endswith("/api/monitor") else None)
        try:
            page.goto(simulated.url + "/dashboard")
            page.fill("#token", ADMIN)
            page.click("#login-form button[type=submit]")
            page.locator("#studies tbody tr", has_text="simulated").first.click()
            view = page.locator("#trial-evidence")
            open_trial(page, hybrid["id"], view, f"trial {hybrid['id']}")
            expect(view.locator("path[data-mode]")).to_have_count(3)
            for mode in ("1", "0.5", "0"):
                assert len(view.locator(f"path[data-mode='{mode}']").get_attribute("d")) > 100
            expect(view).to_contain_text(f"trial {hybrid['id']}")
            assert view.locator("g[data-part='authority'] rect").count() > 0  # the automation held authority
            page.locator("#trial-view").screenshot(path=str(ARTIFACTS / "dashboard-trial-view.png"))
            open_trial(page, manual["id"], view, "no guard evidence stored")
        except Exception:
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard-trial-view-failure.png"), full_page=True)
            raise
        finally:
            browser.close()
    assert problems == []

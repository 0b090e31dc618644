"""The experimenter dashboard in Debian's Chromium (Playwright): log in, create a study, enroll a
participant, see a bot's live session and its completed trial, download the CSV; no console errors.

Chromium missing: skipped with a message on a developer machine, a failure when CI is set.
"""

from __future__ import annotations

import asyncio
import csv
import io
import threading

import pytest

from server.bot import play
from server.settings import Settings
from server.devtools.chromium import CHROMIUM, CHROMIUM_ARGS
from server.devtools.loopback import free_port, running_app
from tests.support import ARTIFACTS, require_chromium

pytestmark = [pytest.mark.slow, pytest.mark.browser]

ARGS = [*CHROMIUM_ARGS, "--enable-unsafe-swiftshader"]
ADMIN = "dashboard-admin-token-0123456789"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    require_chromium("the dashboard test")
    s = Settings.build(environ={}, data_dir=tmp_path_factory.mktemp("dash"), port=free_port(),
                       admin_token=ADMIN, expert_demos=3, monitor=True)
    with running_app(s):
        yield f"http://127.0.0.1:{s.port}"


def test_dashboard_flow(server, tmp_path):
    from playwright.sync_api import expect, sync_playwright

    problems: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        page = browser.new_page(accept_downloads=True, viewport={"width": 1280, "height": 900})
        page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        try:
            page.goto(server + "/dashboard")
            page.fill("#token", ADMIN)
            page.click("#login-form button[type=submit]")
            expect(page.locator("#app")).to_be_visible()
            assert page.evaluate("sessionStorage.getItem('hsc.admin')") == ADMIN
            expect(page.locator("#monitor-link")).to_be_visible()  # the lead's GET /api/monitor

            page.fill("#study-name", "dash-study")
            page.select_option("#study-protocol", "paper")
            page.select_option("#study-ordering", "balanced")
            page.fill("#study-trials", "1")
            page.click("#create-form button[type=submit]")
            expect(page.locator("#current-name")).to_contain_text("dash-study")
            expect(page.locator("#studies tbody tr", has_text="dash-study")).to_contain_text("balanced")

            page.click("#enroll")
            row = page.locator("#participants tbody tr").first
            expect(row).to_contain_text("novice")
            token = row.get_attribute("data-token")
            pid = row.locator("td").first.inner_text()
            assert row.locator("a").get_attribute("href").endswith(f"/p/{token}")

            bot = threading.Thread(target=lambda: asyncio.run(play(server, token, skill=0.5, seed=1, max_trials=1,
                                                                   keep_states=False)), daemon=True)
            bot.start()
            live = page.locator(f"#sessions tbody tr[data-participant='{pid}']")
            expect(live).to_be_visible(timeout=15000)
            expect(live).to_contain_text("running", timeout=15000)
            theta = live.locator("td").nth(4)
            expect(theta).not_to_have_text("–", timeout=10000)
            assert 0.0 <= float(theta.inner_text()) <= 1.0
            rtt = live.locator("td").nth(6)  # the round trip the bot's inputs report (issue 24)
            expect(rtt).not_to_have_text("–", timeout=10000)
            assert 0 <= float(rtt.inner_text()) < 1000
            done = page.locator("#trials tbody tr[data-status='completed']")
            expect(done).to_have_count(1, timeout=30000)
            bot.join(timeout=30)

            with page.expect_download() as dl:
                page.click("#export-csv")
            path = tmp_path / "trials.csv"
            dl.value.save_as(path)
            rows = list(csv.DictReader(io.StringIO(path.read_text())))
            assert [r["status"] for r in rows if r["status"] == "completed"] == ["completed"]
            assert {"participant_id", "condition", "block", "j_ratio", "theta_avg", "x0_x", "rtt_ms_median"} <= set(rows[0])
            assert rows[0]["participant_id"] == pid
        except Exception:
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard-failure.png"), full_page=True)
            raise
        finally:
            browser.close()
    assert problems == []

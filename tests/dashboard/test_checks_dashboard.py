"""Issue 22 in the dashboard (Chromium against the real server): the preflight of a study made
from the online protocol is shown with its problems and its texts as participants see them, the
public link does not open (the button says why; a stale page's click gets the server's 409), the
preview opens the participant flow as a pilot (counted apart), the progress panel counts the
novices by status and block order with the next order, the trial table numbers trials as
participants saw them and filters; a copy with fixed texts opens its link."""

from __future__ import annotations

import asyncio
import re
import threading

import pytest

from server.bot import play
from server.settings import Settings
from studies.protocol import STUDIES_DIR
from server.devtools.chromium import CHROMIUM, CHROMIUM_ARGS
from server.devtools.loopback import free_port, running_app
from tests.support import ARTIFACTS, require_chromium

pytestmark = [pytest.mark.slow, pytest.mark.browser]
ADMIN = "dashboard-checks-token-0123456789"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    require_chromium("the dashboard checks test")
    protocols = tmp_path_factory.mktemp("protocols")
    text = (STUDIES_DIR / "online.toml").read_text()
    short = {"practice_trials": "1", "trial_steps": "30", "countdown": "0.0"}  # the shipped study, but quick
    for key, value in short.items():
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
        assert n == 1, key
    (protocols / "online.toml").write_text(text)
    s = Settings.build(environ={}, data_dir=tmp_path_factory.mktemp("dash22"), port=free_port(), admin_token=ADMIN,
                       expert_demos=3, protocols_dir=protocols)
    with running_app(s):
        yield f"http://127.0.0.1:{s.port}"


def bots(base: str, tokens: list[str]) -> None:
    async def all_of_them():
        return await asyncio.gather(*(play(base, t, skill=0.4, seed=i, keep_states=False) for i, t in enumerate(tokens)))

    t = threading.Thread(target=lambda: asyncio.run(all_of_them()), daemon=True)
    t.start()
    t.join(timeout=120)


def test_preflight_preview_progress_and_trial_numbers(server):
    from playwright.sync_api import expect, sync_playwright

    base = server
    problems: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        ctx = browser.new_context(viewport={"width": 1400, "height": 1100})
        page = ctx.new_page()
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        try:
            page.goto(base + "/dashboard")
            page.fill("#token", ADMIN)
            page.click("#login-form button[type=submit]")
            expect(page.locator("#app")).to_be_visible()
            page.fill("#study-name", "online-dry")
            page.select_option("#study-protocol", "online")
            page.fill("#study-trials", "1")
            page.click("#create-form button[type=submit]")
            expect(page.locator("#current-name")).to_contain_text("online-dry")

            # The preflight: the placeholder code, the missing contact, the texts with the plan's numbers.
            code = page.locator("#preflight-problems li[data-key='completion.code']")
            expect(code).to_contain_text("still holds the placeholder 'CHANGE-ME'")
            expect(page.locator("#preflight [data-problems]")).to_have_attribute("data-problems", "3")
            expect(page.locator("#preflight [data-text=consent]")).to_contain_text("you fly 3 short trials (1 s each)")
            expect(page.locator("#link-toggle")).to_be_disabled()
            expect(page.locator("#link-blocked")).to_be_visible()
            # A page that still offers the button (opened before the check) gets the server's refusal.
            # (enabled and clicked in one step: the dashboard's refresh disables it again meanwhile)
            page.evaluate("const b = document.getElementById('link-toggle'); b.disabled = false; b.click()")
            expect(page.locator("#status")).to_contain_text("409 the public link cannot open while the preflight finds 3 problems")
            expect(page.locator("#link-url")).to_have_attribute("data-open", "false")

            # The preview: the participant flow as a pilot, in a new tab, starting at the consent page.
            with ctx.expect_page() as popup:
                page.click("#preview")
            pilot = popup.value
            pilot.wait_for_load_state()
            expect(pilot.locator("#study-text")).to_contain_text("you fly 3 short trials")
            expect(page.locator("#participants tbody tr td:nth-child(2)", has_text="pilot")).to_have_count(1)
            expect(page.locator("#progress")).to_contain_text("Not counted: 1 pilot.")
            pilot.close()

            # Two novices through the whole protocol; the panel counts them, the table numbers their trials.
            for _ in range(2):
                page.click("#enroll")
            rows = page.locator("#participants tbody tr[data-role=novice]")
            expect(rows).to_have_count(2)
            ids = [int(r.locator("td").first.inner_text()) for r in rows.all()]
            bots(base, [r.get_attribute("data-token") for r in rows.all()])
            expect(page.locator("#progress-target")).to_contain_text("Target 24 novices (4 per block order): 2 completed, 22 to go.")
            expect(page.locator("#progress-status tr[data-status=completed] td.n")).to_have_text("2")
            expect(page.locator("#progress-orders tbody tr")).to_have_count(6)
            expect(page.locator("#progress-orders tr[data-next=true]")).to_have_count(1)
            expect(page.locator("#progress-next")).to_contain_text("The next novice (enrollment 2) gets")
            page.select_option("#trial-participant", str(ids[0]))
            numbers = page.locator("#trials tbody tr td:nth-child(3)")
            expect(numbers).to_have_text(["P1", "1", "2", "3"])
            expect(page.locator("#trials tbody tr[data-participant]")).to_have_count(4)
            page.select_option("#trial-participant", "")
            page.select_option("#trial-condition", "practice")
            expect(page.locator("#trials tbody tr")).to_have_count(2)
            expect(page.locator("#trial-count")).to_have_text("2 of 8 trial attempts")
            page.select_option("#trial-condition", "")
            page.screenshot(path=str(ARTIFACTS / "dashboard_checks.png"), full_page=True)

            # Texts changed without TOML: a copy with a contact and a code, checked, then its link opens.
            page.click("#copy-study")
            expect(page.locator("#study-protocol")).to_have_value(re.compile(r"^study:\d+$"))
            text = page.input_value("#text-consent-text").replace(
                "write to CHANGE-ME (your e-mail address)", "write to quadrotor-study@uni-lab.de")
            page.fill("#text-consent-text", text)
            page.fill("#text-completion-code", "C7A1B2")
            page.click("#check-texts")
            expect(page.locator("#draft-preflight [data-problems]")).to_have_attribute("data-problems", "0")
            page.click("#create-form button[type=submit]")
            expect(page.locator("#current-name")).to_contain_text("online-dry-2")
            expect(page.locator("#preflight [data-problems]")).to_have_attribute("data-problems", "0")
            expect(page.locator("#link-toggle")).to_be_enabled()
            page.click("#link-toggle")
            expect(page.locator("#link-url")).to_have_attribute("data-open", "true")
            expect(page.locator("#preflight [data-text=consent]")).to_contain_text("quadrotor-study@uni-lab.de")
        except Exception:
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard-checks-failure.png"), full_page=True)
            raise
        finally:
            browser.close()
    assert problems == []

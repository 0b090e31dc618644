"""Issue 16 in the dashboard (Chromium against the real server).

Acceptance 4: withdraw and delete from the dashboard, each confirmed; the links afterwards show
the refusal page and store nothing; after the delete no row of that participant remains in any
table (SQL), the audit row exists without personal data, and the other participants' rows are
untouched. Acceptance 5: a malformed protocol file next to good ones is listed with its
line/column error, in GET /api/protocols (200) and the dashboard, and a study is still created
from a good one. Also: the public link's open/close control, statuses, trial numbers from 1,
the analysis as tables with the TLX, figures only once they exist, no stale banner.
"""

from __future__ import annotations

import asyncio
import shutil
import sqlite3
import threading

import httpx
import pytest

from records.store import db_path
from server.bot import play
from server.settings import Settings
from studies.protocol import STUDIES_DIR
from server.devtools.chromium import CHROMIUM, CHROMIUM_ARGS
from server.devtools.loopback import free_port, running_app
from tests.support import ARTIFACTS, require_chromium

pytestmark = [pytest.mark.slow, pytest.mark.browser]
ADMIN = "dashboard-admin-token-0123456789"
BAD = 'name = "broken"\ntrials_per_condition = = 3\n'
TABLES = ("participants", "trials", "tick_blocks", "events", "answers")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    require_chromium("the dashboard test")
    protocols = tmp_path_factory.mktemp("protocols")
    shutil.copy(STUDIES_DIR / "paper.toml", protocols / "paper.toml")
    (protocols / "broken.toml").write_text(BAD)
    s = Settings.build(environ={}, data_dir=tmp_path_factory.mktemp("dash16"), port=free_port(),
                       admin_token=ADMIN, expert_demos=3, trials_per_condition=1, expert_trials=1, trial_steps=30, countdown=0.0,
                       protocols_dir=protocols)
    with running_app(s):
        yield f"http://127.0.0.1:{s.port}", s.data_dir


def rows_of(data_dir, pid: int) -> dict[str, int]:
    db = sqlite3.connect(db_path(data_dir))
    try:
        out = {t: db.execute(f"SELECT COUNT(*) FROM {t} WHERE {'id' if t == 'participants' else 'participant_id'} = ?",
                             (pid,)).fetchone()[0] for t in TABLES}
        out["all"] = sum(db.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in TABLES)
        return out
    finally:
        db.close()


def bot(base: str, token: str, trials: int) -> None:
    t = threading.Thread(target=lambda: asyncio.run(play(base, token, skill=0.5, seed=1, max_trials=trials,
                                                         keep_states=False)), daemon=True)
    t.start()
    t.join(timeout=60)


def test_protocol_errors_link_withdraw_delete_and_analysis(server, tmp_path):
    from playwright.sync_api import expect, sync_playwright

    base, data_dir = server
    listing = httpx.get(f"{base}/api/protocols", headers={"Authorization": f"Bearer {ADMIN}"})
    assert listing.status_code == 200
    (bad,) = [p for p in listing.json() if p.get("error")]
    assert bad["file"] == "broken" and (bad["line"], bad["column"]) == (2, 24) and "not valid TOML" in bad["error"]
    assert [p["file"] for p in listing.json() if not p.get("error")] == ["paper"]

    problems: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        ctx = browser.new_context(viewport={"width": 1280, "height": 1000})
        page = ctx.new_page()
        page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        dialogs: list[str] = []
        page.on("dialog", lambda d: (dialogs.append(d.message), d.accept()))
        try:
            page.goto(base + "/dashboard")
            page.fill("#token", ADMIN)
            page.click("#login-form button[type=submit]")
            expect(page.locator("#app")).to_be_visible()
            err = page.locator("#protocol-errors li[data-file=broken]")
            expect(err).to_contain_text("broken.toml cannot be used (line 2, column 24)")

            # Acceptance 5: a study from the good protocol, with the bad one listed.
            page.fill("#study-name", "online-dash")
            page.select_option("#study-protocol", "paper")
            page.fill("#study-trials", "1")
            page.click("#create-form button[type=submit]")
            expect(page.locator("#current-name")).to_contain_text("online-dash")
            # The analysis before any trial: tables say what is missing, no figure, no broken image.
            page.click("#analyze")
            expect(page.locator("#status")).to_contain_text("no figures yet")
            assert page.locator("#fig5").is_hidden() and page.locator("#fig6").is_hidden()

            # The public link: opened, then closed again, from the dashboard.
            page.click("#link-toggle")
            expect(page.locator("#link-url")).to_have_attribute("data-open", "true")
            link = page.inner_text("#link-url")
            assert "/s/" in link and httpx.get(link).status_code == 200
            page.click("#link-toggle")
            expect(page.locator("#link-url")).to_have_attribute("data-open", "false")
            assert httpx.get(link.replace(" (closed)", "")).status_code == 403

            for _ in range(3):
                page.click("#enroll")
            rows = page.locator("#participants tbody tr")
            expect(rows).to_have_count(3)
            people = [(int(r.locator("td").first.inner_text()), r.get_attribute("data-token")) for r in rows.all()]
            (p1, t1), (p2, t2), (p3, t3) = people
            expect(rows.nth(0).locator("td").nth(2)).to_have_text("enrolled")
            bot(base, t1, 1)
            bot(base, t2, 5)
            expect(page.locator(f"#participants tbody tr[data-token='{t2}'] td").nth(2)).to_have_text("in progress")
            expect(page.locator(f"#participants tbody tr[data-token='{t2}'] td").nth(5)).to_have_text("5 / 6")
            numbers = page.locator("#trials tbody tr td:nth-child(3)").all_inner_texts()
            assert "1" in numbers and "0" not in numbers  # trial numbers from 1, as the participant sees them

            # Withdraw participant 3 while their page is open: the page shows the refusal.
            participant = ctx.new_page()
            participant.goto(f"{base}/p/{t3}")
            participant.wait_for_selector("body[data-screen=welcome]")
            page.locator(f"#participants tbody tr[data-token='{t3}'] button.withdraw").click()
            participant.wait_for_selector("body[data-screen=refused]", timeout=10_000)
            assert participant.inner_text("#panel-title") == "Participation ended"
            assert "Withdraw participant" in dialogs[-1]
            expect(page.locator(f"#participants tbody tr[data-token='{t3}']")).to_have_attribute("data-status",
                                                                                                 "withdrawn")
            before = rows_of(data_dir, p3)
            participant.goto(f"{base}/p/{t3}")
            participant.wait_for_selector("body[data-screen=refused]")
            assert participant.inner_text("#panel-title") == "Participation ended"
            ARTIFACTS.mkdir(exist_ok=True)
            participant.screenshot(path=str(ARTIFACTS / "refused_withdrawn_live.png"))
            assert rows_of(data_dir, p3) == before  # the refused link stored nothing

            # Delete participant 1: every row of theirs goes, participant 2's stay, an audit row.
            other_before = rows_of(data_dir, p2)
            mine = rows_of(data_dir, p1)
            assert mine["trials"] >= 1 and mine["tick_blocks"] >= 1 and mine["events"] >= 1
            page.locator(f"#participants tbody tr[data-token='{t1}'] button.delete").click()
            expect(page.locator(f"#participants tbody tr[data-token='{t1}']")).to_have_count(0)
            assert "Delete participant" in dialogs[-1] and "cannot be undone" in dialogs[-1]
            gone = rows_of(data_dir, p1)
            assert {t: gone[t] for t in TABLES} == dict.fromkeys(TABLES, 0)
            other_after = rows_of(data_dir, p2)
            assert {t: other_after[t] for t in TABLES} == {t: other_before[t] for t in TABLES}
            db = sqlite3.connect(db_path(data_dir))
            audit = db.execute("SELECT action, participant_id, detail FROM audit").fetchall()
            db.close()
            assert [(a, p) for a, p, _ in audit] == [("delete_participant", p1)]
            assert t1 not in audit[0][2] and '"trials": ' in audit[0][2]
            participant.goto(f"{base}/p/{t1}")
            participant.wait_for_selector("body[data-screen=refused]")
            assert participant.inner_text("#panel-title") == "This link does not work"
            assert rows_of(data_dir, p1)["all"] == gone["all"]

            # The analysis as tables; then a second study deleted from the dashboard.
            page.click("#analyze")
            expect(page.locator("#analysis table[data-table=conditions]")).to_be_visible()
            expect(page.locator("#status")).not_to_contain_text("409")
            page.screenshot(path=str(ARTIFACTS / "dashboard_online.png"), full_page=True)
            page.fill("#study-name", "to-delete")
            page.select_option("#study-protocol", "paper")
            page.click("#create-form button[type=submit]")
            expect(page.locator("#current-name")).to_contain_text("to-delete")
            page.click("#enroll")
            expect(page.locator("#participants tbody tr")).to_have_count(1)
            page.click("#delete-study")
            expect(page.locator("#studies tbody tr", has_text="to-delete")).to_have_count(0)
            expect(page.locator("#status")).to_contain_text("deleted (1 participant erased")
        except Exception:
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard-online-failure.png"), full_page=True)
            raise
        finally:
            browser.close()
    problems = [p for p in problems if "409" not in p and "404" not in p and "403" not in p]
    assert problems == []

"""Issue 16: a study run online, in Chromium against the real server.

Acceptance 1: a panel participant opens the public link with PROLIFIC_PID / STUDY_ID /
SESSION_ID, consents, flies the practice and the trials, answers the NASA-TLX after each block
(once with the mouse, once with the keyboard, once with a gamepad) and the end questionnaire,
sees the completion code and is sent back to the panel; the exports carry the PID on the
participant, its trials and its answers; reopening the link with the same PID resumes.
Acceptance 3: declining stores one decline row and nothing else and shows the declined text.
"""

from __future__ import annotations

import json

import pytest
from web_flow import continue_after_feedback, pass_press_step, run_until_feedback, shot, start_trial, wait_for

from server.throttle import LocalBuckets


pytestmark = [pytest.mark.slow, pytest.mark.browser]

CONSENT = {
    "title": "Landing a quadrotor: information and consent",
    "text": "You will land a simulated quadrotor about **12 times**. It takes about 10 minutes.\n\n"
            "- Your answers and flights are stored under a code, never with your name.\n"
            "- You may stop at any time.\n\nQuestions: the research team, quadrotor-study@uni-lab.de.",
    "checkbox": "I have read this information and agree to take part.",
    "declined_text": "You declined to take part. Nothing about you has been stored. Return to the panel.",
}
END = {"id": "end", "after": "end", "title": "Last questions", "items": [
    {"id": "enjoy", "type": "likert", "text": "I enjoyed the task.", "low": "Strongly disagree",
     "high": "Strongly agree"},
    {"id": "comments", "type": "text", "text": "Anything you want to tell us?", "max_length": 300}]}
PANEL = {"params": ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"], "id_param": "PROLIFIC_PID"}


def online_study(srv, name: str, redirect: str = "") -> tuple[dict, str]:
    completion = {"code": "C7A1B2", "text": "Thank you for taking part."}
    if redirect:
        completion |= {"redirect": redirect, "redirect_after": 1.0}
    r = srv.api.post("/api/studies", json={"name": name, "protocol": "paper", "seed": 16, "overrides": {
        "trials_per_condition": 1, "practice_trials": 1, "trial_steps": 30, "countdown": 0.3,
        "ordering": "balanced", "consent": CONSENT, "panel": PANEL, "completion": completion,
        "questionnaires": [{"id": "tlx", "after": "block", "preset": "nasa-tlx"}, END]}})
    assert r.status_code == 201, r.text
    study = r.json()
    link = srv.api.post(f"/api/studies/{study['id']}/link", json={"open": True})
    assert link.status_code == 200, link.text
    return study, link.json()["url"]


def table(srv, sid: int, name: str) -> list[dict]:
    r = srv.api.get(f"/api/studies/{sid}/export", params={"format": "json", "table": name})
    assert r.status_code == 200, r.text
    return r.json()


def connect(srv):
    """A connection of its own to the server's store (SQLite or PostgreSQL), not the server's."""
    return srv.app.state.runtime.store.stream_conn()


TABLES = ("SELECT name FROM sqlite_master WHERE type = 'table'",
          "SELECT tablename FROM pg_tables WHERE schemaname = 'public'")


def row_counts(srv) -> dict[str, int]:
    db = connect(srv)
    try:
        names = [r[0] for r in db.execute(TABLES[bool(srv.database_url)]).fetchall()]
        return {n: db.execute(f"SELECT COUNT(*) FROM {n}").fetchone()[0] for n in names}
    finally:
        db.close()


def fly_one(probe) -> None:
    """From a trial card: start, let the time run out, continue after the feedback."""
    start_trial(probe)
    run_until_feedback(probe)
    continue_after_feedback(probe)


def tlx_values(probe) -> dict:
    return probe.page.evaluate("() => window.hsc.page.form.answers()")


def test_a_panel_participant_from_the_public_link_to_the_completion_code(live_server, probe, browser):
    srv, page = live_server, probe.page
    redirect = f"{srv.base}/static/favicon.svg?done={{PROLIFIC_PID}}&s={{SESSION_ID}}"
    study, link = online_study(srv, "online-a1", redirect)
    sid = study["id"]
    url = f"{link}?PROLIFIC_PID=abc&STUDY_ID=s1&SESSION_ID=x"

    page.goto(url)
    page.wait_for_selector("#study[data-page=consent]")
    assert page.inner_text("#study-title") == CONSENT["title"]
    assert page.inner_text("#study-text strong") == "12 times" and page.locator("#study-text li").count() == 2
    shot(page, "consent")
    assert page.is_disabled("#agree")  # not before the box is ticked
    page.check("#consent-check")
    page.click("#agree")
    page.wait_for_url("**/p/*")
    token = page.url.rsplit("/", 1)[1]
    probe.wait_screen("welcome")
    (p,) = [q for q in srv.api.get(f"/api/studies/{sid}/participants").json() if q["token"] == token]
    assert p["external_id"] == "abc" and p["panel"] == {"PROLIFIC_PID": "abc", "STUDY_ID": "s1", "SESSION_ID": "x"}
    assert p["status"] == "in progress" and p["consented_at"] is not None  # connected: started

    pass_press_step(probe, "keyboard")  # welcome -> press -> instructions -> the practice card
    assert page.inner_text("#panel-title") == "Practice 1 of 1"
    fly_one(probe)  # the practice: no questionnaire after it
    probe.wait_screen("ready")
    assert page.inner_text("#panel-title") == "Trial 1 of 3"

    # Block 1, then its TLX with the mouse.
    page.keyboard.press("Enter")
    run_until_feedback(probe)
    page.wait_for_selector("#panel-action:not([disabled])", state="visible", timeout=5000)
    wait_for(page, "document.getElementById('panel-hint').textContent.includes('questions about this block')")
    page.keyboard.press("Enter")
    probe.wait_screen("questionnaire")
    assert page.locator(".q-slider").count() == 6
    labels = page.locator(".q-item strong").all_inner_texts()
    assert labels == ["Mental demand. ", "Physical demand. ", "Temporal demand. ", "Performance. ", "Effort. ",
                      "Frustration. "]
    assert page.locator(".q-item[data-item=performance] .q-anchors").inner_text().split() == ["Perfect", "Failure",
                                                                                             "–"]
    shot(page, "questionnaire_tlx")
    page.click("#panel-action")  # nothing answered yet: refused, the first item marked
    assert "6 left" in page.inner_text("#panel-hint")
    assert page.locator(".q-item[data-missing=true]").count() == 6
    for n, item in enumerate(("mental", "physical", "temporal", "performance", "effort", "frustration")):
        box = page.locator(f"#q-{item}").bounding_box()
        page.mouse.click(box["x"] + box["width"] * (0.1 + 0.15 * n), box["y"] + box["height"] / 2)
    mouse = tlx_values(probe)
    assert all(v is not None for v in mouse.values()) and mouse["mental"] < mouse["frustration"], mouse
    page.click("#panel-action")
    probe.wait_screen("ready")
    block1 = probe.messages("questionnaire")[-1]["questionnaire"]
    assert block1["block"] == 0 and block1["condition"] == probe.messages("trial")[1]["trial"]["condition"]

    # Block 2, then its TLX with the keyboard only.
    fly_one(probe)
    probe.wait_screen("questionnaire")
    for n in range(6):
        for _ in range(n + 1):
            page.keyboard.press("ArrowRight")
        page.keyboard.press("Enter")  # the next item (after the last: the button)
    assert page.evaluate("document.activeElement.id") == "panel-action"
    keys = tlx_values(probe)
    assert list(keys.values()) == [55, 60, 65, 70, 75, 80], keys
    page.keyboard.press("Enter")
    probe.wait_screen("ready")

    # Reopening the link with the same PID (a fresh browser: no cookie) resumes this participant.
    page.close()
    other = browser.new_context(viewport={"width": 1280, "height": 720})
    page = other.new_page()
    page.add_init_script(path=str(probe_pad_js()))
    probe.page = page
    page.on("pageerror", lambda err: probe.problems.append(f"pageerror: {err}"))
    page.goto(url)
    page.wait_for_url(f"**/p/{token}")
    probe.wait_screen("welcome")
    assert page.inner_text("#panel-title") == "Welcome back"
    pass_press_step(probe, "gamepad")
    assert page.inner_text("#panel-title") == "Trial 3 of 3"

    # Block 3, then its TLX with the gamepad: stick right moves a slider, a button goes on.
    page.keyboard.press("Enter")
    run_until_feedback(probe)
    probe.page.wait_for_selector("#panel-action:not([disabled])", state="visible", timeout=5000)
    probe.press_pad_button(0)
    probe.wait_screen("questionnaire")
    for n in range(6):
        page.evaluate("() => { window.__pad.axes[0] = 1; }")
        page.wait_for_timeout(80 + 300 * n)  # one step, then one more every 300 ms
        page.evaluate("() => { window.__pad.axes[0] = 0; }")
        page.wait_for_timeout(80)
        probe.press_pad_button(0)
    pad = tlx_values(probe)
    assert all(v is not None and v > 50 for v in pad.values()) and pad["mental"] < pad["frustration"], pad
    assert page.evaluate("document.activeElement.id") == "panel-action"
    probe.press_pad_button(0)

    # The end questionnaire: a Likert item and free text, then the completion code and the redirect.
    probe.wait_screen("questionnaire")
    assert page.inner_text("#panel-title") == "Last questions"
    page.check("#q-enjoy-6")
    page.fill("#q-comments", "Fun, the gusts were hard.")
    shot(page, "questionnaire_end")
    page.click("#panel-action")
    probe.wait_screen("done")
    assert page.inner_text("#completion-code") == "C7A1B2"
    assert page.get_attribute("#completion-link", "href") == f"{srv.base}/static/favicon.svg?done=abc&s=x"
    shot(page, "done_completion")
    page.wait_for_url("**/static/favicon.svg?done=abc&s=x", timeout=10_000)

    # The exports carry the PID on the participant, its trials and its answers.
    (prow,) = [r for r in table(srv, sid, "participants") if r["participant_id"] == p["id"]]
    assert prow["external_id"] == "abc" and json.loads(prow["panel"])["SESSION_ID"] == "x"
    assert prow["status"] == "completed" and prow["completion_shown_at"] is not None
    trials = [t for t in table(srv, sid, "trials") if t["participant_id"] == p["id"]]
    assert len(trials) == 4 and {t["external_id"] for t in trials} == {"abc"}
    answers = [a for a in table(srv, sid, "questionnaires") if a["participant_id"] == p["id"]]
    assert len(answers) == 3 * 6 + 2 and {a["external_id"] for a in answers} == {"abc"}
    tlx = [a for a in answers if a["questionnaire"] == "tlx"]
    assert {a["block"] for a in tlx} == {0, 1, 2} and {a["preset"] for a in tlx} == {"nasa-tlx"}
    assert sorted(a["value"] for a in tlx if a["block"] == 1) == [55, 60, 65, 70, 75, 80]
    assert {a["item"]: (a["value"], a["text"]) for a in answers if a["questionnaire"] == "end"} == {
        "enjoy": (6.0, None), "comments": (None, "Fun, the gusts were hard.")}
    conditions = {t["block"]: t["condition"] for t in trials if t["block"] >= 0}
    assert {a["block"]: a["condition"] for a in tlx} == conditions
    csv_text = srv.api.get(f"/api/studies/{sid}/export", params={"table": "questionnaires"}).text
    assert csv_text.splitlines()[0].startswith("study_id,participant_id,external_id,role,questionnaire")

    # The same link again (the cookie of this browser): this participant, already complete, the code again.
    page.goto(url)
    page.wait_for_url(f"**/p/{token}")
    probe.wait_screen("done")
    assert page.inner_text("#panel-title") == "Already completed"
    assert page.inner_text("#completion-code") == "C7A1B2"
    other.close()


def probe_pad_js():
    from conftest import FAKE_PAD_JS

    return FAKE_PAD_JS


def test_declining_consent_stores_one_row_and_nothing_else(live_server, probe):
    srv, page = live_server, probe.page
    study, link = online_study(srv, "online-a3")
    before = row_counts(srv)
    page.goto(f"{link}?PROLIFIC_PID=nope&STUDY_ID=s1&SESSION_ID=y")
    page.wait_for_selector("#study[data-page=consent]")
    page.click("#decline")
    page.wait_for_selector("#study[data-page=declined]")
    assert page.inner_text("#study-text") == CONSENT["declined_text"]
    shot(page, "declined")
    after = row_counts(srv)
    assert {k: after[k] - before.get(k, 0) for k in after if after[k] != before.get(k, 0)} == {"declines": 1}
    db = connect(srv)
    row = db.execute("SELECT * FROM declines ORDER BY id DESC LIMIT 1").fetchone()
    db.close()
    assert row[1] == study["id"] and len(row[3]) == 64  # study, time, the digest of the text declined: no PID
    assert srv.api.get("/api/studies").json()[-1]["declines"] == 1


def test_a_closed_link_takes_no_one_new(live_server, probe):
    srv, page = live_server, probe.page
    study, link = online_study(srv, "online-closed")
    assert srv.api.post(f"/api/studies/{study['id']}/link", json={"open": False}).json()["open"] is False
    page.goto(link)
    assert page.inner_text("h1") == "This study is closed"
    shot(page, "link_closed")
    probe.problems[:] = [p for p in probe.problems if "403" not in p]  # the page's own status


class StillClock(LocalBuckets):
    """Buckets in memory whose clock stands still: nothing refills (a burst's count exact)."""

    def take(self, key: str, rate: float, burst: float, now: float | None = None) -> float:
        return super().take(key, rate, burst, now=0.0)


def test_twelve_browsers_at_once_get_each_order_twice_and_a_burst_gets_429(live_server, browser):
    """Acceptance 2 in Chromium: 12 visitors (a browser context each) consent at about the same
    moment; the balanced ordering gives each of the 6 block orders to two of them. Then one page
    fires 100 requests at the link at once: past the budget they are answered 429. The budget's
    clock is held still for the burst (no refill), so exactly ``link_burst`` pass, whatever the
    machine's speed; the refill rate is tests/server/test_throttle.py's."""
    srv = live_server
    study, link = online_study(srv, "online-a2")
    rt = srv.app.state.runtime
    rt.visits = type(rt.visits)(rt.settings.link_burst, rt.settings.link_per_s)  # this test's own budget
    contexts = [browser.new_context() for _ in range(12)]
    try:
        pages = [c.new_page() for c in contexts]
        for i, page in enumerate(pages):
            page.goto(f"{link}?PROLIFIC_PID=v{i}&STUDY_ID=s1&SESSION_ID=z")
            page.wait_for_selector("#study[data-page=consent]")
            page.check("#consent-check")
        for page in pages:  # every click's enroll request is on its way before the first answer
            page.evaluate("document.getElementById('agree').click()")
        for page in pages:
            page.wait_for_url("**/p/*", timeout=15_000)
        tokens = {page.url.rsplit("/", 1)[1] for page in pages}
        people = srv.api.get(f"/api/studies/{study['id']}/participants").json()
        assert {p["token"] for p in people} == tokens and len(people) == 12
        orders = {}
        for p in people:
            orders[tuple(p["order"])] = orders.get(tuple(p["order"]), 0) + 1
        assert len(orders) == 6 and set(orders.values()) == {2}, orders
        rt.visits = type(rt.visits)(rt.settings.link_burst, rt.settings.link_per_s, buckets=StillClock())
        codes = pages[0].evaluate("""async (url) => {
            const rs = await Promise.all(Array.from({length: 100}, () => fetch(url, {redirect: 'manual'})));
            return {codes: rs.map((r) => r.status),
                    retry: rs.find((r) => r.status === 429)?.headers.get('retry-after')};
        }""", link)
        # The budget lets through the burst, no more; every other request is answered 429.
        refused = sum(c == 429 for c in codes["codes"])
        assert refused == 100 - rt.settings.link_burst, codes
        assert all(c < 400 for c in codes["codes"] if c != 429), codes  # the others were served
        assert codes["retry"] and codes["retry"].isdigit()
    finally:
        for c in contexts:
            c.close()
        # The burst emptied this address's budget: the tests after it (same server) start full.
        rt.visits = type(rt.visits)(rt.settings.link_burst, rt.settings.link_per_s)


def test_a_lab_link_asks_for_consent_first_and_a_decline_ends_it(live_server, probe):
    """A participant enrolled by hand in a study with a consent page answers it on their own link
    before anything runs: agreeing goes on to the welcome screen, declining marks them declined
    (and withdrawn) and their link shows the declined text from then on; no trial, no event."""
    srv, page = live_server, probe.page
    study, _ = online_study(srv, "online-lab")
    agree, decline = srv.enroll(study["id"]), srv.enroll(study["id"])
    page.goto(agree["url"])
    page.wait_for_selector("#study[data-page=consent]")
    page.check("#consent-check")
    page.click("#agree")
    probe.wait_screen("welcome")
    assert page.url == agree["url"]
    before = row_counts(srv)
    page.goto(decline["url"])
    page.wait_for_selector("#study[data-page=consent]")
    page.click("#decline")
    page.wait_for_selector("#study[data-page=declined]")
    page.goto(decline["url"])
    assert page.inner_text("h1") == "You declined"
    probe.problems[:] = [p for p in probe.problems if "403" not in p]
    people = {p["id"]: p for p in srv.api.get(f"/api/studies/{study['id']}/participants").json()}
    assert people[agree["id"]]["consented_at"] is not None and people[agree["id"]]["status"] == "in progress"
    assert people[decline["id"]]["status"] == "declined"
    after = row_counts(srv)
    assert after["participants"] == before["participants"]  # (the other participant's page may create a trial)
    db = connect(srv)
    mine = [db.execute(f"SELECT COUNT(*) FROM {t} WHERE participant_id = ?", (decline["id"],)).fetchone()[0]
            for t in ("events", "trials", "answers", "tick_blocks")]
    db.close()
    assert mine == [0, 0, 0, 0]  # the declined participant never ran anything

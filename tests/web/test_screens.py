"""Issue 13: buttons work exactly when their hint says so; every refusal says the true reason
and what to do; a screenshot of every participant screen (the rest are taken by the tests of
acceptance 1-4), listed in docs/participant.md.
"""

from __future__ import annotations

import asyncio
import re
import threading

import pytest
from web_flow import SCREENSHOTS, continue_after_feedback, open_and_pass_press_step, shot, wait_for

from server.bot import play
from tests.support import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.browser]

# On every change of the panel: the screen, the button's state and the hint (a
# MutationObserver callback runs right after the DOM change that caused it). At the first
# sight of a feedback screen's button a stray Enter is pressed, as a participant mashing the key.
WATCH_JS = """() => {
    window.__panel = [];
    const panel = document.getElementById('panel'), action = document.getElementById('panel-action');
    const hint = document.getElementById('panel-hint');
    let strayDone = false;
    const look = () => {
        const screen = document.body.dataset.screen;
        window.__panel.push({screen, hidden: action.hidden || panel.hidden, disabled: action.disabled,
                             hint: hint.textContent});
        if (screen === 'feedback' && !action.hidden && !strayDone) {
            strayDone = true;
            window.dispatchEvent(new KeyboardEvent('keydown', {key: 'Enter', code: 'Enter'}));
            window.__afterStray = {screen: document.body.dataset.screen, disabled: action.disabled,
                                   hint: hint.textContent};
        }
    };
    look();
    new MutationObserver(look).observe(panel, {subtree: true, childList: true, attributes: true, characterData: true});
}"""


def test_buttons_work_exactly_when_the_hint_names_a_key(live_server, probe):
    srv, page = live_server, probe.page
    study = srv.new_study("screens-hints", conditions=["manual"], trials_per_condition=2, trial_steps=20, countdown=0.5,
                          practice_trials=1)
    part = srv.enroll(study["id"])
    page.goto(part["url"])
    probe.wait_screen("welcome")
    page.evaluate(WATCH_JS)
    shot(page, "welcome")
    page.keyboard.press("Enter")
    probe.wait_screen("press")
    shot(page, "press")
    page.keyboard.press("k")
    probe.wait_screen("instructions")
    page.wait_for_timeout(2200)  # the animation at its first lean
    text = page.inner_text("#panel")
    assert "Let go and it levels itself" in text and "Tap, do not hold" in text  # the study levels released keys
    assert "keeps turning after" not in text and "gauges at the top right" in text
    shot(page, "instructions_keyboard")
    page.keyboard.press("Enter")
    for i in range(3):
        probe.wait_screen("ready")
        page.keyboard.press("Enter")
        probe.wait_screen("feedback", timeout=15)
        if i == 0:
            stray = wait_for(page, "window.__afterStray")
            assert stray == {"screen": "feedback", "disabled": True, "hint": ""}, stray
            shot(page, "feedback_guard")
        continue_after_feedback(probe)
    probe.wait_screen("done")
    records = page.evaluate("window.__panel")
    screens = {r["screen"] for r in records}
    assert {"welcome", "press", "instructions", "ready", "countdown", "running", "feedback", "done"} <= screens
    for r in records:
        usable = not r["hidden"] and not r["disabled"]
        names_key = r["hint"].startswith("Press")  # "Press Enter or Space ...", "Press any button ..."
        assert names_key == usable, r
    guarded = [r for r in records if r["screen"] == "feedback" and r["disabled"]]
    assert guarded and all(r["hint"] == "" for r in guarded)
    print(f"{len(records)} panel changes checked; {len(guarded)} while the feedback guard held")


def test_refusals_say_why_and_what_to_do(live_server, probe, browser):
    srv, page = live_server, probe.page
    study = srv.new_study("screens-refusals", conditions=["manual"], trials_per_condition=1, trial_steps=20, countdown=0.0)

    # An unknown link.
    page.goto(f"{srv.base}/p/not-a-real-token")
    probe.wait_screen("refused", timeout=10)
    assert page.inner_text("#panel-title") == "This link does not work"
    assert "no participant has it" in page.inner_text("#panel") and "copy it again" in page.inner_text("#panel")
    shot(page, "refused_unknown_link")

    # A withdrawn participant.
    gone = srv.enroll(study["id"])
    assert srv.api.post(f"/api/participants/{gone['id']}/withdraw", json={"reason": "test"}).status_code == 200
    page.goto(gone["url"])
    probe.wait_screen("refused", timeout=10)
    assert page.inner_text("#panel-title") == "Participation ended"
    text = page.inner_text("#panel")
    assert "withdrawn this participation" in text and "contact the experimenter" in text
    assert page.get_attribute("#connection", "data-state") == "refused"
    shot(page, "refused_withdrawn")
    assert all("unknown_participant" in p or "withdrawn" in p for p in probe.problems), probe.problems
    probe.problems.clear()

    # The same link in a second tab: told so, and it continues by itself once the first closes.
    part = srv.enroll(study["id"])
    first = browser.new_context().new_page()
    first.goto(part["url"])
    first.wait_for_selector("body[data-screen=welcome]", state="attached")
    page.goto(part["url"])
    probe.wait_screen("elsewhere", timeout=10)
    text = page.inner_text("#panel")
    assert page.inner_text("#panel-title") == "Open in another tab"
    assert "already open in another tab" in text and "Close the other tab" in text
    assert "next try in" in text
    shot(page, "refused_second_tab")
    first.context.close()
    probe.wait_screen("welcome", timeout=30)

    # A participant who finished earlier and opens the link again.
    done = srv.enroll(study["id"])
    bot = threading.Thread(target=lambda: asyncio.run(play(srv.base, done["token"], seed=1, keep_states=False)))
    bot.start()
    bot.join(timeout=60)
    srv.wait_trial_status(study["id"], done["id"], 0, {"completed"})
    page.goto(done["url"])
    probe.wait_screen("done", timeout=10)
    assert page.inner_text("#panel-title") == "Already completed"
    assert "already completed all 1 trials" in page.inner_text("#panel")
    shot(page, "already_completed")


def test_other_screens(live_server, probe, browser):
    """Welcome back, reconnecting, a gamepad's instructions and calibration."""
    srv, page = live_server, probe.page
    study = srv.new_study("screens-other", conditions=["manual"], trials_per_condition=1, trial_steps=20, countdown=0.0,
                          practice_trials=1)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "keyboard")
    page.keyboard.press("Enter")
    probe.wait_screen("feedback", timeout=15)
    # The connection drops (held down here so the screen can be seen), then comes back.
    page.evaluate("() => { const t = window.hsc.transport; t.__connect = t.connect; t.connect = () => {}; t.ws.close(); }")
    probe.wait_screen("connecting")
    assert "reconnects by itself" in page.inner_text("#panel")
    shot(page, "reconnecting")
    page.evaluate("() => { const t = window.hsc.transport; t.connect = t.__connect; t.connect(); }")
    probe.wait_screen("ready", timeout=15)
    page.reload()
    probe.wait_screen("welcome")
    assert page.inner_text("#panel-title") == "Welcome back"
    assert "You have completed the practice and 0 of 1 trials" in page.inner_text("#panel")
    shot(page, "welcome_back")

    pad = browser.new_context(viewport={"width": 1280, "height": 720}).new_page()
    pad.add_init_script(path=str(ROOT / "tests" / "web" / "fakepad.js"))
    pad.add_init_script("window.__pad.mapping = ''; window.__pad.axes = [0, 0, 0, 0, 0, 0, 0, 0];")
    other = srv.enroll(study["id"])
    pad.goto(other["url"])
    pad.wait_for_selector("body[data-screen=welcome]", state="attached")
    pad.keyboard.press("Enter")
    pad.wait_for_selector("body[data-screen=press]", state="attached")
    pad.evaluate("window.__padConnect(); window.__pad.buttons[0] = true;")
    pad.wait_for_selector("body[data-screen=calibrate]", state="attached")
    pad.evaluate("window.__pad.buttons[0] = false;")
    shot(pad, "calibrate")
    for step, axes in (("center", "window.__pad.axes[0] = 0.95"), ("up", "window.__pad.axes[0] = 0"),
                       ("release", "window.__pad.axes[1] = -0.9")):
        pad.evaluate(axes)
        wait_for(pad, f"window.hsc.flow.calibration.step === '{step}'")
    pad.evaluate("window.__pad.axes[1] = 0")
    pad.wait_for_selector("body[data-screen=instructions]", state="attached")
    text = pad.inner_text("#panel")
    assert "Stick right leans the quadrotor right" in text and "push the other way briefly to stop the turning" in text
    assert "gamepad is easier" not in text  # the keyboard note is for keyboard users only
    assert "tap" not in text.lower() and "levels itself" not in text  # the keys' tips are not the stick's
    pad.wait_for_timeout(6000)  # the animation's descent
    shot(pad, "instructions_gamepad")
    pad.context.close()


def test_screenshot_list_matches_docs():
    """docs/participant.md lists every screenshot the suite takes, one line each, and no other."""
    doc = (ROOT / "docs" / "participant.md").read_text()
    listed = re.findall(r"^\| `artifacts/([a-z_]+)\.png` \|", doc, flags=re.M)
    assert len(listed) == len(set(listed)), "a screenshot is listed twice"
    assert sorted(listed) == sorted(SCREENSHOTS)

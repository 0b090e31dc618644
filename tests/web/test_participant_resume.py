"""The participant page in real Chromium: a reload or a lost connection mid-trial resumes the
trial, and what the server stored says so (split from test_participant_page.py).

The ``probe`` fixture fails a test whose page logged a console error/warning or a page error.
"""

from __future__ import annotations

import time

import pytest
from web_flow import completed_trial, continue_after_feedback, open_and_pass_press_step, run_until_feedback

pytestmark = [pytest.mark.slow, pytest.mark.browser]


def test_keyboard_trial_then_reload_mid_trial_resumes(live_server, probe):
    srv = live_server
    study = srv.new_study("web-keyboard", conditions=["manual"], trials_per_condition=2, trial_steps=45, countdown=0.3)
    part = srv.enroll(study["id"])
    page = probe.page
    open_and_pass_press_step(probe, part["url"], "keyboard")
    assert page.inner_text("#progress") == "Trial 1 of 2"
    page.keyboard.press("Enter")  # start trial 1
    probe.wait_screen("running", timeout=10)  # keys go down after the first tick: the ramp is stored
    page.keyboard.down("ArrowRight")
    page.keyboard.down("w")
    probe.wait_screen("feedback", timeout=20)
    page.keyboard.up("ArrowRight")
    page.keyboard.up("w")

    trial = completed_trial(srv, study["id"], part["id"], 0)
    ticks = srv.ticks(trial["id"])
    ux = [t["u_h"][0] for t in ticks]
    uy = [t["u_h"][1] for t in ticks]
    # Right arrow is u_x = -1 (moves the craft right), W climbs.
    assert ux[-1] == pytest.approx(-1.0) and uy[-1] == pytest.approx(1.0)
    # The ramp never reverses while held (its shape: tests/web/test_controls.py).
    assert all(b <= a + 1e-9 for a, b in zip(ux, ux[1:])), ux[:15]
    ramp = [round(v, 2) for v in ux if -1 < v < 0]
    print(f"keyboard ramp of u_x over {len(ramp)} ticks: {ramp}")
    assert "Trial 1 of 2" == page.inner_text("#progress")  # feedback still names trial 1

    # Trial 2: start it, reload mid-trial.
    continue_after_feedback(probe)
    probe.wait_screen("ready")  # the next trial's card
    page.keyboard.press("Enter")
    probe.wait_screen("running", timeout=10)
    page.wait_for_timeout(400)
    page.reload()
    probe.wait_screen("welcome")
    assert "completed 1 of 2" in page.inner_text("#panel")
    assert page.inner_text("#progress") == "Trial 2 of 2"
    deadline = time.monotonic() + 10  # the reloaded page's trial message may follow its welcome screen
    while not probe.messages("trial") and time.monotonic() < deadline:
        page.wait_for_timeout(50)
    announced = probe.messages("trial")[-1]["trial"]
    assert announced["index"] == 1
    interrupted = srv.wait_trial_status(study["id"], part["id"], 1, {"interrupted"}, timeout=5)
    assert len(srv.ticks(interrupted["id"])) > 0, "the interrupted attempt kept its ticks"

    page.keyboard.press("Enter")
    probe.wait_screen("press")
    page.keyboard.press("k")
    probe.wait_screen("instructions")
    page.keyboard.press("Enter")
    probe.wait_screen("ready")
    assert page.inner_text("#panel-title") == "Trial 2 of 2"
    page.keyboard.press("Enter")
    page.keyboard.down("ArrowLeft")
    run_until_feedback(probe)
    page.keyboard.up("ArrowLeft")
    done = completed_trial(srv, study["id"], part["id"], 1)
    assert done["attempt"] == interrupted["attempt"] + 1
    assert srv.ticks(done["id"])[-1]["u_h"][0] == pytest.approx(1.0)  # Left arrow: u_x = +1
    continue_after_feedback(probe)
    probe.wait_screen("done")
    # No error frames except the transient refusal while the reloaded page's old socket closed.
    assert [m for m in probe.messages("error") if m["code"] != "already_connected"] == []


def test_reconnect_mid_trial_resumes_and_visibility_reaches_server(live_server, probe):
    srv = live_server
    study = srv.new_study("web-reconnect", conditions=["manual"], trials_per_condition=1, trial_steps=150, countdown=0.3)
    part = srv.enroll(study["id"])
    page = probe.page
    open_and_pass_press_step(probe, part["url"], "gamepad")
    # Count what the page sends, per type, with timestamps.
    page.evaluate("""() => {
        window.__sent = [];
        const proto = WebSocket.prototype, orig = proto.send;
        proto.send = function (d) { window.__sent.push([performance.now(), JSON.parse(d).type]); return orig.call(this, d); };
    }""")
    probe.pad(axes=[0.0, -0.5, 0.0, 0.0])
    probe.press_pad_button(0)
    probe.wait_screen("running", timeout=10)
    page.wait_for_timeout(1000)
    # Input at most once per animation frame (<= 60 Hz) and steadily.
    sent = page.evaluate("window.__sent.filter((s) => s[1] === 'input').map((s) => s[0])")
    span = (sent[-1] - sent[0]) / 1000
    rate = (len(sent) - 1) / span
    assert 20 <= rate <= 61, f"input rate {rate:.1f} Hz"
    print(f"input rate while running: {rate:.1f} Hz over {span:.2f} s")

    # Focus lost, then back: the server records both (its stale rule applies meanwhile).
    page.evaluate("window.dispatchEvent(new Event('blur'))")
    page.wait_for_timeout(700)
    assert page.get_attribute("#hud", "data-stale") == "true"  # the page shows the server held zero input
    page.evaluate("window.dispatchEvent(new Event('focus'))")
    page.wait_for_timeout(300)
    assert page.get_attribute("#hud", "data-stale") == "false"
    # Tab hidden and shown again (headless Chromium never hides a tab: fake the property).
    toggle = """(h) => {
        Object.defineProperty(document, 'hidden', {configurable: true, get: () => h});
        document.dispatchEvent(new Event('visibilitychange'));
    }"""
    page.evaluate(toggle, True)
    page.wait_for_timeout(200)
    page.evaluate(toggle, False)
    page.wait_for_timeout(200)

    # Drop the connection mid-trial: the page shows it, reconnects with back-off, resumes.
    page.evaluate("window.hsc.transport.ws.close()")
    page.wait_for_selector("#connection[data-state=reconnecting]", timeout=3000, state="attached")
    page.wait_for_selector("#connection[data-state=open]", timeout=15000, state="attached")
    probe.wait_screen("ready", timeout=10)  # the pad is known: no welcome screen again
    assert page.inner_text("#panel-title") == "Trial 1 of 1"
    interrupted = srv.wait_trial_status(study["id"], part["id"], 0, {"interrupted"}, timeout=5)
    ticks = srv.ticks(interrupted["id"])
    assert any(t["stale"] for t in ticks), "ticks while the window had no focus are stale"
    assert ticks[5]["u_h"][1] > 0 and not ticks[5]["stale"]

    events = srv.app.state.runtime.store.list_events(part["id"])
    vis = [e["data"] for e in events if e["kind"] == "visibility"]
    vis = [v if isinstance(v, dict) else __import__("json").loads(v) for v in vis]
    assert [v["hidden"] for v in vis][:4] == [True, False, True, False], vis

    probe.press_pad_button(0)
    run_until_feedback(probe)
    done = completed_trial(srv, study["id"], part["id"], 0)
    assert done["attempt"] == interrupted["attempt"] + 1
    assert [m for m in probe.messages("error") if m["code"] != "already_connected"] == []

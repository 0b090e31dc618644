"""The participant page in real Chromium against the real server (issue 4 acceptance).

Every test opens a participant link served by the real app, plays through the real
WebSocket protocol, and checks what the *server stored*, never what the page believes.
The ``probe`` fixture fails a test whose page logged a console error/warning or a page error.
"""

from __future__ import annotations

import math

import pytest
from web_flow import completed_trial, continue_after_feedback, open_and_pass_press_step, run_until_feedback, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.browser]


def test_gamepad_trial_stick_right_and_up_is_stored(live_server, probe):
    srv = live_server
    study = srv.new_study("web-gamepad", conditions=["manual"], trials_per_condition=1, trial_steps=45, countdown=0.3)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "gamepad")
    page = probe.page
    assert page.inner_text("#progress") == "Trial 1 of 1"

    probe.pad(axes=[0.9, -0.9, 0.0, 0.0])  # stick right and up (up = negative axis 1)
    probe.press_pad_button(0)  # start
    run_until_feedback(probe)

    trial = completed_trial(srv, study["id"], part["id"], 0)
    ticks = srv.ticks(trial["id"])
    assert len(ticks) == trial["steps"] > 0
    assert [t["k"] for t in ticks] == list(range(len(ticks))), "stored ticks have gaps"
    ux = [t["u_h"][0] for t in ticks]
    uy = [t["u_h"][1] for t in ticks]
    # Input streams from the countdown on, so every tick carries the stick; stick right is
    # u_x < 0, the torque that moves the craft right (docs/protocol.md, Input mapping).
    assert all(v < 0 for v in ux) and all(v > 0 for v in uy), (ux[:5], uy[:5])
    # (0.9, 0.9) has radius 1.27 > 1: the radial deadzone clips it to the unit circle.
    assert ux[-1] == pytest.approx(-math.sqrt(0.5), abs=1e-6)
    assert uy[-1] == pytest.approx(math.sqrt(0.5), abs=1e-6)
    assert not any(t["stale"] for t in ticks)

    # The page saw every tick the server stored, and no protocol error.
    states = probe.messages("state")
    assert [m["k"] for m in states] == [t["k"] for t in ticks]
    assert probe.messages("error") == []
    # Pad metadata went to the server with the session.
    events = srv.app.state.runtime.store.list_events(part["id"])
    metas = [e for e in events if e["kind"] == "meta"]
    assert metas, [e["kind"] for e in events]
    meta = metas[-1]["data"]
    meta = meta if isinstance(meta, dict) else __import__("json").loads(meta)
    assert meta["gamepad"]["mapping"] == "standard" and "Fake Pad" in meta["gamepad"]["id"]
    assert "Chrome" in meta["user_agent"]

    # One-trial protocol: the feedback offers "Finish", then the thank-you screen.
    assert page.get_attribute(".big-result", "data-result") in {"landed", "hard", "beside", "crashed", "time"}
    # (The guard against a stray press at touchdown: tests/web/test_screens.py.)
    continue_after_feedback(probe)
    probe.wait_screen("done")
    assert "Thank you" in page.inner_text("#panel")
    assert page.inner_text("#progress") == "All 1 trials complete"


def test_nonstandard_pad_is_calibrated(live_server, probe):
    srv = live_server
    study = srv.new_study("web-calibration", conditions=["manual"], trials_per_condition=1, trial_steps=30, countdown=0.0)
    part = srv.enroll(study["id"])
    page = probe.page
    # Firefox-on-Linux style: mapping "" and 8 axes; here the stick is on axes 3 (x) and 4 (y, up = -1).
    page.add_init_script("window.__pad.mapping = ''; window.__pad.axes = [0, 0, 0, 0, 0, 0, 0, 0];")
    page.goto(part["url"])
    probe.wait_screen("welcome")
    page.keyboard.press("Enter")
    probe.wait_screen("press")
    page.evaluate("window.__padConnect()")
    probe.press_pad_button(1)
    probe.wait_screen("calibrate")
    assert "RIGHT" in page.inner_text("#panel")
    step = "window.hsc.flow.calibration.step"
    page.evaluate("window.__pad.axes[3] = 0.95")
    wait_for(page, f"{step} === 'center'")
    page.evaluate("window.__pad.axes[3] = 0")
    wait_for(page, f"{step} === 'up'")
    assert "UP" in page.inner_text("#panel")
    page.evaluate("window.__pad.axes[4] = -0.9")
    wait_for(page, f"{step} === 'release'")
    page.evaluate("window.__pad.axes[4] = 0")
    probe.wait_screen("instructions")
    page.evaluate("window.__pad.axes[3] = 0.8; window.__pad.axes[4] = -0.8;")
    wait_for(page, "window.hsc.input.stick[0] > 0.5")
    stick = page.evaluate("window.hsc.input.stick")
    assert stick[0] > 0.5 and stick[1] > 0.5, stick  # right and up
    # The calibration is remembered for this pad id.
    saved = page.evaluate("JSON.parse(localStorage.getItem('hsc.calibration.v1'))")
    assert list(saved.values()) == [{"xAxis": 3, "xSign": 1, "yAxis": 4, "ySign": -1}]


def test_unknown_message_type_is_reported_and_expert_wording(live_server, probe):
    srv = live_server
    study = srv.new_study("web-expert", conditions=["manual"], trials_per_condition=1, trial_steps=30, countdown=0.0)
    part = srv.enroll(study["id"], role="expert")
    page = probe.page
    page.goto(part["url"])
    probe.wait_screen("welcome")
    assert "Expert demonstration" in page.inner_text("#panel")
    assert "without assistance" in page.inner_text("#panel")
    assert page.get_attribute("link[rel=icon]", "href") == "/static/favicon.svg"
    # An expert's trial runs unassisted: no authority indicator.
    page.keyboard.press("Enter")
    probe.wait_screen("press")
    page.keyboard.press("k")
    probe.wait_screen("instructions")
    page.keyboard.press("Enter")
    probe.wait_screen("ready")
    assert "Expert demonstration" in page.inner_text("#panel")
    assert probe.messages("trial")[-1]["trial"]["condition"] == "manual"
    page.keyboard.press("Enter")
    page.keyboard.down("ArrowUp")
    run_until_feedback(probe)
    page.keyboard.up("ArrowUp")
    assert {m["theta"] for m in probe.messages("state")} == {1.0}
    assert page.locator("#authority").is_hidden()
    assert srv.api.get("/static/favicon.svg").status_code == 200

    thrown = page.evaluate("""async () => {
        const t = await import('/static/transport.js');
        try { t.dispatch({hello() {}}, JSON.stringify({type: 'bogus'})); return null; }
        catch (e) { return e.name + ': ' + e.message; }
    }""")
    assert thrown.startswith('ProtocolError: server sent unknown message type "bogus"')
    # Through the live socket handler: shown in the status area (and logged as an error).
    page.evaluate("window.hsc.transport.ws.onmessage({data: JSON.stringify({type: 'bogus'})})")
    assert 'unknown message type "bogus"' in page.inner_text("#status")
    logged = [p for p in probe.problems if "bogus" in p]
    assert logged and all(p.startswith("console.error") for p in logged)
    probe.problems[:] = [p for p in probe.problems if "bogus" not in p]


def test_page_modules_deadzone_interpolation_backoff(live_server, probe):
    srv = live_server
    study = srv.new_study("web-modules", conditions=["manual"], trials_per_condition=1, trial_steps=30, countdown=0.0)
    part = srv.enroll(study["id"])
    page = probe.page
    page.goto(part["url"])
    probe.wait_screen("welcome")
    r = page.evaluate("""async () => {
        const inp = await import('/static/input.js');
        const ren = await import('/static/renderer.js');
        const tr = await import('/static/transport.js');
        const c = document.createElement('canvas');
        c.style.width = '100px'; c.style.height = '75px'; document.body.append(c);
        const R = new ren.Renderer(c);
        R.setTrial({x0: [0, 600, 0, 0, 0, 0], dt: 0.033});
        R.pushState({x: [0, 600, 0, 0, 0, 0], u: [0, 0]}, 1000);
        R.pushState({x: [10, 590, 0, 0, 0.2, 0], u: [0, 0]}, 1033);
        const mid = R.stateAt(1049.5), late = R.stateAt(5000);
        R.draw(1000); R.draw(61000);  // a minute in a hidden tab: frame dt clamped
        c.remove();
        return {
            dzInside: inp.radialDeadzone(0.05, 0.05, 0.12),
            dzEdge: inp.radialDeadzone(1, 0, 0.12),
            dzHalf: inp.radialDeadzone(0.56, 0, 0.12),
            dzCorner: inp.radialDeadzone(1, 1, 0.12).map((v) => Math.hypot(...inp.radialDeadzone(1, 1, 0.12))),
            mid, late, rotor: R.rotor,
            backoff: [0, 1, 2, 3, 4, 8].map((n) => tr.backoffMs(n, () => 0.5)),
            url: tr.participantSocketUrl({pathname: '/p/abc', protocol: 'https:', host: 'h.example'}),
        };
    }""")
    assert r["dzInside"] == [0, 0]
    assert r["dzEdge"] == [1, 0]
    assert r["dzHalf"][0] == pytest.approx(0.5)
    assert r["dzCorner"][0] == pytest.approx(1.0)
    assert r["mid"] == pytest.approx([5, 595, 0, 0, 0.1, 0])
    assert r["late"] == pytest.approx([10, 590, 0, 0, 0.2, 0])
    assert r["rotor"] < 5, "frame dt must be clamped after a long pause"
    assert r["backoff"] == [500, 1000, 2000, 4000, 8000, 8000]
    assert r["url"] == {"token": "abc", "url": "wss://h.example/ws/participant/abc"}


def test_unknown_token_is_refused_with_the_servers_reason(live_server, probe):
    page = probe.page
    page.goto(f"{live_server.base}/p/not-a-real-token")
    probe.wait_screen("refused", timeout=10)
    assert page.inner_text("#panel-title") == "This link does not work"
    assert "no participant has it" in page.inner_text("#panel")
    assert "contact the experimenter" in page.inner_text("#panel")
    assert page.get_attribute("#connection", "data-state") == "refused"
    page.wait_for_timeout(1500)
    assert page.evaluate("window.hsc.transport.ws") is None, "no reconnect after a refusal"
    # The page reported the server's error as a warning, nothing else.
    assert probe.problems and all("unknown_participant" in p for p in probe.problems), probe.problems
    probe.problems.clear()


def test_keyboard_pilot_can_land(live_server, probe):
    """The keyboard ramp is controllable: a crude pilot pressing arrow keys lands on the pad.

    The pilot lives in the page (real KeyboardEvents into the page's input manager, so the
    ramp, the mapping, the per-frame send and the server's 30 Hz loop are all in the path):
    each frame it holds the arrow keys that give the sign of u = clip(K x) where |u| exceeds
    0.3, with K the expert LQR gain and x the newest state message: Left for u_x > 0.3 (the
    page sends u_x = -stick x), Up for u_y > 0.3. Fixed study seed: fixed x0.
    """
    import numpy as np

    from core.expert import ExpertModel
    from core.plant import PlanarQuadrotor

    K = ExpertModel.default(PlanarQuadrotor()).K
    srv = live_server
    seed = 7  # seeds 1-7 all landed in 154-161 steps when this test was written
    study_seeded = srv.api.post("/api/studies", json={"name": f"web-keyboard-pilot-{seed}", "seed": seed,
                                                      "overrides": {"conditions": ["manual"], "trials_per_condition": 1,
                                                                   "trial_steps": 300, "countdown": 0.0,
                                                                   "practice_trials": 0}}).json()
    part = srv.enroll(study_seeded["id"])
    page = probe.page
    open_and_pass_press_step(probe, part["url"], "keyboard")
    page.evaluate("""(K) => {
        const keys = [['ArrowRight', 'ArrowLeft'], ['ArrowDown', 'ArrowUp']];  // [key for u < -0.3, for u > 0.3]
        const held = new Set();
        const set = (code, on) => {
            if (on === held.has(code)) return;
            on ? held.add(code) : held.delete(code);
            window.dispatchEvent(new KeyboardEvent(on ? 'keydown' : 'keyup', {code, key: code}));
        };
        const step = () => {
            const s = window.hsc.flow.lastState;
            if (s && document.body.dataset.screen === 'running') {
                for (let i = 0; i < 2; i++) {
                    const u = Math.max(-1, Math.min(1, K[i].reduce((a, k, j) => a + k * s.x[j], 0)));
                    set(keys[i][0], u < -0.3);
                    set(keys[i][1], u > 0.3);
                }
            } else {
                for (const c of [...held]) set(c, false);
            }
            requestAnimationFrame(step);
        };
        requestAnimationFrame(step);
    }""", np.asarray(K).tolist())
    page.keyboard.press("Enter")
    run_until_feedback(probe, timeout=15)
    trial = completed_trial(srv, study_seeded["id"], part["id"], 0)
    print(f"keyboard pilot: landed={trial['landed']} crashed={trial['crashed']} steps={trial['steps']} "
          f"j_ratio={trial['j_ratio']} x0={[round(v) for v in trial['x0'][:2]]}")
    assert trial["landed"], trial["metrics"]
    assert page.get_attribute(".big-result", "data-result") == "landed"

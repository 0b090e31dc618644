"""Issue 13, acceptance 4: after a touchdown the canvas keeps the final frame during the
feedback, and the feedback names the outcome in plain words with the speed in m/s.

An in-page autopilot flies the fake pad into each kind of touchdown (soft, a little hard,
beside the pad, too fast, too tilted). The references are the server's: the stored last tick
(where the craft touched down) and the stored metrics (speed, landing error). The canvas is
checked by its pixels: the quadrotor's body colour at the stored touchdown position, and not
at the next trial's start, until the next trial's card is shown.
"""

from __future__ import annotations

import math

import pytest
from web_flow import (completed_trial, expert_gain, module_page, open_and_pass_press_step, policy, shot,
                      start_autopilot, wait_for)

from core.plant import PlantParams

pytestmark = [pytest.mark.slow, pytest.mark.browser]

P = PlantParams()
PX_PER_M = P.g / 9.81
BODY = (232, 86, 63)  # the renderer's body colour #e8563f
K = expert_gain()
# kind -> the autopilot's policy (web_flow.AUTOPILOT_JS)
FLIGHTS = {
    "landed": {"kind": "lqr", "K": K},
    "hard": {"kind": "lqr", "K": K, "target": [0, 0, 0, -40, 0, 0]},  # descends at ~1.6 m/s to the end
    "beside": {"kind": "lqr", "K": K, "target": [250, 0, 0, 0, 0, 0]},
    "crashed-fast": {"kind": "stick", "stick": [0.0, -1.0]},
    "crashed-tilted": {"kind": "lean", "K": K, "target": [0, 0, 0, -40, 0, 0], "below": 120, "angle": 0.4},
}

# Canvas pixel of a world point (px, y up) as the renderer maps it, and its colour.
# (Copied into a 1-pixel canvas made for reading, so the page's own canvas is never read back.)
PIXEL_JS = """([wx, wy]) => {
    const c = document.getElementById('scene');
    const s = Math.min(c.width / 1024, c.height / 768);
    const ox = (c.width - 1024 * s) / 2, oy = (c.height - 768 * s) / 2;
    const px = Math.round(ox + (512 + wx) * s), py = Math.round(oy + (768 - wy) * s);
    const one = document.createElement('canvas');
    one.width = one.height = 1;
    const ctx = one.getContext('2d', {willReadFrequently: true});
    ctx.drawImage(c, px, py, 1, 1, 0, 0, 1, 1);
    return Array.from(ctx.getImageData(0, 0, 1, 1).data.slice(0, 3));
}"""


def body_centre(x: float, y: float, psi: float) -> tuple[float, float]:
    """The middle of the drawn body: 17 px above the skids' line, which is 14 px above y."""
    return x - 17 * math.sin(psi), y + 14 + 17 * math.cos(psi)


def is_body(rgb) -> bool:
    return all(abs(a - b) <= 12 for a, b in zip(rgb, BODY))


def test_touchdown_stays_on_screen_and_feedback_says_what_happened(live_server, probe):
    srv, page = live_server, probe.page
    study = srv.new_study("feedback", conditions=["manual"], trials_per_condition=len(FLIGHTS), trial_steps=300, countdown=0.3)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "gamepad")
    start_autopilot(page)
    seen = []
    for i, (kind, flight) in enumerate(FLIGHTS.items()):
        policy(page, **flight)
        probe.press_pad_button(0)
        probe.wait_screen("running", timeout=10)
        probe.wait_screen("feedback", timeout=20)
        policy(page, kind="stick", stick=[0.0, 0.0])
        trial = completed_trial(srv, study["id"], part["id"], i)
        m = trial["metrics"]
        last = srv.ticks(trial["id"])[-1]["x_next"]
        assert m["touched_down"] and last[1] == 0.0, (kind, m)
        # The next trial is announced during the feedback, but the canvas keeps this one.
        if i < len(FLIGHTS) - 1:
            wait_for(page, "(id) => window.hsc.flow.trial && window.hsc.flow.trial.id !== id", arg=trial["id"])
        page.wait_for_timeout(150)  # a few frames after the last state (interpolation settles)
        drawn = page.evaluate("() => ({id: window.hsc.renderer.trialId, x: window.hsc.renderer.stateAt(performance.now())})")
        assert drawn["id"] == trial["id"]
        assert drawn["x"] == pytest.approx(last, abs=1e-9)
        rgb = page.evaluate(PIXEL_JS, list(body_centre(last[0], last[1], last[4])))
        assert is_body(rgb), (kind, rgb)
        upcoming = probe.messages("trial")[-1]["trial"] if i < len(FLIGHTS) - 1 else None
        if upcoming:
            x0 = upcoming["x0"]
            assert not is_body(page.evaluate(PIXEL_JS, list(body_centre(x0[0], x0[1], 0.0))))

        # The words: the outcome, and the speed in m/s from the stored metric.
        result = page.get_attribute(".big-result", "data-result")
        text = page.inner_text("#panel")
        speed = f"{m['touchdown_speed'] / PX_PER_M:.1f} m/s"
        assert speed in text, (kind, speed, text)
        want = {"landed": ("landed", "Landed softly on the pad"),
                "hard": ("hard", "Landed on the pad, a little hard"),
                "beside": ("beside", f"Touched down {(m['landing_error'] - P.pad_half_width) / PX_PER_M:.1f} m "
                                     f"to the {'right' if last[0] > 0 else 'left'} of the pad"),
                "crashed-fast": ("crashed", f"Crashed: too fast ({speed})"),
                "crashed-tilted": ("crashed", f"Crashed: too tilted ({round(math.degrees(abs(last[4])))}°)")}[kind]
        assert result == want[0] and want[1] in text, (kind, text)
        assert (m["landed"], m["crashed"]) == {"landed": (True, False), "hard": (True, False),
                                               "beside": (False, False)}.get(kind, (False, True))
        assert "J ratio" not in text and "J_ratio" not in text  # no jargon
        seen.append((kind, page.inner_text(".big-result")))

        # Continue: the next trial's card, and only now its x0 on the canvas.
        page.wait_for_selector("#panel-action:not([disabled])", state="visible", timeout=5000)
        shot(page, f"feedback_{kind.replace('-', '_')}")
        page.keyboard.press("Enter")
        if upcoming is None:
            probe.wait_screen("done")
            break
        probe.wait_screen("ready")
        page.wait_for_timeout(100)
        now = page.evaluate("() => ({id: window.hsc.renderer.trialId, x: window.hsc.renderer.stateAt(performance.now())})")
        assert now["id"] == upcoming["id"] and now["x"] == pytest.approx(upcoming["x0"])
        assert is_body(page.evaluate(PIXEL_JS, list(body_centre(upcoming["x0"][0], upcoming["x0"][1], 0.0))))
    print("feedback headlines:", seen)


def test_feedback_words_for_every_outcome(live_server, probe):
    """web/feedback.js on the plant's thresholds: each outcome's words, units and numbers
    (including the tilt shown for a crash, and the time limit)."""
    page = probe.page
    module_page(probe, live_server)
    task = {"px_per_m": PX_PER_M, "pad_half_width": P.pad_half_width, "soft_landing_speed": P.soft_landing_speed,
            "max_landing_speed": P.max_landing_speed, "max_landing_tilt": P.max_landing_tilt, "trial_seconds": 9.9}
    cases = [
        ({"landed": True, "crashed": False, "touched_down": True, "touchdown_speed": 40}, {},
         "landed", "Landed softly on the pad", "0.8 m/s"),
        ({"landed": True, "crashed": False, "touched_down": True, "touchdown_speed": 80}, {},
         "hard", "Landed on the pad, a little hard", "1.6 m/s"),
        ({"landed": False, "crashed": False, "touched_down": True, "touchdown_speed": 30, "landing_error": 124}, {"x": -124},
         "beside", "Touched down 1.2 m to the left of the pad", "0.6 m/s"),
        ({"landed": False, "crashed": True, "touched_down": True, "touchdown_speed": 115}, {"tilt": 0.1},
         "crashed", "Crashed: too fast (2.3 m/s)", "slower than 2 m/s"),
        ({"landed": False, "crashed": True, "touched_down": True, "touchdown_speed": 20}, {"tilt": 0.5},
         "crashed", "Crashed: too tilted (29°)", "within 17° of level"),
        ({"landed": False, "crashed": True, "touched_down": True, "touchdown_speed": 120}, {"tilt": 0.5},
         "crashed", "Crashed: too fast (2.4 m/s) and too tilted (29°)", "slower than 2 m/s"),
        ({"landed": False, "crashed": False, "touched_down": False}, {"height": 310},
         "time", "Time is up", "after 9.9 s. It was still 6.2 m above the ground"),
    ]
    got = page.evaluate("""async ([task, cases]) => {
        const f = await import('/static/feedback.js');
        return cases.map(([end, last]) => f.outcome(end, task, last));
    }""", [task, [[c[0], c[1]] for c in cases]])
    for (end, last, kind, headline, detail), o in zip(cases, got):
        assert (o["kind"], o["headline"]) == (kind, headline)
        assert detail in o["headline"] + " " + o["detail"], o
    score = page.evaluate("async () => (await import('/static/feedback.js')).scoreLine({j_ratio: 1.34})")
    assert score["text"] == "Score: cost 1.3× the expert's" and "lower is better" in score["explain"]

"""Issue 22, acceptance 5: the HUD's descent and tilt gauges against the plant's limits, and a wall
contact named on screen and in the feedback - in Chromium, against the real server.

Right and Down held from the trial's first state: from rest the tilt is b t^2 / 2 (0.3 rad after
0.35 s), the descent a_y t (2 m/s after 0.5 s), x reaches a wall within 2 s and the ground
comes after that. After every state message the page's HUD is recorded; the reference for each
record is the state itself and the limits of the server's plant (core.plant.PlantParams), never
the page's own numbers.
"""

from __future__ import annotations

import math

import pytest
from web_flow import open_and_pass_press_step, shot, wait_for

from core.plant import PlantParams

pytestmark = [pytest.mark.slow, pytest.mark.browser]

P = PlantParams()
RED = "rgb(255, 107, 94)"  # --bad in web/style.css

RECORD_HUD_JS = """() => {
    window.__hud = [];
    const flow = window.hsc.flow, orig = flow.onState.bind(flow);
    const g = (id) => { const n = document.getElementById(id);
        return {hidden: n.hidden, level: n.dataset.level, value: n.querySelector('.gauge-value').textContent,
                fill: getComputedStyle(n.querySelector('.gauge-fill')).backgroundColor,
                width: parseFloat(n.querySelector('.gauge-fill').style.width),
                mark: parseFloat(n.querySelector('.gauge-mark').style.left)}; };
    flow.onState = (m) => {
        orig(m);
        const wall = document.getElementById('hud-wall');
        window.__hud.push({k: m.k, x: m.x, tilt: g('gauge-tilt'), speed: g('gauge-speed'),
                           wall: wall.hidden ? null : wall.textContent});
    };
}"""


def test_holding_right_and_down_turns_the_gauges_red_and_names_the_wall(live_server, probe):
    srv, page = live_server, probe.page
    study = srv.new_study("hud-gauges", conditions=["manual"], trials_per_condition=1, trial_steps=150, countdown=0.3,
                          keyboard_levelling=False)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "keyboard")
    page.evaluate(RECORD_HUD_JS)
    page.keyboard.down("ArrowRight")
    page.keyboard.down("ArrowDown")
    page.keyboard.press("Enter")
    wait_for(page, "window.__hud.some((r) => r.tilt.level === 'over')", timeout=10)
    shot(page, "running_gauges_red")
    wait_for(page, "window.__hud.some((r) => r.wall)", timeout=10)
    shot(page, "running_wall")
    probe.wait_screen("feedback", timeout=15)
    page.keyboard.up("ArrowRight")
    page.keyboard.up("ArrowDown")
    records = page.evaluate("window.__hud")
    assert len(records) > 30
    soft_tilt = 2 / 3 * P.max_landing_tilt
    for r in records:
        tilt, descent = abs(r["x"][4]), max(0.0, -r["x"][3])
        want_tilt = "over" if tilt > P.max_landing_tilt else "warn" if tilt > soft_tilt else "ok"
        want_speed = ("over" if descent > P.max_landing_speed else "warn" if descent > P.soft_landing_speed
                      else "ok")
        assert (r["tilt"]["level"], r["speed"]["level"]) == (want_tilt, want_speed), r
        assert r["tilt"]["value"] == ("> 180°" if tilt > math.pi else f"{round(math.degrees(tilt))}°"), r
        assert r["speed"]["value"] == f"{descent / 50:.1f} m/s", r  # 50 px/m: g = 9.81 m/s^2
        # The bar spans 1.5 times the limit; the limit is the mark at two thirds.
        assert r["tilt"]["width"] == pytest.approx(min(100.0, 100 * tilt / (1.5 * P.max_landing_tilt)), abs=0.06)
        assert r["tilt"]["mark"] == pytest.approx(66.7, abs=0.05)
        assert (r["tilt"]["fill"] == RED) == (want_tilt == "over")
        assert (r["speed"]["fill"] == RED) == (want_speed == "over")
        at_wall = abs(r["x"][0]) >= P.x_bounds[1] - 0.5
        assert (r["wall"] == "At the right wall") == at_wall, r
        assert r["wall"] is None or at_wall
    levels = [r["tilt"]["level"] for r in records]
    assert levels[0] == "ok" and "warn" in levels and levels[-1] == "over"  # premise: it crossed the limit
    assert levels.index("over") > levels.index("warn")
    assert any(r["speed"]["level"] == "over" for r in records) and any(r["wall"] for r in records)
    # The feedback names the wall with the outcome (a crash: too fast and tilted, at the wall).
    text = page.inner_text("#panel")
    assert "Crashed" in text and "It touched the right wall on the way" in text, text
    assert page.get_attribute(".result-wall", "data-wall") == "right"
    shot(page, "feedback_wall")
    assert page.is_hidden("#hud")  # between trials the HUD is gone

"""Issue 13, acceptance 1: push right, go right - with a gamepad and with the keyboard.

Each trial is manual, from rest, with the direction held from the countdown on; what moved is
read from the ticks the server stored, and the plant's physics is the reference (from rest,
u_x = -1 held gives x(t) - x0 = g b t^4 / 24 until a wall). With ``invert_x = true`` in the
protocol the raw torque mapping comes back: right moves left. The page's keyboard ramp and
mapping equal core.pilots' reproduction of them (the naive pilot's measurements rest on it).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from web_flow import completed_trial, module_page, open_and_pass_press_step, run_until_feedback

from core.pilots import KeyRamp, stick_to_u
from core.plant import PlanarQuadrotor

pytestmark = [pytest.mark.slow, pytest.mark.browser]

STEPS = 45  # 1.5 s of ticks
PLANT = PlanarQuadrotor()
# (device, direction): the fake pad's stick x or the arrow key
CASES = [("gamepad", 1), ("gamepad", -1), ("keyboard", 1), ("keyboard", -1)]


def fly(probe, device: str, direction: int) -> None:
    """Hold the direction from the trial card on (input streams from the countdown)."""
    page = probe.page
    if device == "gamepad":
        page.evaluate("(d) => { window.__pad.axes[0] = d; }", float(direction))
        probe.press_pad_button(0)  # start
    else:
        key = "ArrowRight" if direction > 0 else "ArrowLeft"
        page.keyboard.down(key)
        page.keyboard.press("Enter")
    run_until_feedback(probe)
    if device == "gamepad":
        page.evaluate("window.__pad.axes[0] = 0")
    else:
        page.keyboard.up(key)


@pytest.mark.parametrize("invert_x", [False, True], ids=["default", "invert_x"])
def test_right_moves_right_left_moves_left(live_server, probe, invert_x):
    srv, page = live_server, probe.page
    study = srv.new_study(f"controls-{invert_x}", conditions=["manual"], trials_per_block=len(CASES),
                          T=STEPS, countdown=0.3, invert_x=invert_x)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "gamepad")  # the pad is known; keys work too
    moves = []
    for i, (device, direction) in enumerate(CASES):
        fly(probe, device, direction)
        ticks = srv.ticks(completed_trial(srv, study["id"], part["id"], i)["id"])
        assert len(ticks) == STEPS
        x0 = ticks[0]["x"][0]
        dx = ticks[-1]["x_next"][0] - x0  # after 1.5 s
        # The stored input is the mapped one: stick right = u_x -1, unless inverted.
        expected_ux = -direction if not invert_x else direction
        assert np.sign(ticks[-1]["u_h"][0]) == expected_ux, (device, direction, ticks[-1]["u_h"])
        # Reference: the craft moves the way the physics of the stored input says ...
        toward = -expected_ux  # u_x < 0 accelerates right; |x0| <= 412 leaves 100 px to a wall
        assert toward * dx >= 50, (device, direction, x0, dx)
        # ... and that is the way the participant pushed, unless the study inverts x.
        assert np.sign(dx) == (direction if not invert_x else -direction)
        moves.append((device, direction, round(dx, 1)))
        page.wait_for_selector("#panel-action:not([disabled])", state="visible", timeout=5000)
        page.keyboard.press("Enter")  # to the next card (or done)
        probe.wait_screen("done" if i == len(CASES) - 1 else "ready")
    print(f"invert_x={invert_x}: (device, pushed, dx px in 1.5 s) {moves}")

    # The mapping went to the server with the session's meta, and the server stored it.
    metas = [json.loads(e["data"]) if isinstance(e["data"], str) else e["data"]
             for e in srv.app.state.runtime.store.list_events(part["id"]) if e["kind"] == "meta"]
    assert metas and all(m["controls"]["invert_x"] is invert_x for m in metas)
    assert metas[-1]["controls"]["u_x"] == ("+stick_x" if invert_x else "-stick_x")


def test_free_fall_of_the_torque_matches_the_plant_from_rest(live_server, probe):
    """Stick right held from the first tick: the stored x is g b t^4 / 24 to rounding (the
    plant's closed form), so the page sends exactly u_x = -1 and nothing else."""
    srv = live_server
    study = srv.new_study("controls-physics", conditions=["manual"], trials_per_block=1, T=20, countdown=0.3)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "gamepad")
    fly(probe, "gamepad", 1)
    ticks = srv.ticks(completed_trial(srv, study["id"], part["id"], 0)["id"])
    assert all(t["u_h"] == [-1.0, 0.0] for t in ticks), [t["u_h"] for t in ticks[:3]]
    g, b = PLANT.params.g, PLANT.params.b_psi
    x = np.array([t["x_next"][0] for t in ticks]) - ticks[0]["x"][0]
    t = (np.arange(len(ticks)) + 1) * PLANT.dt
    np.testing.assert_allclose(x, g * b * t**4 / 24, rtol=1e-9, atol=1e-6)


def test_page_ramp_and_mapping_equal_the_pilots_reproduction(live_server, probe):
    """web/input.js's InputManager fed key events at frame times, then web/controls.js, against
    core.pilots.KeyRamp + stick_to_u on the same timeline (the naive pilot's keyboard)."""
    page = probe.page
    module_page(probe, live_server)
    frame = 1000 / 60
    # (frame index, key, down): right held 2 frames, released, left held 9, right while left held, ...
    events = [(3, "ArrowRight", True), (5, "ArrowRight", False), (8, "ArrowLeft", True), (12, "ArrowUp", True),
              (14, "ArrowRight", True), (17, "ArrowLeft", False), (20, "ArrowRight", False), (21, "ArrowUp", False),
              (22, "ArrowDown", True), (30, "ArrowDown", False)]
    n = 36
    page_out = page.evaluate("""async ([events, n, frame]) => {
        const inp = await import('/static/input.js');
        const ctl = await import('/static/controls.js');
        const win = new EventTarget();
        win.navigator = {};
        const im = new inp.InputManager(win);
        const maps = [ctl.inputMapping(), ctl.inputMapping({invertX: true})];
        const out = [];
        for (let f = 0; f < n; f++) {
            for (const [at, code, down] of events) {
                if (at === f) win.dispatchEvent(new KeyboardEvent(down ? 'keydown' : 'keyup', {code}));
            }
            const p = im.poll(1000 + f * frame);
            out.push([p.stick, maps[0].toInput(p.stick), maps[1].toInput(p.stick)]);
        }
        return out;
    }""", [events, n, frame])
    ramp = KeyRamp()
    held: set[str] = set()
    axis = {"ArrowRight": (0, 1), "ArrowLeft": (0, -1), "ArrowUp": (1, 1), "ArrowDown": (1, -1)}
    for f in range(n):
        for at, code, down in events:
            if at == f:
                (held.add if down else held.discard)(code)
        target = np.zeros(2)
        for code in held:
            target[axis[code][0]] += axis[code][1]
        stick = ramp.frame(np.clip(target, -1, 1), 0.0 if f == 0 else frame / 1000)
        page_stick, page_u, page_u_inv = page_out[f]
        np.testing.assert_allclose(page_stick, stick, atol=1e-12, err_msg=f"frame {f}")
        np.testing.assert_allclose(page_u, stick_to_u(stick), atol=1e-12)
        np.testing.assert_allclose(page_u_inv, stick_to_u(stick, invert_x=True), atol=1e-12)
    partial = [round(v[0][0], 3) for v in page_out if 0 < abs(v[0][0]) < 1]
    assert partial, "the ramp passes through partial values"
    print(f"page ramp, partial stick x values at 60 Hz: {partial}")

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

from core.keyboard import Keyboard, KeyRamp, releases, stick_to_u
from core.plant import PlanarQuadrotor
from tests.support import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.browser]

STEPS = 45  # 1.5 s of ticks
PLANT = PlanarQuadrotor()
KEYBOARD_TABLE = json.loads((ROOT / "web" / "keyboard.json").read_text())
KEYBOARD = Keyboard.from_dict(KEYBOARD_TABLE)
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
    study = srv.new_study(f"controls-{invert_x}", conditions=["manual"], trials_per_condition=len(CASES),
                          trial_steps=STEPS, countdown=0.3, invert_x=invert_x)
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
    study = srv.new_study("controls-physics", conditions=["manual"], trials_per_condition=1, trial_steps=20, countdown=0.3)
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
    core.keyboard's KeyRamp + stick_to_u + releases on the same timeline (the simulated pilots'
    keyboard), both from web/keyboard.json; and a ramp with a jump and a cap, the same way."""
    page = probe.page
    module_page(probe, live_server)
    frame = 1000 / 60
    # (frame index, key, down): right held 2 frames, released, left held 9, right while left held, ...
    events = [(3, "ArrowRight", True), (5, "ArrowRight", False), (8, "ArrowLeft", True), (12, "ArrowUp", True),
              (14, "ArrowRight", True), (17, "ArrowLeft", False), (20, "ArrowRight", False), (21, "ArrowUp", False),
              (22, "ArrowDown", True), (30, "ArrowDown", False), (33, "KeyD", True), (50, "KeyD", False),
              (54, "ArrowLeft", True), (54, "ArrowLeft", False)]  # a tap between two frames: held for one
    n = 60
    assert any(a == b and c == d and e != f for (a, c, e), (b, d, f) in zip(events, events[1:]))  # the quick tap
    other = {**KEYBOARD_TABLE, "ramp": {"x": {"start": 0.3, "rise_s": 0.4, "cap": 0.8, "fall_s": 0.1},
                                        "y": {"start": 0.0, "rise_s": 0.0, "cap": 1.0, "fall_s": 0.0}}}
    for table in (KEYBOARD_TABLE, other):
        page_out = page.evaluate("""async ([events, n, frame, table]) => {
            const inp = await import('/static/input.js');
            const ctl = await import('/static/controls.js');
            const win = new EventTarget();
            win.navigator = {};
            const im = new inp.InputManager(win, {keyboard: table});
            const maps = [ctl.inputMapping({levelling: true}), ctl.inputMapping({invertX: true})];
            const out = [];
            for (let f = 0; f < n; f++) {
                for (const [at, code, down] of events) {
                    if (at === f) win.dispatchEvent(new KeyboardEvent(down ? 'keydown' : 'keyup', {code}));
                }
                const p = im.poll(1000 + f * frame);
                out.push([p.stick, maps[0].toInput(p.stick), maps[1].toInput(p.stick),
                          Boolean(maps[0].levelField(p, 'keyboard').level), Boolean(maps[1].levelField(p, 'keyboard').level)]);
            }
            return out;
        }""", [events, n, frame, table])
        keyboard = Keyboard.from_dict(table)
        ramp = KeyRamp(keyboard)
        held: set[str] = set()
        for f in range(n):
            tapped = set()
            for at, code, down in events:
                if at == f:
                    (held.add if down else held.discard)(code)
                    if down:
                        tapped.add(code)
            target = np.zeros(2)
            for code in held | tapped:
                axis, sign = keyboard.keys[code]
                target[axis] += sign
            stick = ramp.frame(np.clip(target, -1, 1), 0.0 if f == 0 else frame / 1000)
            page_stick, page_u, page_u_inv, page_level, page_level_off = page_out[f]
            np.testing.assert_allclose(page_stick, stick, atol=1e-12, err_msg=f"frame {f}")
            np.testing.assert_allclose(page_u, stick_to_u(stick), atol=1e-12)
            np.testing.assert_allclose(page_u_inv, stick_to_u(stick, invert_x=True), atol=1e-12)
            assert page_level == releases(stick, keyboard), f"frame {f}"
            assert page_level_off is False  # a study without levelling never flags it
        pad = page.evaluate("""async () => (await import('/static/controls.js')).inputMapping({levelling: true})
            .levelField({source: 'gamepad', stick: [0, 0]}, 'keyboard')""")
        assert pad == {}, "a pad at rest is never levelled"
        partial = [round(v[0][0], 3) for v in page_out if 0 < abs(v[0][0]) < 1]
        assert partial, "the ramp passes through partial values"
        print(f"page ramp {table['ramp']['x']}, partial stick x values at 60 Hz: {partial}")


def fly_a_right_tap(probe, hold_ms: int = 300) -> None:
    """Start the trial on the card, hold the Right arrow for ``hold_ms`` once it runs, let go."""
    page = probe.page
    page.keyboard.press("Enter")
    probe.wait_screen("running", timeout=10)
    page.keyboard.down("ArrowRight")
    page.wait_for_timeout(hold_ms)
    page.keyboard.up("ArrowRight")
    probe.wait_screen("feedback", timeout=20)


@pytest.mark.parametrize("levelling", [True, False], ids=["levelled", "keyboard_levelling-false"])
def test_a_released_keyboard_is_levelled_by_the_server_and_stored_as_such(live_server, probe, levelling):
    """Right held 0.3 s, then released: while held the stored u_h_x is the ramp's (-1 at full, not
    levelled); released, every tick is `levelled = 1` with u_h_x = clip(-(kp psi + kd psidot)) of the
    stored x (web/keyboard.json's gains) and the craft is level and still 3 s later. With keyboard_levelling = false
    no tick is levelled and the craft keeps turning at the release rate."""
    srv, page = live_server, probe.page
    study = srv.new_study(f"levelled-{levelling}", conditions=["manual"], trials_per_condition=1, trial_steps=120, countdown=0.3,
                          keyboard_levelling=levelling)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "keyboard")
    assert probe.messages("hello")[-1]["task"]["keyboard_levelling"] is levelling
    fly_a_right_tap(probe)
    ticks = srv.ticks(completed_trial(srv, study["id"], part["id"], 0)["id"])
    held = [i for i, t in enumerate(ticks) if t["u_h"][0] < -0.5]
    assert held, "the held key reached the server"
    after = ticks[held[-1] + 4:]  # the ramp has fallen (25 ms) and the release has arrived
    assert len(after) > 20 and all(ticks[i]["levelled"] == 0 for i in held)
    lev = KEYBOARD.levelling
    if levelling:
        assert all(t["levelled"] == 1 for t in after), [t["levelled"] for t in after]
        for t in after:
            want = float(np.clip(-(lev.kp * t["x"][4] + lev.kd * t["x"][5]), -lev.limit, lev.limit))
            assert t["u_h"][0] == pytest.approx(want, abs=1e-12)
        tilt = [abs(t["x"][4]) for t in after]
        print(f"levelled: turning {after[0]['x'][5]:.2f} -> {after[-1]['x'][5]:.2f} rad/s, tilt at most "
              f"{max(tilt):.2f} rad, at the end {tilt[-1]:.3f} rad")
        # Premise: the tap left it tilted and turning; ~3 s of levelling later it is level and still
        # (the closed loop psi'' = -b (kp psi + kd psidot) settles in ~1.5 s from any tap of <= 0.5 s).
        assert abs(after[0]["x"][5]) > 0.3 and max(tilt) > 0.1 and len(after) > 90
        assert tilt[-1] < 0.03 and abs(after[-1]["x"][5]) < 0.05
    else:
        assert all(t["levelled"] == 0 and t["u_h"][0] == 0 for t in after)
        assert after[-1]["x"][5] == pytest.approx(after[0]["x"][5], rel=1e-9)  # turning on, undamped
    metas = [json.loads(e["data"]) if isinstance(e["data"], str) else e["data"]
             for e in srv.app.state.runtime.store.list_events(part["id"]) if e["kind"] == "meta"]
    assert metas[-1]["controls"]["keyboard_levelling"] == (KEYBOARD_TABLE["level_on_release"] if levelling else None)
    assert metas[-1]["controls"]["keyboard_ramp"] == KEYBOARD_TABLE["ramp"]

"""core.keyboard, core.pilots, core.flight: the page's keyboard path, and pilots that fail as people do.

Issue 22: decide from measurements what a keyboard participant needs. The keyboard is read
from the page's own file (web/keyboard.json; tests/web/test_controls.py checks the page's
modules against core.keyboard in Chromium). The references here are closed forms: the ramp's
integral, the plant's response to a held input, the levelled closed loop's matrix power. The
pilots' figures are on seeds other than those the levelling gains were chosen on ([7, i]);
bench/keyboard_pilots.py prints the whole table (docs/participant.md, *Keyboard*).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.arbiter import Manual
from core.flight import PagePath, drawn_state, fly
from core.keyboard import (Keyboard, KeyRamp, Ramp, approach, held_impulse, hold_for, level_input, releases,
                           stick_to_u)
from core.pilots import Pilot, skill
from core.plant import PlanarQuadrotor
from core.trial import TrialRun
from tests.support import ROOT

PLANT = PlanarQuadrotor()
TABLE = json.loads((ROOT / "web" / "keyboard.json").read_text())
KEYBOARD = Keyboard.from_dict(TABLE)
UNLEVELLED = Keyboard(KEYBOARD.keys, KEYBOARD.ramps, None)  # the page's keyboard before issue 22
RAMPS = [KEYBOARD.ramps[0], Ramp(0.0, 0.2, 1.0, 0.1), Ramp(0.3, 0.6, 1.0, 0.05), Ramp(0.0, 0.0, 0.6, 0.0)]


def test_the_shipped_keyboard_is_read_whole_and_bad_tables_are_refused_by_name():
    assert KEYBOARD.keys["ArrowRight"] == (0, 1) and KEYBOARD.keys["KeyS"] == (1, -1) and len(KEYBOARD.keys) == 8
    assert KEYBOARD.levelling is not None and KEYBOARD.describe()["level_on_release"] == TABLE["level_on_release"]
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['rise'\] in keyboard.json ramp.x"):
        Keyboard.from_dict({**TABLE, "ramp": {"x": {**TABLE["ramp"]["x"], "rise": 1}, "y": TABLE["ramp"]["y"]}})
    with pytest.raises(ValueError, match=r"ramp.y.cap must be a number in \[0.001, 1.0\], found 2"):
        Keyboard.from_dict({**TABLE, "ramp": {"x": TABLE["ramp"]["x"], "y": {**TABLE["ramp"]["y"], "cap": 2}}})
    with pytest.raises(ValueError, match=r"keys.KeyQ must be \[\"x\" or \"y\", 1 or -1\], found \['z', 1\]"):
        Keyboard.from_dict({**TABLE, "keys": {"KeyQ": ["z", 1]}})
    assert Keyboard.from_dict({k: v for k, v in TABLE.items() if k != "level_on_release"}).levelling is None


@pytest.mark.parametrize("ramp", RAMPS, ids=["shipped", "old-0.2/0.1", "proportional", "capped-step"])
@pytest.mark.parametrize("hold", [0.02, 0.05, 0.1, 0.3, 0.8])
def test_held_impulse_is_the_ramp_integrated_frame_by_frame(ramp, hold):
    keys, dt = KeyRamp(Keyboard({}, (ramp, ramp))), 1e-4
    area, t, peak = 0.0, 0.0, 0.0
    while t < hold + ramp.fall_s + 0.01:
        v = keys.frame(np.array([1.0 if t < hold else 0.0, 0.0]), dt)[0]
        area, peak, t = area + v * dt, max(peak, v), t + dt
    assert peak <= ramp.cap + 1e-12
    assert held_impulse(hold, ramp) == pytest.approx(area, abs=3e-4)
    assert held_impulse(hold_for(area, ramp, 2.0), ramp) == pytest.approx(area, abs=1e-6)


def test_a_reversed_key_falls_to_zero_first_then_rises_on_the_other_side():
    ramp = Ramp(0.25, 0.5, 1.0, 0.1)
    v = approach(0.0, 1.0, 0.01, ramp)
    assert v == pytest.approx(0.25 + 0.01 * 0.75 / 0.5)  # the jump to start, then the rise
    v = approach(0.6, -1.0, 0.02, ramp)
    assert v == pytest.approx(0.4)  # back toward 0 at 1 / fall_s
    assert approach(0.1, -1.0, 0.02, ramp) == 0.0 and approach(0.0, -1.0, 0.02, ramp) < -0.25


def test_stick_right_moves_the_craft_right_unless_inverted():
    """From rest, a held input u_x = -1 gives x(t) = g b t^4 / 24 exactly (ZOH of a constant
    input is exact): stick right, mapped by stick_to_u, moves right; with invert_x, left."""
    g, b = PLANT.params.g, PLANT.params.b_psi
    for invert, sign in ((False, 1.0), (True, -1.0)):
        run = TrialRun(PLANT, Manual(PLANT), np.array([0.0, 600, 0, 0, 0, 0]), 45)
        while not run.done:
            run.step(stick_to_u([1.0, 0.0], invert_x=invert))
        t = np.arange(46) * PLANT.dt
        x = np.array(run.xs)[:, 0]
        np.testing.assert_allclose(x, sign * g * b * t**4 / 24, rtol=1e-9, atol=1e-9)
    assert stick_to_u([0.0, 1.0]).tolist() == [0.0, 1.0]  # up climbs in both mappings


def test_levelling_on_release_is_the_pd_closed_loop_of_the_plant():
    """Released keys from a tilted, turning craft: the stored states follow (A + B k)^n x0 with
    k = -(kp, kd) on (psi, psidot) (the closed loop's matrix power, while no input clips): after
    2 s a tenth of the tilt is left, where the unlevelled keys turn on at the release rate."""
    lev = KEYBOARD.levelling
    x0 = np.array([0.0, 600.0, 0.0, 0.0, 0.05, 0.1])
    run = TrialRun(PLANT, Manual(PLANT), x0, 60)
    applied = []
    while not run.done:
        stick = np.zeros(2)
        assert releases(stick, KEYBOARD) and not releases(np.array([0.4, 0.0]), KEYBOARD)
        u = level_input(stick_to_u(stick), releases(stick, KEYBOARD), run.x, lev)
        applied.append(u[0])
        run.step(u)
    assert max(map(abs, applied)) < lev.limit  # premise: the linear closed loop, no clipping
    k = np.zeros((2, 6))
    k[0, 4], k[0, 5] = -lev.kp, -lev.kd
    closed = PLANT.A + PLANT.B @ k
    want = np.array([np.linalg.matrix_power(closed, n) @ x0 for n in range(61)])
    np.testing.assert_allclose(np.array(run.xs), want, rtol=1e-9, atol=1e-9)
    assert abs(run.x[4]) < 0.1 * x0[4] and abs(run.x[5]) < 0.1 * x0[5]
    bare = TrialRun(PLANT, Manual(PLANT), x0, 60)
    while not bare.done:
        bare.step(level_input(np.zeros(2), False, bare.x, lev))
    assert bare.x[4] == pytest.approx(x0[4] + x0[5] * 60 * PLANT.dt, rel=1e-9)
    # Not levelled (a gamepad at rest, or keyboard_levelling = false): u as sent.
    assert level_input(np.zeros(2), False, run.x, lev).tolist() == [0.0, 0.0]
    assert level_input(np.zeros(2), True, x0, None).tolist() == [0.0, 0.0]


def test_the_pilot_sees_what_the_renderer_draws_one_tick_in_the_past():
    a, b = np.zeros(6), np.ones(6)
    assert drawn_state(0.10, (0.067, a), (0.10, b), 0.033).tolist() == a.tolist()  # just arrived: the last one
    np.testing.assert_allclose(drawn_state(0.1165, (0.067, a), (0.10, b), 0.033), 0.5 * b)
    assert drawn_state(0.2, (0.067, a), (0.10, b), 0.033).tolist() == b.tolist()
    assert drawn_state(0.2, None, (0.10, b), 0.033).tolist() == b.tolist()


def outcomes(name: str, keyboard: Keyboard | None, n: int, path: PagePath, seed: int = 2022) -> dict:
    out = {"landed": 0, "crashed": 0, "wall": 0, "tilt_at_wall": []}
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        x0 = PLANT.sample_initial_state(rng)
        run = fly(PLANT, Pilot(skill(name), rng, keyboard.ramps if keyboard else None, PLANT), x0, 300, keyboard,
                  path=path)
        td, xs = run.touchdown, np.array(run.xs)
        out["landed"] += bool(td and td.landed)
        out["crashed"] += bool(td and td.crashed)
        at_wall = np.abs(xs[:, 0]) >= PLANT.params.x_bounds[1] - 1e-9
        if at_wall.any():
            out["wall"] += 1
            out["tilt_at_wall"].append(round(float(np.degrees(abs(xs[np.argmax(at_wall), 4]))), 1))  # first contact
    return out


def test_a_first_timer_holding_until_it_sees_the_drift_ends_at_the_wall_tilted():
    """The failure the issue saw: the craft reaches a wall tilted past 45 deg (and stays pinned
    there), on any keyboard (levelling cannot undo a key held for most of a second) and on a pad."""
    n = 12
    for keyboard in (UNLEVELLED, KEYBOARD, None):
        o = outcomes("first-timer", keyboard, n, PagePath())
        print(f"first-timer, {'gamepad' if keyboard is None else 'levelled' if keyboard.levelling else 'keys'}: {o}")
        assert o["wall"] >= 0.75 * n and o["landed"] <= 0.25 * n
        assert np.median(o["tilt_at_wall"]) > 45


@pytest.mark.slow
def test_levelling_on_release_lands_the_tappers_that_the_bare_keys_crash():
    """At a 100 ms round trip (50 ms each way, the renderer one tick behind): the practiced and the
    learning pilot land far more often with the levelling; the practiced one more than on a pad."""
    n, path = 20, PagePath(latency_s=0.05)
    practiced = {k: outcomes("practiced", kb, n, path) for k, kb in (("keys", UNLEVELLED), ("levelled", KEYBOARD),
                                                                     ("gamepad", None))}
    learning = {k: outcomes("learning", kb, n, path) for k, kb in (("keys", UNLEVELLED), ("levelled", KEYBOARD))}
    for who, o in (("practiced", practiced), ("learning", learning)):
        print(who, {k: (v["landed"], v["crashed"], v["wall"]) for k, v in o.items()})
    assert practiced["keys"]["landed"] <= 0.3 * n and practiced["keys"]["crashed"] >= 0.4 * n  # premise: they fail
    assert practiced["levelled"]["landed"] >= 0.85 * n and practiced["levelled"]["crashed"] <= 0.1 * n
    assert practiced["levelled"]["landed"] > practiced["gamepad"]["landed"] + 0.3 * n
    assert learning["keys"]["landed"] <= 0.2 * n
    assert learning["levelled"]["landed"] >= learning["keys"]["landed"] + 0.4 * n


def test_without_delay_or_renderer_the_practiced_keyboard_pilot_lands_more_than_in_the_page():
    """Why the browser landed fewer than the offline script (issue 22): the same pilot on the same
    seeds, without the page's one-tick-behind drawing and the network, lands more often."""
    n = 20
    bare = outcomes("practiced", UNLEVELLED, n, PagePath(drawn=False))
    page = outcomes("practiced", UNLEVELLED, n, PagePath(latency_s=0.025))
    print(f"practiced, bare keys: offline {bare['landed']}/{n}, through the page at 50 ms RTT {page['landed']}/{n}")
    assert bare["landed"] >= page["landed"] + 0.25 * n

"""core.pilots: the page's keyboard path reproduced, and the naive pilot that decided the ramp.

Issue 13, acceptance 5: a scripted naive pilot (steers toward the pad, counter-taps when it
sees the craft turning, descends, slows near the ground; 0.25 s reaction delay, timing and
perception errors) lands on the pad in at least a third of 20 seeded manual trials with the
page's keyboard ramp. tests/web/test_controls.py checks that KeyRamp and stick_to_u equal the
page's own modules.
"""

from __future__ import annotations

import numpy as np
import pytest

from core.arbiter import Manual
from core.pilots import (KEY_FALL_S, KEY_RISE_S, KeyRamp, NaivePilot, PilotParams, fly_keyboard_trial,
                         held_impulse, hold_for, stick_to_u)
from core.plant import PlanarQuadrotor
from core.trial import TrialRun

OLD_RAMP = (0.2, 0.1)  # the page's ramp before issue 13


@pytest.mark.parametrize("rise, fall", [(KEY_RISE_S, KEY_FALL_S), OLD_RAMP, (0.0, 0.0)])
@pytest.mark.parametrize("hold", [0.02, 0.05, 0.1, 0.3])
def test_held_impulse_is_the_ramp_integrated_frame_by_frame(rise, fall, hold):
    ramp, dt = KeyRamp(rise, fall), 1e-4
    area, t = 0.0, 0.0
    while t < hold + fall + 0.01:
        area += ramp.frame(np.array([1.0 if t < hold else 0.0, 0.0]), dt)[0] * dt
        t += dt
    assert held_impulse(hold, rise, fall) == pytest.approx(area, abs=2e-4)
    assert held_impulse(hold_for(area, rise, fall, 1.0), rise, fall) == pytest.approx(area, abs=1e-6)


def test_stick_right_moves_the_craft_right_unless_inverted():
    """From rest, a held input u_x = -1 gives x(t) = g b t^4 / 24 exactly (ZOH of a constant
    input is exact): stick right, mapped by stick_to_u, moves right; with invert_x, left."""
    plant = PlanarQuadrotor()
    g, b = plant.params.g, plant.params.b_psi
    for invert, sign in ((False, 1.0), (True, -1.0)):
        run = TrialRun(plant, Manual(plant), np.array([0.0, 600, 0, 0, 0, 0]), 45)
        while not run.done:
            run.step(stick_to_u([1.0, 0.0], invert_x=invert))
        t = np.arange(46) * plant.dt
        x = np.array(run.xs)[:, 0]
        np.testing.assert_allclose(x, sign * g * b * t**4 / 24, rtol=1e-9, atol=1e-9)
        assert sign * (x[-1] - x[0]) >= 50  # issue 13 acceptance 1: >= 50 px within 1.5 s
    assert stick_to_u([0.0, 1.0]).tolist() == [0.0, 1.0]  # up climbs in both mappings


def landings(ramp: tuple[float, float], n: int, params: PilotParams = PilotParams(), seed: int = 13):
    plant = PlanarQuadrotor()
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        x0 = plant.sample_initial_state(rng)
        keys = KeyRamp(*ramp)
        run = fly_keyboard_trial(plant, NaivePilot(params, rng, keys), x0, 300, keys)
        out.append(run.touchdown)
    landed = sum(bool(td and td.landed) for td in out)
    crashed = sum(bool(td and td.crashed) for td in out)
    return landed, crashed


def test_naive_pilot_lands_a_third_of_20_seeded_manual_trials():
    landed, crashed = landings((KEY_RISE_S, KEY_FALL_S), 20)
    old = landings(OLD_RAMP, 20)
    print(f"naive keyboard pilot, 20 seeded manual trials: ramp {KEY_RISE_S}/{KEY_FALL_S} s landed {landed}, "
          f"crashed {crashed}; the old ramp {OLD_RAMP[0]}/{OLD_RAMP[1]} s landed {old[0]}, crashed {old[1]}")
    assert landed >= 20 / 3


def test_the_ramp_in_use_lands_more_than_the_old_one():
    """The measurement behind the ramp (web/input.js): lag is what makes the task hard."""
    n = 100
    rates = {r: landings(r, n, seed=29) for r in ((KEY_RISE_S, KEY_FALL_S), OLD_RAMP, (0.0, 0.0))}
    before = {r: landings(r, n, PilotParams(feel_error=0.6), seed=29) for r in rates}
    for r in rates:
        print(f"ramp {r[0]}/{r[1]} s: landed {rates[r][0]}/{n} (crashed {rates[r][1]}); "
              f"with a poorer feel for the keys (before practice) {before[r][0]}/{n}")
    new, old = rates[(KEY_RISE_S, KEY_FALL_S)][0], rates[OLD_RAMP][0]
    assert new > old + 0.15 * n
    assert before[(KEY_RISE_S, KEY_FALL_S)][0] > before[OLD_RAMP][0]

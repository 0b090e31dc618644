"""The novice-gain estimate under reaction delay (0-250 ms).

A human with delay d answers the state it saw d ago; the robust estimator explains u_h(k)
by x(k - lag) with a fixed lag of 3 steps (100 ms). Reported here, per delay: the one-step
prediction error of u_h (the estimate before a sample predicts that sample), relative to the
RMS of u_h, for the fixed lag and for an oracle that knows the delay; and the hybrid
controller's outcomes with each. Measured: the fixed lag predicts the vertical input as well
as the oracle at every delay and the horizontal one within 2x of it; giving the estimator the
true lag makes arbitration worse at long delays (the loss predicts an undelayed human, and a
shorter lag folds part of the delay's phase loss into the estimated gain), so the lag stays fixed.
"""

import numpy as np
import pytest

from core.arbiter import HybridSharedController
from core.expert import ExpertModel
from core.humans import FAST_DESCENT_FACTORS, NoviceProfile, SimulatedNovice
from core.plant import PlanarQuadrotor
from core.skill import RobustSkillEstimator
from core.trial import run_trial

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)
PROFILE = NoviceProfile(kind="fast-descent", shape=FAST_DESCENT_FACTORS, vertical_damping=0.3, tremor_std=0.05)
DELAYS = (0.0, 0.067, 0.133, 0.2, 0.25)
pytestmark = pytest.mark.slow


def one_step_error(delay, lag, skill=0.5, seeds=range(9300, 9312)):
    """RMS of u_h(k) - clip(K^(k-1) x(k - lag)) over unsaturated samples / RMS of u_h, per axis."""
    errors, inputs = [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        x = PLANT.sample_initial_state(rng)
        human = SimulatedNovice(PLANT, EXPERT.K, skill, rng, profile=PROFILE, delay=delay)
        human.reset(x)
        est = RobustSkillEstimator(PLANT, EXPERT.K, lag=lag)
        xs = [x]
        for k in range(300):
            u = human.act(x)
            if k >= 15 and np.all(np.abs(u) < 1.0):
                errors.append(u - np.clip(est.K @ xs[k - lag], -1, 1))
                inputs.append(u)
            est.update(x, u)
            res = PLANT.step(x, u)
            if res.touchdown:
                break
            x = res.x
            xs.append(x)
    e, u = np.array(errors), np.array(inputs)
    return np.sqrt((e ** 2).mean(axis=0) / (u ** 2).mean(axis=0))


def outcomes(delay, lag):
    crashed, ratios = 0, []
    for skill in (0.0, 0.5, 0.9):
        for seed in range(9320, 9326):
            rng = np.random.default_rng(seed)
            x0 = PLANT.sample_initial_state(rng)
            human = SimulatedNovice(PLANT, EXPERT.K, skill, rng, profile=PROFILE, delay=delay)
            s = run_trial(PLANT, HybridSharedController(PLANT, EXPERT, lag=lag), human, x0).summary(EXPERT)
            crashed += s.crashed
            ratios.append(s.j_ratio)
    return crashed, float(np.median(ratios))


def test_fixed_lag_predicts_the_next_input_at_every_delay():
    lines = ["delay ms | rel. one-step error u_x, u_y: lag 3 | oracle lag"]
    table = {}
    for d in DELAYS:
        true = int(round(d / PLANT.dt))
        table[d] = fixed, oracle = one_step_error(d, 3), one_step_error(d, true)
        lines.append(f"{d * 1000:8.0f} | {fixed[0]:.3f}, {fixed[1]:.3f} | {oracle[0]:.3f}, {oracle[1]:.3f}")
    print("\n" + "\n".join(lines))
    for d, (fixed, oracle) in table.items():
        assert fixed[1] <= 0.25 and fixed[1] <= 1.1 * oracle[1], d
        assert fixed[0] <= 0.55 and fixed[0] <= 2.5 * oracle[0], d


def test_matching_the_lag_does_not_help_the_arbitration():
    lines = ["delay ms | crashed / 18, median J_ratio: lag 3 | lag = delay"]
    table = {}
    for d in (0.133, 0.2, 0.25):
        true = int(round(d / PLANT.dt))
        table[d] = fixed, matched = outcomes(d, 3), outcomes(d, true)
        lines.append(f"{d * 1000:8.0f} | {fixed[0]:2d}, {fixed[1]:.3f} | {matched[0]:2d}, {matched[1]:.3f}")
    print("\n" + "\n".join(lines))
    for d, (fixed, matched) in table.items():
        assert fixed[0] <= matched[0], d

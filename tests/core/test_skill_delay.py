"""The novice-gain estimate under reaction delay (0-250 ms).

A human with delay d answers the state it saw d ago. The robust estimator explains u_h(k) by
x(k - lag); the task-aware loss predicts a person who answers the current state. Default lag
0: the estimate is then the effective gain on the current state, K x(k - d) ~ (K Phi^-d) x(k),
which carries the delay's phase loss into the prediction. Reported here, per delay: the
one-step prediction error of u_h (the estimate before a sample predicts that sample) relative
to the RMS of u_h, for lag 0, the former default lag 3 (100 ms) and an oracle that knows the
delay; and the hybrid controller's outcomes with each.
"""

import numpy as np
import pytest

from core.arbiter import HybridSharedController
from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.novices import FAST_DESCENT_FACTORS, NoviceProfile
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


def test_the_estimate_predicts_the_next_input_at_every_delay():
    lines = ["delay ms | rel. one-step error u_x, u_y: lag 0 (default) | lag 3 | oracle lag"]
    table = {}
    for d in DELAYS:
        true = int(round(d / PLANT.dt))
        table[d] = default, former, oracle = one_step_error(d, 0), one_step_error(d, 3), one_step_error(d, true)
        lines.append(f"{d * 1000:8.0f} | {default[0]:.3f}, {default[1]:.3f} | {former[0]:.3f}, {former[1]:.3f} | "
                     f"{oracle[0]:.3f}, {oracle[1]:.3f}")
    print("\n" + "\n".join(lines))
    # Measured: the vertical input as well as the oracle at every delay; the horizontal one as
    # well up to 133 ms, and 1.7-2.4x the oracle's error at 200-250 ms (every fixed lag degrades there).
    for d, (default, former, oracle) in table.items():
        assert default[1] <= 0.25 and default[1] <= 1.2 * oracle[1], d
        assert default[0] <= 0.6 and default[0] <= (1.1 if d <= 0.14 else 2.5) * oracle[0], d


def test_lag_zero_arbitrates_delayed_pilots_best():
    lines = ["delay ms | crashed / 18, median J_ratio: lag 0 (default) | lag 3 (former) | lag = delay"]
    table = {}
    for d in (0.133, 0.2, 0.25):
        true = int(round(d / PLANT.dt))
        table[d] = default, former, matched = outcomes(d, 0), outcomes(d, 3), outcomes(d, true)
        lines.append(f"{d * 1000:8.0f} | {default[0]:2d}, {default[1]:.3f} | {former[0]:2d}, {former[1]:.3f} | "
                     f"{matched[0]:2d}, {matched[1]:.3f}")
    print("\n" + "\n".join(lines))
    for d, (default, former, matched) in table.items():
        assert default[0] <= former[0] and default[0] <= matched[0], d
    assert sum(t[0][0] for t in table.values()) < sum(t[1][0] for t in table.values())

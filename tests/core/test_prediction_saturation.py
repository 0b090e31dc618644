"""Why the task-aware loss predicts without input saturation (the decision core/loss.py records).

A variant of the default controller whose loss clips the predicted inputs step by step
(``u = clip(theta clip(K_n x) + (1 - theta) clip(K_e x))``, the plant's bounds) is run on the
same trials as the default. Measured here: the same outcome (crashed / landed) in every trial,
and the same authority on nearly every tick - so the linear prediction, which has a fast
closed form, loses nothing the guard needs.
"""

import numpy as np
import pytest

from core.arbiter import HybridSharedController
from core.expert import ExpertModel
from core.humans import FAST_DESCENT_FACTORS, NoviceProfile, SimulatedNovice
from core.plant import PlanarQuadrotor
from core.trial import run_trial

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)
pytestmark = pytest.mark.slow


def saturated_losses(x, K_n, c_start, thetas, alpha, N):
    A, B, Q, R, K_e = PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K
    out = []
    for theta in thetas:
        xi, total = np.array(x, float), 0.0
        for i in range(N + 1):
            if i > 0 and xi[1] <= 0:
                xi[1] = 0.0
                f = PLANT.classify_touchdown(xi).forfeit
                c_td = xi @ Q @ xi
                total += c_td + (N - i) * ((1 - f) * c_td + f * c_start)
                break
            u_a = np.clip(K_e @ xi, -1, 1)
            u = np.clip(theta * np.clip(K_n @ xi, -1, 1) + (1 - theta) * u_a, -1, 1)
            total += xi @ Q @ xi + u @ R @ u + alpha * (1 - theta) ** 2 * (u_a @ R @ u_a)
            xi = A @ xi + B @ u
        out.append(total)
    return np.array(out)


class SaturatedPrediction(HybridSharedController):
    def __init__(self, plant, expert):
        super().__init__(plant, expert)
        p = self.params
        self.losses = lambda x, K_n, c_start: saturated_losses(x, K_n, c_start, self.thetas, p.alpha, p.horizon)


def test_saturation_in_the_prediction_changes_no_outcome():
    profiles = {"original": None,
                "fast-descent": NoviceProfile(kind="fast-descent", shape=FAST_DESCENT_FACTORS, vertical_damping=0.3,
                                              delay=0.13, tremor_std=0.05)}
    same_theta = ticks = 0
    rows = []
    for name, profile in profiles.items():
        for skill in (0.0, 0.5):
            for seed in range(9200, 9203):
                rng = np.random.default_rng(seed)
                x0 = PLANT.sample_initial_state(rng)
                runs = [run_trial(PLANT, make(PLANT, EXPERT),
                                  SimulatedNovice(PLANT, EXPERT.K, skill, np.random.default_rng(seed + 1), profile=profile),
                                  x0) for make in (HybridSharedController, SaturatedPrediction)]
                a, b = (r.summary(EXPERT) for r in runs)
                assert (a.crashed, a.landed) == (b.crashed, b.landed), (name, skill, seed)
                n = min(len(runs[0].thetas), len(runs[1].thetas))
                same_theta += int(np.sum(np.array(runs[0].thetas[:n]) == np.array(runs[1].thetas[:n])))
                ticks += n
                rows.append(f"{name:<13}{skill:>5.1f}{seed:>6}  J {a.j_ratio:6.3f} / {b.j_ratio:6.3f}  "
                            f"theta_avg {a.theta_avg:.2f} / {b.theta_avg:.2f}")
    share = same_theta / ticks
    print("\nlinear / saturated prediction\n" + "\n".join(rows) + f"\nsame authority on {share:.1%} of {ticks} ticks")
    assert share >= 0.9

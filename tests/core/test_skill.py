"""core.skill: robust and paper-exact novice-gain estimators."""

import numpy as np
import pytest

from core.expert import ExpertModel
from core.novices import novice_gain
from core.plant import PlanarQuadrotor
from core.skill import DMDSkillEstimator, RobustSkillEstimator

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def varied_states(seed, count):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((count, 6)) * np.array([30, 30, 20, 20, 0.05, 0.1])


@pytest.mark.parametrize("lag", [0, 3])
def test_robust_recovers_gain_from_noiseless_lagged_data(lag):
    K_true = novice_gain(EXPERT.K, 0.2)
    est = RobustSkillEstimator(PLANT, EXPERT.K, tau=50.0, prior_weight=1e-9, lag=lag)
    xs = varied_states(4, 300)
    for k, x in enumerate(xs):
        u = K_true @ xs[k - lag] if k >= lag else np.zeros(2)
        assert np.all(np.abs(u) < 1)
        est.update(x, u)
    err = np.linalg.norm(est.K - K_true) / np.linalg.norm(K_true)
    print(f"\n[skill] robust estimator, lag {lag}: rel gain err {err:.2e}")
    assert err < 1e-6
    assert est.ready


def test_robust_wrong_lag_does_not_recover():
    K_true = novice_gain(EXPERT.K, 0.2)
    est = RobustSkillEstimator(PLANT, EXPERT.K, tau=50.0, prior_weight=1e-9, lag=0)
    xs = varied_states(4, 300)
    for k, x in enumerate(xs):
        est.update(x, K_true @ xs[k - 3] if k >= 3 else np.zeros(2))
    assert np.linalg.norm(est.K - K_true) / np.linalg.norm(K_true) > 0.1


def test_robust_saturated_samples_are_censored():
    """Saturated samples the estimate already predicts (same sign, beyond the bound) are
    uninformative and leave the prior; ones demanding more than predicted are evidence."""
    big = [x for x in varied_states(5, 2000) * 20 if np.all(np.abs(EXPERT.K @ x) > 1.0)]
    assert len(big) > 50  # the prior itself asks for the bound on both axes here
    est = RobustSkillEstimator(PLANT, EXPERT.K, lag=0)
    # Before any sample the estimate is the prior, to rounding (a solve: not bit for bit on every CPU).
    np.testing.assert_allclose(est.K, EXPERT.K, rtol=1e-12, atol=1e-12 * np.abs(EXPERT.K).max())
    for x in big:
        est.update(x, np.sign(EXPERT.K @ x))
    np.testing.assert_allclose(est.K, EXPERT.K, rtol=1e-10, atol=1e-14)
    # A human slamming the stick the wrong way is kept as evidence: the gain moves away.
    est2 = RobustSkillEstimator(PLANT, EXPERT.K, lag=0)
    for x in varied_states(5, 200):
        est2.update(x, -np.sign(EXPERT.K @ x))
    assert np.linalg.norm(est2.K - EXPERT.K) > 0.1 * np.linalg.norm(EXPERT.K)
    # without skipping, even predicted saturation pulls the estimate away
    est3 = RobustSkillEstimator(PLANT, EXPERT.K, skip_saturated=False, lag=0)
    for x in big:
        est3.update(x, np.sign(EXPERT.K @ x))
    assert np.linalg.norm(est3.K - EXPERT.K) > 1e-3 * np.linalg.norm(EXPERT.K)


def test_robust_large_prior_weight_stays_near_prior():
    est = RobustSkillEstimator(PLANT, EXPERT.K, prior_weight=1e6, lag=0)
    for x in varied_states(6, 100):
        est.update(x, 0.1 * EXPERT.K @ x)
    assert np.linalg.norm(est.K - EXPERT.K) / np.linalg.norm(EXPERT.K) < 1e-3


def test_robust_validation():
    with pytest.raises(ValueError):
        RobustSkillEstimator(PLANT, np.zeros((6, 2)))
    for kw in ({"tau": 0}, {"prior_weight": 0}, {"lag": -1}):
        with pytest.raises(ValueError):
            RobustSkillEstimator(PLANT, EXPERT.K, **kw)


@pytest.mark.parametrize("sigma", [0.9, 1.0])
def test_dmd_estimator_recovers_gain_on_exact_data(sigma):
    K_true = novice_gain(EXPERT.K, 0.0)
    est = DMDSkillEstimator(PLANT, sigma=sigma, init_steps=10)
    rng = np.random.default_rng(8)
    x = np.array([50.0, 80, 0, 0, 0, 0])
    for k in range(60):
        x_seen = x + rng.standard_normal(6) * [2, 2, 2, 2, 0.01, 0.02]  # excitation
        u = K_true @ x_seen
        assert np.all(np.abs(u) < 1)
        est.update(x_seen, u)
        assert est.ready == (k >= 9)
        x = PLANT.A @ x_seen + PLANT.B @ u
    err = np.linalg.norm(est.K - K_true) / np.linalg.norm(K_true)
    print(f"\n[skill] DMD estimator sigma={sigma}: rel gain err {err:.2e}")
    assert err < 1e-5
    with pytest.raises(ValueError):
        DMDSkillEstimator(PLANT, init_steps=5)

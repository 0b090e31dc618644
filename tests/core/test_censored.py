"""core.censored: the censored regression of u_h against scipy's solution of the same objective;
and what it buys: the one-step prediction of u_h on saturating novices, before and after."""

import copy

import numpy as np
import pytest
from scipy.optimize import least_squares

from core import over_reaction
from core.censored import CensoredSkillEstimator
from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.novices import NoviceProfile, mixed_population
from core.plant import PlanarQuadrotor
from core.scaling import STATE_SCALE
from core.skill import RobustSkillEstimator

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def censored_reference(zs, us, rho, lam, prior_nd, window):
    """argmin of the documented objective, per axis, by scipy's least_squares on its residuals:
    every uncensored sample (weight rho^age), the censored ones of the last ``window`` steps as
    max(0, 1 - s K z) (weight rho^age), and the ridge toward the prior."""
    n = len(zs)
    ages = np.arange(n)[::-1]
    K = np.empty((2, 6))
    for j in range(2):
        sat = np.abs(us[:, j]) >= 1.0 - 1e-9
        unc = ~sat
        cen = sat & (ages < window)
        w_u, w_c = np.sqrt(rho ** ages[unc]), np.sqrt(rho ** ages[cen])
        s = np.sign(us[cen, j])

        def residuals(k):
            return np.concatenate([w_u * (us[unc, j] - zs[unc] @ k),
                                   w_c * np.maximum(0.0, 1.0 - s * (zs[cen] @ k)),
                                   np.sqrt(lam) * (k - prior_nd[j])])

        K[j] = least_squares(residuals, prior_nd[j], xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm").x
    return K


def saturating_samples(seed, n, profile=NoviceProfile(shape=over_reaction.STEER_AND_DESCENT)):
    """States and inputs of an over-reacting novice flying alone (most inputs at the bounds)."""
    rng = np.random.default_rng(seed)
    x = PLANT.sample_initial_state(rng)
    human = SimulatedNovice(PLANT, EXPERT.K, 0.5, rng, profile=profile)
    human.reset(x)
    xs, us = [], []
    while len(xs) < n:
        u = human.act(x)
        xs.append(x)
        us.append(u)
        step = PLANT.step(x, u)
        x = step.x if step.touchdown is None else PLANT.sample_initial_state(rng)
        if step.touchdown is not None:
            human.reset(x)
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("window", [1, 5, 30])
def test_each_estimate_is_the_censored_least_squares_solution(window):
    xs, us = saturating_samples(3, 120)
    sat = np.abs(us) >= 1 - 1e-9
    assert 0.3 < sat.mean() < 0.9  # the premise: many censored samples, some not
    est = CensoredSkillEstimator(PLANT, EXPERT.K, window=window)
    worst = 0.0
    for k in range(len(xs)):
        est.update(xs[k], us[k])
        if k % 7 == 6 or k == len(xs) - 1:
            ref = censored_reference(xs[:k + 1] * STATE_SCALE, us[:k + 1], est.rho, est.lam, est._prior_nd, window)
            err = np.abs(est.K / STATE_SCALE - ref).max() / np.abs(ref).max()
            worst = max(worst, err)
            assert err < 1e-8, (k, err)
    print(f"\n[censored, window {window}] max relative deviation from scipy's solution {worst:.1e}")


def test_it_recovers_a_gain_from_unsaturated_data_and_keeps_the_prior_where_saturation_agrees():
    rng = np.random.default_rng(4)
    K_true = EXPERT.K * np.exp(rng.normal(0, 0.3, EXPERT.K.shape))
    est = CensoredSkillEstimator(PLANT, EXPERT.K, tau=50.0, prior_weight=1e-9)
    for _ in range(400):
        x = rng.normal(0, 1, 6) * [30, 30, 20, 20, 0.05, 0.1]
        u = K_true @ x
        if np.all(np.abs(u) < 1):
            est.update(x, u)
    np.testing.assert_allclose(est.K, K_true, rtol=1e-6, atol=1e-9)
    # Saturated in the direction the prior already asks for: no evidence, the prior stays.
    big = [x for x in rng.normal(0, 1, (3000, 6)) * [4000, 4000, 1000, 1000, 4, 20] if np.all(np.abs(EXPERT.K @ x) > 1)]
    assert len(big) > 50
    est2 = CensoredSkillEstimator(PLANT, EXPERT.K)
    for x in big:
        est2.update(x, np.sign(EXPERT.K @ x))
    np.testing.assert_allclose(est2.K, EXPERT.K, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("lag", [0, 3])
def test_update_many_is_update_one_by_one_and_changes_nothing_before_commit(lag):
    xs, us = saturating_samples(9, 60)
    ests = [CensoredSkillEstimator(PLANT, EXPERT.K, lag=lag, window=7) for _ in range(4)]
    alone = copy.deepcopy(ests)
    for k in range(40):
        live = [i for i in range(4) if k >= i]  # staggered starts
        X, U = xs[[k + i for i in live]], us[[k + i for i in live]]
        before = [ests[i].K.copy() for i in live]
        K, commit = CensoredSkillEstimator.update_many([ests[i] for i in live], X, U)
        for i, b in zip(live, before):
            np.testing.assert_array_equal(ests[i].K, b)  # nothing yet
        commit()
        for j, i in enumerate(live):
            alone[i].update(X[j], U[j])
            np.testing.assert_allclose(K[j], alone[i].K, rtol=1e-12, atol=1e-18)
            np.testing.assert_allclose(ests[i].K, alone[i].K, rtol=1e-12, atol=1e-18)


def test_bad_windows_are_refused():
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="window"):
            CensoredSkillEstimator(PLANT, EXPERT.K, window=bad)


def one_step_errors(profile, skill, seeds):
    """RMS of u_h(k) - clip(K^(k-1) x(k)) over every sample after 0.5 s, relative to the RMS of
    u_h, per axis, for the robust (before) and the censored (after) estimator; the novice flies
    alone. Also the share of saturated samples."""
    errors = {"robust": [], "censored": []}
    inputs = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        x = PLANT.sample_initial_state(rng)
        human = SimulatedNovice(PLANT, EXPERT.K, skill, rng, profile=profile)
        human.reset(x)
        ests = {"robust": RobustSkillEstimator(PLANT, EXPERT.K, lag=0), "censored": CensoredSkillEstimator(PLANT, EXPERT.K)}
        for k in range(300):
            u = human.act(x)
            if k >= 15:
                for name, e in ests.items():
                    errors[name].append(u - np.clip(e.K @ x, -1, 1))
                inputs.append(u)
            for e in ests.values():
                e.update(x, u)
            step = PLANT.step(x, u)
            if step.touchdown:
                break
            x = step.x
    u2 = (np.array(inputs) ** 2).mean(axis=0)
    out = {name: np.sqrt((np.array(e) ** 2).mean(axis=0) / u2) for name, e in errors.items()}
    return out, (np.abs(np.array(inputs)) >= 1 - 1e-9).mean(axis=0)


#: Measured: the censored estimate's error over the robust one's, mean over the 16 numbers and
#: the worst (the poorest bang-bang novice's torque, 0.42 against 0.32: nearly every sample is
#: censored, and the error is where the sign flips).
MEAN_RATIO, WORST_RATIO = 0.925, 1.294


@pytest.mark.slow
def test_the_censored_estimate_predicts_saturating_novices_better():
    """Before (robust: a censored sample kept or dropped once, on arrival) and after (censored
    regression), seeds 9500-9505 (not used for tuning), skills 0 and 0.5."""
    profiles = {"toward the pad and in height": NoviceProfile(shape=over_reaction.PAD_AND_HEIGHT, delay=0.13),
                "bang-bang toward the pad": NoviceProfile(shape=over_reaction.BANG_BANG, delay=0.13),
                "over-steers, hard descent": NoviceProfile(shape=over_reaction.STEER_AND_DESCENT, delay=0.13),
                "population's over-react": mixed_population(5, np.random.default_rng(0))[4]}
    rows, ratios = [], []
    for name, profile in profiles.items():
        for skill in (0.0, 0.5):
            err, sat = one_step_errors(profile, skill, range(9500, 9506))
            ratios.append(err["censored"] / err["robust"])
            rows.append(f"{name:<30}{skill:>5.1f}   {sat[0]:.2f}, {sat[1]:.2f}      "
                        f"{err['robust'][0]:.2f}, {err['robust'][1]:.2f}        "
                        f"{err['censored'][0]:.2f}, {err['censored'][1]:.2f}")
    print("\none-step prediction error of u_h / RMS u_h (u_x, u_y)\n"
          f"{'novice':<30}{'skill':>5}   saturated     robust (before)   censored (after)\n" + "\n".join(rows))
    ratios = np.array(ratios)
    print(f"censored / robust: mean {ratios.mean():.3f}, best {ratios.min():.3f}, worst {ratios.max():.3f}")
    assert ratios.mean() < MEAN_RATIO + 0.02
    assert ratios.max() < WORST_RATIO + 0.05

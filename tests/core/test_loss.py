"""core.loss: closed-form horizon loss (eq. 16) against a brute-force loop; overflow handling."""

import numpy as np
import pytest

from core.expert import ExpertModel
from core.humans import novice_gain as human_gain
from core.loss import ModeLosses, horizon_loss
from core.plant import PlanarQuadrotor

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def brute_force(x, A, B, Q, R, K_e, K_n, theta, alpha, N):
    K_s = theta * K_n + (1 - theta) * K_e
    Phi = A + B @ K_s
    M = Q + K_s.T @ R @ K_s + alpha * (1 - theta) ** 2 * K_e.T @ R @ K_e
    total, xi = 0.0, np.array(x, float)
    for _ in range(N + 1):
        total += xi @ M @ xi
        xi = Phi @ xi
    return total


def stable_novices():
    rng = np.random.default_rng(11)
    K_e = EXPERT.K
    yield "skill0", human_gain(K_e, 0.0)
    yield "skill0.5", human_gain(K_e, 0.5)
    yield "perturbed", K_e * (1 + 0.2 * rng.standard_normal(K_e.shape))


@pytest.mark.parametrize("N", [0, 1, 2, 7, 200, 201])
@pytest.mark.parametrize("theta", [0.0, 0.3, 0.5, 1.0])
def test_horizon_loss_equals_brute_force(N, theta):
    rng = np.random.default_rng(100 + N)
    worst = 0.0
    for name, K_n in stable_novices():
        K_s = theta * K_n + (1 - theta) * EXPERT.K
        assert np.max(np.abs(np.linalg.eigvals(PLANT.A + PLANT.B @ K_s))) < 1, name
        for _ in range(3):
            x = PLANT.sample_initial_state(rng) + rng.standard_normal(6) * [20, 20, 30, 30, 0.1, 0.3]
            for alpha in (0.0, 2.0, 10.0):
                args = (x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, theta, alpha, N)
                ref = brute_force(*args)
                got = horizon_loss(*args)
                rel = abs(got - ref) / ref
                worst = max(worst, rel)
                assert rel < 1e-9, (name, alpha, got, ref)
    print(f"\n[loss] N={N} theta={theta}: max rel err vs brute force {worst:.2e}")


@pytest.mark.parametrize("N", [0, 1, 2, 7, 200, 201])
@pytest.mark.parametrize("thetas", [(1.0, 0.5, 0.0), (0.0, 0.25, 0.75), (0.9,)])
def test_mode_losses_equal_brute_force(N, thetas):
    rng = np.random.default_rng(7 + N)
    alpha = 3.0
    ml = ModeLosses(PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, thetas, alpha, N)
    for _, K_n in stable_novices():
        x = PLANT.sample_initial_state(rng) + rng.standard_normal(6) * [10, 10, 20, 20, 0.05, 0.2]
        got = ml(x, K_n)
        assert got.shape == (len(thetas),)
        ref = np.array([brute_force(x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, t, alpha, N)
                        for t in thetas])
        np.testing.assert_allclose(got, ref, rtol=1e-9)


def test_mode_losses_cached_theta0_ignores_novice():
    ml = ModeLosses(PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0, 0.0), 2.0, 200)
    x = np.array([200.0, 600, 0, 0, 0, 0])
    a = ml(x, EXPERT.K)[1]
    b = ml(x, -50 * EXPERT.K)[1]
    assert a == b
    assert a == pytest.approx(brute_force(x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K,
                                          EXPERT.K, 0.0, 2.0, 200), rel=1e-9)


@pytest.mark.parametrize("N", [1, 7, 200, 2000])
@pytest.mark.parametrize("factor", [50.0, -1.0, -50.0])
def test_destabilising_gain_is_inf_or_large_never_nan(N, factor):
    K_n = factor * EXPERT.K
    assert np.max(np.abs(np.linalg.eigvals(PLANT.A + PLANT.B @ K_n))) > 1
    xs = [np.array([300.0, 600, 0, 0, 0, 0]), np.array([0.0, 0, 0, 0, 0.1, 0]),
          np.array([1e-3, 0, 0, 0, 0, 0]), np.array([-412.0, 668, 50, -30, 0.2, -1])]
    ml = ModeLosses(PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0, 0.5, 0.0), 10.0, N)
    for x in xs:
        Ls = ml(x, K_n)
        assert not np.any(np.isnan(Ls)) and np.all(Ls >= 0)
        for q, theta in enumerate((1.0, 0.5)):
            L = horizon_loss(x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, theta, 10.0, N)
            assert not np.isnan(L) and L >= 0
            with np.errstate(over="ignore", invalid="ignore"):
                ref = brute_force(x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, theta, 10.0, N)
            for got in (L, Ls[q]):
                if np.isfinite(ref):  # finite: must agree with the loop (or be flagged inf)
                    assert got == np.inf or abs(got - ref) <= 1e-6 * ref
                else:  # the loop overflowed: inf or a large finite number
                    assert got == np.inf or got > 1e100
            K_s = theta * K_n + (1 - theta) * EXPERT.K
            if N >= 200 and np.max(np.abs(np.linalg.eigvals(PLANT.A + PLANT.B @ K_s))) > 1.05:
                assert L == np.inf or L > 1e12
        assert np.isfinite(Ls[2])  # the expert mode stays finite
        if N >= 200 and factor != -1.0:
            assert int(np.argmin(Ls)) == 2


def test_zero_state_never_nan():
    for K_n in (EXPERT.K, 50 * EXPERT.K):
        for N in (0, 200, 2000):
            L = horizon_loss(np.zeros(6), PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, 1.0, 10.0, N)
            assert not np.isnan(L) and L >= 0
    L = horizon_loss(np.zeros(6), PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, EXPERT.K, 1.0, 10.0, 200)
    assert L == 0.0


@pytest.mark.parametrize("N", [0, 5, 200])
def test_mode_losses_many_equals_brute_force_per_state(N):
    """The stacked evaluation over S states and gains (used to batch sessions)."""
    rng = np.random.default_rng(7)
    thetas = [1.0, 0.5, 0.0]
    ml = ModeLosses(PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, thetas, 2.0, N)
    xs = rng.standard_normal((9, 6)) * np.array([200, 200, 30, 30, 0.1, 0.2])
    K_ns = np.array([human_gain(EXPERT.K, s) for s in rng.uniform(0, 1, 9)])
    K_ns[3] = -50 * EXPERT.K  # one destabilising gain among them
    got = ml.many(xs, K_ns)
    assert got.shape == (9, 3)
    for s in range(9):
        for q, theta in enumerate(thetas):
            ref = brute_force(xs[s], PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_ns[s], theta, 2.0, N)
            if s == 3 and theta > 0 and N == 200:
                assert got[s, q] == np.inf or got[s, q] > 1e100
            else:
                assert got[s, q] == pytest.approx(ref, rel=1e-9)

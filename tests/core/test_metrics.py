"""core.metrics: trial cost with the touchdown padding rule, J_ratio, theta_avg, mode switches."""

import numpy as np
import pytest

from core import metrics

Q = np.diag([1e-4, 2e-4, 1e-5, 3e-5, 0.2, 0.03])
R = np.diag([1.0, 0.5])


def c(x):
    return sum(Q[i, i] * x[i] ** 2 for i in range(6))


def hand_cost(xs, us, T, pad_state_cost):
    total = sum(c(x) for x in xs) + sum(R[0, 0] * u[0] ** 2 + R[1, 1] * u[1] ** 2 for u in us)
    return total + (T - (len(xs) - 1)) * pad_state_cost


@pytest.fixture
def traj():
    rng = np.random.default_rng(3)
    k = 7
    xs = rng.standard_normal((k + 1, 6)) * [100, 100, 30, 30, 0.2, 0.5]
    xs[-1, 1] = 0.0  # contact state
    us = rng.uniform(-1, 1, (k, 2))
    return xs, us


def test_full_length_trial_is_plain_sum(traj):
    xs, us = traj
    T = len(us)
    # the forfeit is irrelevant without an early end
    assert metrics.trial_cost(xs, us, Q, R, T, forfeit=0.7) == pytest.approx(hand_cost(xs, us, T, 0.0), rel=1e-12)


def test_soft_touchdown_pads_with_contact_state(traj):
    xs, us = traj
    T = 20
    got = metrics.trial_cost(xs, us, Q, R, T)
    assert got == pytest.approx(hand_cost(xs, us, T, c(xs[-1])), rel=1e-12)


@pytest.mark.parametrize("f", [0.0, 0.25, 0.5, 1.0])
def test_hard_touchdown_pads_with_x0(traj, f):
    xs, us = traj
    T = 20
    got = metrics.trial_cost(xs, us, Q, R, T, forfeit=f)
    expected = hand_cost(xs, us, T, (1 - f) * c(xs[-1]) + f * c(xs[0]))
    assert got == pytest.approx(expected, rel=1e-12)


def test_trial_cost_validation(traj):
    xs, us = traj
    with pytest.raises(ValueError):
        metrics.trial_cost(xs, us, Q, R, T=3)  # longer than T
    with pytest.raises(ValueError):
        metrics.trial_cost(xs, us[:-1], Q, R, T=20)
    with pytest.raises(ValueError):
        metrics.trial_cost(xs, us, Q, R, T=20, forfeit=1.5)


def test_quadratic_cost_missing_last_input():
    xs = np.ones((3, 6))
    us = np.ones((2, 2))
    assert metrics.quadratic_cost(xs, us, Q, R) == pytest.approx(3 * np.trace(Q) + 2 * np.trace(R))


def test_j_ratio_theta_avg_mode_switches():
    assert metrics.j_ratio(3.0, 2.0) == 1.5
    with pytest.raises(ValueError):
        metrics.j_ratio(1.0, 0.0)
    th = [1, 1, 0.5, 0.5, 0, 1, 1, 1]
    assert metrics.theta_avg(th) == pytest.approx(sum(th) / len(th))
    assert metrics.mode_switches(th) == 3
    assert metrics.mode_switches([1.0] * 10) == 0
    assert metrics.mode_switches([1.0]) == 0
    with pytest.raises(ValueError):
        metrics.theta_avg([])

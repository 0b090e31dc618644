"""core.loss: the quadratic loss (eq. 16) and the task-aware loss against brute-force rollouts; overflow."""

import numpy as np
import pytest

from core.expert import ExpertModel
from core.novices import novice_gain as human_gain
from core.loss import ModeLosses, TaskModeLosses, horizon_loss, task_horizon_loss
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
    compared = 0
    for x in xs:
        Ls = ml(x, K_n)
        assert not np.any(np.isnan(Ls)) and np.all(Ls >= 0)
        for q, theta in enumerate((1.0, 0.5)):
            L = horizon_loss(x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, theta, 10.0, N)
            assert not np.isnan(L) and L >= 0
            with np.errstate(over="ignore", invalid="ignore"):
                ref = brute_force(x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, theta, 10.0, N)
            for got in (L, Ls[q]):
                if np.isfinite(ref):  # finite (up to 1e289 here): must agree with the loop, not be flagged inf
                    assert abs(got - ref) <= 1e-6 * ref, (got, ref)
                    compared += 1
                else:  # the loop overflowed: inf or a large finite number
                    assert got == np.inf or got > 1e100
            K_s = theta * K_n + (1 - theta) * EXPERT.K
            if N >= 200 and np.max(np.abs(np.linalg.eigvals(PLANT.A + PLANT.B @ K_s))) > 1.05:
                assert L == np.inf or L > 1e12
        assert np.isfinite(Ls[2])  # the expert mode stays finite
        if N >= 200 and factor != -1.0:
            assert int(np.argmin(Ls)) == 2
    if N <= 200:  # the premise: finite losses of destabilising gains were compared, not only overflows
        assert compared >= 8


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
    compared = 0
    for s in range(9):
        for q, theta in enumerate(thetas):
            with np.errstate(over="ignore", invalid="ignore"):
                ref = brute_force(xs[s], PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_ns[s], theta, 2.0, N)
            if np.isfinite(ref):  # finite (1.6e290 for the destabilising gain at theta 0.5): agree with the loop
                assert got[s, q] == pytest.approx(ref, rel=1e-9), (s, q, got[s, q], ref)
                compared += s == 3 and theta > 0
            else:  # the loop overflowed (the destabilising gain at theta 1, N = 200): inf or a large number
                assert s == 3 and (got[s, q] == np.inf or got[s, q] > 1e100), (s, q, got[s, q])
    assert compared >= 1  # the premise: a finite loss of the destabilising gain was compared, not only overflows


# -- the task-aware loss ----------------------------------------------------------------------

def task_brute_force(x, x0, K_n, theta, alpha, N, plant=PLANT, Q=EXPERT.Q, R=EXPERT.R, K_e=EXPERT.K):
    """The task-aware loss as defined, rolled out step by step; the touchdown judged by the
    plant's own ``classify_touchdown`` and the rest of the horizon charged as a trial's."""
    K_s = theta * K_n + (1 - theta) * K_e
    Phi = plant.A + plant.B @ K_s
    c_start = x0 @ Q @ x0
    total, xi = 0.0, np.array(x, float)
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(N + 1):
            if i > 0 and xi[1] <= 0:
                contact = xi.copy()
                contact[1] = 0.0
                f = plant.classify_touchdown(contact).forfeit
                c_td = contact @ Q @ contact
                return total + c_td + (N - i) * ((1 - f) * c_td + f * c_start), i
            u, u_a = K_s @ xi, K_e @ xi
            total += xi @ Q @ xi + u @ R @ u + alpha * (1 - theta) ** 2 * (u_a @ R @ u_a)
            xi = Phi @ xi
    return total, None


def random_gain(rng, spread):
    return EXPERT.K * (1 + spread * rng.standard_normal(EXPERT.K.shape)) + \
        spread * rng.standard_normal(EXPERT.K.shape) * np.abs(EXPERT.K).max(axis=1, keepdims=True) * 0.05


def random_state(rng):
    x = PLANT.sample_initial_state(rng) * rng.uniform(0.02, 1.0) + rng.standard_normal(6) * [40, 0, 60, 80, 0.15, 0.4]
    x[1] = abs(x[1]) + rng.uniform(0.5, 50)
    return x


def test_task_loss_equals_brute_force_on_random_gains():
    """Random gains and states: crossings inside the horizon, and none; relative error <= 1e-9."""
    rng = np.random.default_rng(2024)
    thetas = (1.0, 0.5, 0.0)
    tl = TaskModeLosses(PLANT, EXPERT.Q, EXPERT.R, EXPERT.K, thetas, 2.0, 200)
    worst, kinds = 0.0, {"crash": 0, "soft": 0, "none": 0}
    for _ in range(300):
        x, x0, K_n = random_state(rng), PLANT.sample_initial_state(rng), random_gain(rng, rng.uniform(0, 1.5))
        got = tl(x, K_n, x0 @ EXPERT.Q @ x0)
        for q, theta in enumerate(thetas):
            ref, c = task_brute_force(x, x0, K_n, theta, 2.0, 200)
            if not np.isfinite(ref):
                assert got[q] == np.inf
                continue
            worst = max(worst, abs(got[q] - ref) / ref)
            assert got[q] == pytest.approx(ref, rel=1e-9), (theta, c)
            if c is None:
                kinds["none"] += 1
            else:
                kinds["crash" if _contact(x, K_n, theta, c).crashed else "soft"] += 1
    print(f"\n[task loss] max rel err vs brute force {worst:.2e}; predictions {kinds}")
    assert min(kinds.values()) >= 20  # every kind of prediction was exercised


def _contact(x, K_n, theta, c):
    Phi = PLANT.A + PLANT.B @ (theta * K_n + (1 - theta) * EXPERT.K)
    xc = np.linalg.matrix_power(Phi, c) @ x
    xc[1] = 0.0
    return PLANT.classify_touchdown(xc)


@pytest.mark.parametrize("where", ["inside", "at", "beyond"])
def test_task_loss_crossing_inside_at_and_beyond_the_horizon(where):
    """The same prediction with N chosen so that it reaches the ground inside, exactly at, or
    one step beyond the horizon (then the loss is the quadratic loss (16))."""
    rng = np.random.default_rng({"inside": 1, "at": 2, "beyond": 3}[where])
    checked = 0
    while checked < 25:
        x, x0, K_n = random_state(rng), PLANT.sample_initial_state(rng), random_gain(rng, 0.6)
        _, c = task_brute_force(x, x0, K_n, 1.0, 2.0, 400)
        if c is None or c < 3:
            continue
        N = {"inside": c + 17, "at": c, "beyond": c - 1}[where]
        ref, c_ref = task_brute_force(x, x0, K_n, 1.0, 2.0, N)
        assert (c_ref is None) == (where == "beyond")
        got = TaskModeLosses(PLANT, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0,), 2.0, N)(x, K_n, x0 @ EXPERT.Q @ x0)[0]
        assert got == pytest.approx(ref, rel=1e-9)
        if where == "beyond":
            quad = horizon_loss(x, PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, 1.0, 2.0, N)
            assert got == pytest.approx(quad, rel=1e-9)
        checked += 1


def test_task_loss_is_the_trial_cost_of_the_prediction():
    """theta = 1, alpha = 0 and x0 = x: the loss of a prediction that reaches the ground is
    ``core.metrics.trial_cost`` of that predicted trajectory over T = N steps."""
    from core.metrics import trial_cost
    rng = np.random.default_rng(5)
    N, done = 200, 0
    while done < 30:
        x, K_n = random_state(rng), random_gain(rng, 0.8)
        Phi = PLANT.A + PLANT.B @ K_n
        xs, xi = [x], x
        for _ in range(N):
            xi = Phi @ xi
            xs.append(xi)
            if xi[1] <= 0:
                break
        if xs[-1][1] > 0:
            continue
        xs = np.array(xs)
        xs[-1, 1] = 0.0
        us = xs[:-1] @ K_n.T
        f = PLANT.classify_touchdown(xs[-1]).forfeit
        ref = trial_cost(xs, us, EXPERT.Q, EXPERT.R, N, forfeit=f)
        got = TaskModeLosses(PLANT, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0,), 0.0, N)(x, K_n, x @ EXPERT.Q @ x)[0]
        assert got == pytest.approx(ref, rel=1e-9)
        done += 1


def test_task_loss_sees_the_crash_the_quadratic_loss_misses():
    """A novice with weak vertical damping, hovering at the start: the quadratic loss (16) prefers
    the novice's mode although its prediction crashes; the task-aware loss prefers the expert's."""
    K_n = EXPERT.K * np.array([0.3, 1.0, 0.5, 0.3, 0.6, 0.4])[None] ** 0.5
    x = x0 = np.array([0.0, 600.0, 0.0, 0.0, 0.0, 0.0])
    _, c = task_brute_force(x, x0, K_n, 1.0, 2.0, 200)
    assert c is not None and _contact(x, K_n, 1.0, c).crashed
    quad = ModeLosses(PLANT.A, PLANT.B, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0, 0.0), 2.0, 200)(x, K_n)
    task = TaskModeLosses(PLANT, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0, 0.0), 2.0, 200)(x, K_n, x0 @ EXPERT.Q @ x0)
    assert quad[0] < quad[1]  # eq. (16): keep the novice's authority, into the crash
    assert task[0] > 2 * task[1]  # the forfeited rest of the horizon: the expert's mode


@pytest.mark.parametrize("N", [1, 7, 200, 2000])
@pytest.mark.parametrize("factor", [50.0, -1.0, -50.0])
def test_task_loss_never_nan_for_destabilising_gains(N, factor):
    K_n = factor * EXPERT.K
    xs = [np.array([300.0, 600, 0, 0, 0, 0]), np.array([0.0, 1e-9, 0, 0, 0.1, 0]),
          np.array([1e-3, 5, 0, 0, 0, 0]), np.array([-412.0, 668, 50, -30, 0.2, -1]), np.zeros(6)]
    tl = TaskModeLosses(PLANT, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0, 0.5, 0.0), 10.0, N)
    x0 = np.array([300.0, 600, 0, 0, 0, 0])
    compared = 0
    for x in xs:
        got = tl(x, K_n, x0 @ EXPERT.Q @ x0)
        assert not np.any(np.isnan(got)) and np.all(got >= 0)
        assert np.isfinite(got[2])  # the expert's mode stays finite
        for q, theta in enumerate((1.0, 0.5)):
            ref, _ = task_brute_force(x, x0, K_n, theta, 10.0, N)
            if np.isfinite(ref):  # finite: must agree with the loop, not be flagged inf
                assert got[q] == pytest.approx(ref, rel=1e-9)
                compared += 1
            else:
                assert got[q] == np.inf or got[q] > 1e100
    if N <= 200:  # the premise: finite losses of destabilising gains were compared
        assert compared >= 4


def test_task_loss_many_equals_one_by_one_and_checks_shapes():
    rng = np.random.default_rng(8)
    tl = TaskModeLosses(PLANT, EXPERT.Q, EXPERT.R, EXPERT.K, (1.0, 0.5, 0.0), 2.0, 200)
    xs = np.array([random_state(rng) for _ in range(11)])
    K_ns = np.array([random_gain(rng, 1.0) for _ in range(11)])
    K_ns[4] = -50 * EXPERT.K
    c0 = rng.uniform(1, 20, 11)
    got = tl.many(xs, K_ns, c0)
    for s in range(11):
        np.testing.assert_allclose(got[s], tl(xs[s], K_ns[s], c0[s]), rtol=1e-12)  # other lanes of the kernel
    with pytest.raises(ValueError, match="c_starts"):
        tl.many(xs, K_ns, c0[:3])


def test_task_horizon_loss_one_mode():
    rng = np.random.default_rng(9)
    for _ in range(20):
        x, x0, K_n = random_state(rng), PLANT.sample_initial_state(rng), random_gain(rng, 0.7)
        theta = float(rng.choice([1.0, 0.5, 0.25, 0.0]))
        ref, _ = task_brute_force(x, x0, K_n, theta, 3.0, 150)
        got = task_horizon_loss(x, x0, PLANT, EXPERT.Q, EXPERT.R, EXPERT.K, K_n, theta, 3.0, 150)
        assert got == pytest.approx(ref, rel=1e-9)

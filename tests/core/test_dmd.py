"""core.dmd.OnlineDMD against odmd and the discounted batch solution (eq. 10)."""

import numpy as np
import odmd
import pytest

from core.dmd import OnlineDMD, novice_gain
from core.plant import PlanarQuadrotor

N_STATE = 6


def snapshot_stream(seed, steps, n=N_STATE):
    """x_{k+1} = A x_k + w_k with a random stable A and strong noise (keeps X W^2 X^T well conditioned)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.7 / np.max(np.abs(np.linalg.eigvals(A)))
    xs = np.zeros((steps + 1, n))
    xs[0] = rng.standard_normal(n)
    for k in range(steps):
        xs[k + 1] = A @ xs[k] + rng.standard_normal(n)
    return xs[:-1].T, xs[1:].T  # X, Y of shape (n, steps)


def batch(X, Y, sigma):
    """Y W^2 X^T (X W^2 X^T)^-1 with W = diag(sigma^(k-i)), via a weighted least squares."""
    p = X.shape[1]
    w = sigma ** np.arange(p - 1, -1, -1)
    sol, *_ = np.linalg.lstsq((X * w).T, (Y * w).T, rcond=None)
    return sol.T


def rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.mark.parametrize("sigma", [0.9, 0.98])
def test_online_dmd_equals_odmd_and_batch(sigma):
    p0, updates = 12, 500
    X, Y = snapshot_stream(int(sigma * 100), p0 + updates)
    ours = OnlineDMD(N_STATE, sigma)
    np.random.seed(0)  # odmd draws a (discarded) ghost A from the global RNG in its constructor
    ref = odmd.OnlineDMD(N_STATE, weighting=sigma**2)
    ours.initialize(X[:, :p0], Y[:, :p0])
    ref.initialize(X[:, :p0], Y[:, :p0])
    err_odmd = [rel(ours.A, ref.A)]
    err_batch = [rel(ours.A, batch(X[:, :p0], Y[:, :p0], sigma))]
    err_P = [rel(ours.P, ref._P)]
    for k in range(p0, p0 + updates):
        ours.update(X[:, k], Y[:, k])
        ref.update(X[:, k], Y[:, k])
        err_odmd.append(rel(ours.A, ref.A))
        err_P.append(rel(ours.P, ref._P))
        err_batch.append(rel(ours.A, batch(X[:, :k + 1], Y[:, :k + 1], sigma)))
    assert ours.timestep == p0 + updates
    print(f"\n[dmd] sigma={sigma}: {updates} updates, max rel err vs odmd A {max(err_odmd):.2e}, "
          f"P {max(err_P):.2e}; vs discounted batch {max(err_batch):.2e}")
    assert max(err_odmd) < 1e-8
    assert max(err_P) < 1e-8
    assert max(err_batch) < 1e-8


def test_recursion_tracks_weighted_batch_and_P_definition():
    sigma = 0.95
    X, Y = snapshot_stream(3, 40)
    d = OnlineDMD(N_STATE, sigma)
    d.initialize(X[:, :6], Y[:, :6])
    for k in range(6, 40):
        d.update(X[:, k], Y[:, k])
    w = sigma ** np.arange(39, -1, -1)
    G = (X * w**2) @ X.T
    np.testing.assert_allclose(d.P, np.linalg.inv(G) / sigma**2, rtol=1e-8)
    np.testing.assert_allclose(d.A, (Y * w**2) @ X.T @ np.linalg.inv(G), rtol=1e-8)


def test_initialize_errors():
    X, Y = snapshot_stream(1, 20)
    d = OnlineDMD(N_STATE, 0.9)
    with pytest.raises(RuntimeError):
        d.update(X[:, 0], Y[:, 0])
    with pytest.raises(ValueError, match="p >= n"):
        d.initialize(X[:, :5], Y[:, :5])
    with pytest.raises(ValueError):
        d.initialize(X[:5], Y[:5])  # wrong state dimension
    with pytest.raises(ValueError):
        d.initialize(X[:, :10], Y[:, :9])  # mismatched shapes
    with pytest.raises(ValueError):
        d.initialize(X[:, 0], Y[:, 0])  # 1-D
    rank_deficient = np.outer(X[:, 0], np.ones(10))
    with pytest.raises(ValueError, match="rank"):
        d.initialize(rank_deficient, rank_deficient)
    assert not d.ready
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError):
            OnlineDMD(bad, 0.9)
    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(ValueError):
            OnlineDMD(N_STATE, bad)


def test_novice_gain_is_regression_of_u_on_x():
    plant = PlanarQuadrotor()
    rng = np.random.default_rng(42)
    p = 40
    X = rng.standard_normal((6, p)) * np.array([100, 100, 50, 50, 0.2, 0.5])[:, None]
    U = rng.uniform(-1, 1, (2, p))  # arbitrary inputs, not a linear function of x
    Y = plant.A @ X + plant.B @ U
    # unweighted batch A~ = Y X^+
    K = novice_gain(Y @ np.linalg.pinv(X), plant.A, plant.B)
    K_ls = np.linalg.lstsq(X.T, U.T, rcond=None)[0].T
    np.testing.assert_allclose(K, K_ls, rtol=1e-6, atol=1e-10 * np.abs(K_ls).max())
    # discounted: the online DMD estimate gives the discounted regression of u on x
    sigma = 0.9
    d = OnlineDMD(6, sigma)
    d.initialize(X[:, :10], Y[:, :10])
    for k in range(10, p):
        d.update(X[:, k], Y[:, k])
    w = sigma ** np.arange(p - 1, -1, -1)
    K_wls = np.linalg.lstsq((X * w).T, (U * w).T, rcond=None)[0].T
    err = rel(novice_gain(d.A, plant.A, plant.B), K_wls)
    print(f"\n[dmd] B^+(A~ - A) vs discounted regression of u on x: rel err {err:.2e}")
    assert err < 1e-6

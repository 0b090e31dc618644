"""Inverse optimal control from demonstrations.

* :func:`recover_weights` - the paper's KKT recovery (eq. 5, Jin et al. T-RO 2019):
  exact on noise-free, unsaturated demonstrations, fragile under input noise.
* :func:`fit_gain` and :func:`inverse_lqr` - the noise-robust route: least-squares gain
  on unsaturated samples, then diagonal ``(Q, R)`` whose LQR gain matches it.

Features are ``phi = [x_i^2 (6), u_j^2 (2)]``, so ``w = [diag Q, diag R]``, ordered
``[x, y, xdot, ydot, psi, psidot, u_x, u_y]``.

Scale convention. The plant splits into a vertical subsystem ``(y, ydot, u_y)`` and a
horizontal one ``(x, xdot, psi, psidot, u_x)``; the relative scale of their weights is
not identifiable from any data (the gain does not depend on it). We fix it by equal
input weights, ``w_ux = w_uy``, then normalise ``||w|| = 1`` with ``w > 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .lqr import dlqr
from .scaling import STATE_SCALE

#: Indices of the decoupled blocks: (state indices, input index).
VERTICAL = ((1, 3), 1)
HORIZONTAL = ((0, 2, 4, 5), 0)


@dataclass(frozen=True)
class KKTResult:
    """Outcome of :func:`recover_weights`.

    Attributes
    ----------
    w : ndarray, shape (8,)
        Unit-norm weights (scale convention in the module docstring).
    rank : dict
        Numerical rank of the recovery matrix of each block, ``{"vertical", "horizontal"}``.
    condition : dict
        Ratio of the largest to the second-smallest singular value of each block
        (large: the null direction is well separated).
    rows_used : int
        Stationarity rows kept (saturated rows dropped).
    """

    w: np.ndarray
    rank: dict
    condition: dict
    rows_used: int


def _check_demo(A, B, xs, us):
    xs = np.asarray(xs, dtype=float)
    us = np.asarray(us, dtype=float)
    n, m = B.shape
    if xs.ndim != 2 or xs.shape[1] != n:
        raise ValueError(f"xs must be (T+1, {n}), found {xs.shape}")
    if us.ndim != 2 or us.shape[1] != m or us.shape[0] != xs.shape[0] - 1:
        raise ValueError(f"us must be ({xs.shape[0] - 1}, {m}) for xs of {xs.shape}, found {us.shape}")
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
        raise ValueError("demonstration contains NaN or infinity")
    return xs, us


def _unsaturated_runs(u: np.ndarray, saturation: float) -> list[tuple[int, int]]:
    """Maximal runs ``[a, b)`` of consecutive steps with ``|u_k| < saturation``."""
    ok = np.abs(u) < saturation
    runs, start = [], None
    for k, good in enumerate(ok):
        if good and start is None:
            start = k
        elif not good and start is not None:
            runs.append((start, k))
            start = None
    if start is not None:
        runs.append((start, len(ok)))
    return runs


def _block_null_vector(A, B, xs, us, states, inp, saturation):
    """Null vector of the recovery matrix H [w_block; lambda_ends] = 0 of one block.

    A saturated step breaks both its stationarity row and the costate recursion through
    it (the clipped input is not the unconstrained optimum), so each maximal run of
    unsaturated steps ``[a, b)`` is its own window with its own free costate ``lambda_b``.
    Runs too short to add information (no more rows than the ``nb`` unknowns they add)
    are skipped.
    """
    s = list(states)
    Ab = A[np.ix_(s, s)]
    Bb = B[s, inp]
    nb = len(s)
    runs = [(a, b) for a, b in _unsaturated_runs(us[:, inp], saturation) if b - a > nb]
    n_unknown = nb + 1 + nb * len(runs)
    rows = []
    for j, (a, b) in enumerate(runs):
        # lambda_{k+1} = C @ unknowns, starting from the run's free lambda_b.
        C = np.zeros((nb, n_unknown))
        C[:, nb + 1 + nb * j: nb + 1 + nb * (j + 1)] = np.eye(nb)
        for k in range(b - 1, a - 1, -1):
            # stationarity at k: 2 u_k w_u + Bb^T lambda_{k+1} = 0
            row = Bb @ C
            row[nb] += 2.0 * us[k, inp]
            rows.append(row)
            # costate: lambda_k = Ab^T lambda_{k+1} + 2 diag(x_k) w_x
            C = Ab.T @ C
            C[:, :nb] += 2.0 * np.diag(xs[k, s])
    H = np.array(rows).reshape(-1, n_unknown)
    if H.shape[0] < H.shape[1]:
        raise ValueError(
            f"only {H.shape[0]} usable unsaturated rows for {H.shape[1]} unknowns; "
            "use a longer or less saturated demonstration"
        )
    H = H / np.linalg.norm(H, axis=1, keepdims=True).clip(1e-300)
    _, sv, Vt = np.linalg.svd(H)
    v = Vt[-1]
    rank = int(np.sum(sv > sv[0] * 1e-10))
    cond = float(sv[0] / sv[-2]) if sv.size > 1 else np.inf
    w = v[: nb + 1]
    if w.sum() < 0:
        w = -w
    return w, rank, cond, H.shape[0]


def recover_weights(A, B, xs, us, saturation: float = 1.0 - 1e-6) -> KKTResult:
    """KKT recovery of the feature weights from one demonstration (eq. 5).

    Parameters
    ----------
    A : ndarray, shape (6, 6)
    B : ndarray, shape (6, 2)
    xs : ndarray, shape (T+1, 6)
        States, raw units (px, px/s, rad, rad/s); must follow ``x_{k+1} = A x_k + B u_k``
        (cut a demonstration at touchdown).
    us : ndarray, shape (T, 2)
        Inputs; rows with ``|u_j| >= saturation`` violate stationarity and are dropped.

    Returns
    -------
    KKTResult
        ``w`` ordered ``[x, y, xdot, ydot, psi, psidot, u_x, u_y]``, ``||w|| = 1``.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    xs, us = _check_demo(A, B, xs, us)
    # Nondimensional coordinates z = S x: A_z = S A S^-1, B_z = S B.
    S = STATE_SCALE
    Az = A * S[:, None] / S[None, :]
    Bz = B * S[:, None]
    zs = xs * S
    w = np.zeros(8)
    ranks, conds, used = {}, {}, 0
    for name, (states, inp) in (("vertical", VERTICAL), ("horizontal", HORIZONTAL)):
        wb, rank, cond, rows = _block_null_vector(Az, Bz, zs, us, states, inp, saturation)
        # Equal input weights across blocks: divide by the block's input weight.
        if abs(wb[-1]) < 1e-300:
            raise ValueError(f"the {name} block's input weight came out zero; the demonstration "
                             "does not excite that block (it never moves along it)")
        wb = wb / wb[-1]
        w[list(states)] = wb[:-1] * S[list(states)] ** 2  # back to raw units: w_x = w_z S^2
        w[6 + inp] = 1.0
        ranks[name], conds[name], used = rank, cond, used + rows
    return KKTResult(w=w / np.linalg.norm(w), rank=ranks, condition=conds, rows_used=used)


def fit_gain(demos, saturation: float = 1.0 - 1e-6) -> np.ndarray:
    """Least-squares feedback gain ``u = K x`` over the unsaturated samples of demos.

    Each input axis is regressed on the state of its own decoupled block.

    Parameters
    ----------
    demos : list of (xs (T+1, 6), us (T, 2))

    Returns
    -------
    K : ndarray, shape (2, 6)
    """
    X = np.vstack([np.asarray(xs, float)[:-1] for xs, _ in demos])
    U = np.vstack([np.asarray(us, float) for _, us in demos])
    K = np.zeros((2, 6))
    for states, inp in (VERTICAL, HORIZONTAL):
        keep = np.abs(U[:, inp]) < saturation
        s = list(states)
        if keep.sum() < len(s):
            raise ValueError(f"too few unsaturated samples for input {inp}: {int(keep.sum())}")
        Z = X[np.ix_(keep, s)] * STATE_SCALE[s]
        coef, *_ = np.linalg.lstsq(Z, U[keep, inp], rcond=None)
        K[inp, s] = coef * STATE_SCALE[s]
    return K


def inverse_lqr(A, B, K_target, q0=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Diagonal ``Q`` (with ``R = I``) whose LQR gain best matches ``K_target``.

    The mismatch is measured in nondimensional units, block by block. Several starting
    points are tried; the best fit wins.

    Returns
    -------
    Q : ndarray, shape (6, 6)
    R : ndarray, shape (2, 2)
    info : dict
        ``gain_error``: relative Frobenius error of the fitted gain (nondimensional).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    K_target = np.asarray(K_target, float)
    S = STATE_SCALE
    Kt = K_target / S
    R = np.eye(2)

    def gain(logq):
        return dlqr(A, B, np.diag(np.exp(logq)), R)

    def residual(logq):
        try:
            return ((gain(logq) / S - Kt) / np.linalg.norm(Kt)).ravel()
        except (np.linalg.LinAlgError, ValueError):
            return np.full(Kt.size, 1e3)

    starts = [np.log(S**2 * 1e-1), np.log(S**2), np.log(S**2 * 10)]
    if q0 is not None:
        starts.insert(0, np.log(np.asarray(q0, float)))
    best = None
    for s0 in starts:
        sol = least_squares(residual, s0, method="trf", x_scale=1.0, max_nfev=400)
        if best is None or sol.cost < best.cost:
            best = sol
    Q = np.diag(np.exp(best.x))
    err = float(np.linalg.norm(gain(best.x) / S - Kt) / np.linalg.norm(Kt))
    return Q, R, {"gain_error": err, "nfev": int(best.nfev)}

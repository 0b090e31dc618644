"""Finite-horizon arbitration loss (eqs. 16-17) in closed form.

``L_theta(x) = x^T P x`` with ``P = sum_{i=0}^{N} (Phi^T)^i M Phi^i``,
``Phi = A + B K_s``, ``K_s = theta K_n + (1 - theta) K_e`` and
``M = Q + K_s^T R K_s + alpha (1 - theta)^2 K_e^T R K_e``.

Rather than forming ``P``, the predicted states ``x_i = Phi^i x`` for ``i = 0..N`` are
built by doubling (``[X, Phi^(2^j) X]``), all modes at once in stacked arrays: about
``2 log2(N)`` small batched products instead of ``N`` per mode. A destabilising gain
makes the sum overflow; the result is then ``+inf``, never NaN.
"""

from __future__ import annotations

import numpy as np


def _shared_gains(K_e: np.ndarray, K_n: np.ndarray, thetas: np.ndarray) -> np.ndarray:
    t = thetas[:, None, None]
    return t * K_n[None] + (1.0 - t) * K_e[None]  # (modes, m, n)


def doubling_plan(N: int) -> list[tuple[slice, slice, bool]]:
    """Column slices of the doubling rollout of ``N + 1`` states: (source, target, square after).

    Step j writes ``Phi^(2^j) X[:, :, src]`` into ``X[:, :, dst]``; the power is squared after
    every step but the last.
    """
    plan, filled, length = [], 1, N + 1
    while filled < length:
        take = min(filled, length - filled)
        plan.append((slice(0, take), slice(filled, filled + take), filled + take < length))
        filled += take
    return plan


def stacked_horizon_loss(x: np.ndarray, Phi: np.ndarray, M: np.ndarray, N: int,
                         out: np.ndarray | None = None,
                         plan: list[tuple[slice, slice, bool]] | None = None) -> np.ndarray:
    """``sum_{i=0}^{N} x_i^T M_q x_i`` with ``x_i = Phi_q^i x``, for each stacked mode q.

    Parameters
    ----------
    x : ndarray, shape (n,) or (modes, n)
        Initial state, shared by all stacked modes or one per mode.
    Phi, M : ndarray, shape (modes, n, n)
    N : int
        Horizon; the sum has ``N + 1`` terms.
    out : ndarray, shape (modes, n, N + 1), optional
        Work buffer for the predicted states (saves an allocation per call).
    plan : list, optional
        :func:`doubling_plan` ``(N)``, precomputed by callers that repeat N.

    Returns
    -------
    ndarray, shape (modes,)
        Non-negative losses; ``inf`` where the prediction overflowed.
    """
    modes, n, _ = Phi.shape
    X = out if out is not None else np.empty((modes, n, N + 1))
    if X.shape != (modes, n, N + 1):
        raise ValueError(f"out must be {(modes, n, N + 1)}, found {X.shape}")
    X[:, :, 0] = x
    power = Phi
    with np.errstate(over="ignore", invalid="ignore"):
        for src, dst, square in plan if plan is not None else doubling_plan(N):
            np.matmul(power, X[:, :, src], out=X[:, :, dst])
            if square:
                power = power @ power
        loss = np.vecdot((M @ X).reshape(modes, -1), X.reshape(modes, -1))
    loss[~(loss < np.inf)] = np.inf  # overflow gives inf or NaN: both mean "unbounded"
    return loss


def horizon_loss(x: np.ndarray, A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                 K_e: np.ndarray, K_n: np.ndarray, theta: float, alpha: float, N: int) -> float:
    """Loss ``L_theta^[t, t+N]`` of eq. (16) for one mode.

    Parameters
    ----------
    x : ndarray, shape (6,)
        Current state.
    A, B : ndarray, shapes (6, 6), (6, 2)
    Q, R : ndarray, shapes (6, 6), (2, 2)
        Expert objective.
    K_e, K_n : ndarray, shape (2, 6)
        Expert gain and current novice estimate (``u = K x``).
    theta : float
        Human authority in [0, 1].
    alpha : float
        Penalty on assistance (paper: 10).
    N : int
        Horizon in steps (paper: 200).
    """
    thetas = np.array([float(theta)])
    Ks = _shared_gains(np.asarray(K_e, float), np.asarray(K_n, float), thetas)
    Phi = A[None] + B[None] @ Ks
    KeRKe = K_e.T @ R @ K_e
    M = Q[None] + np.swapaxes(Ks, 1, 2) @ R[None] @ Ks + alpha * (1 - thetas[:, None, None]) ** 2 * KeRKe
    return float(stacked_horizon_loss(np.asarray(x, float), Phi, M, int(N))[0])


class ModeLosses:
    """Losses of all modes for a fixed plant, objective and expert; only K_n varies.

    Modes whose ``theta == 0`` do not depend on the novice: their ``P`` is computed once
    at construction and evaluated as ``x^T P x``.

    Parameters
    ----------
    A, B, Q, R, K_e : ndarray
        As in :func:`horizon_loss`.
    thetas : sequence of float
        Authority of each mode.
    alpha : float
    N : int
    """

    def __init__(self, A, B, Q, R, K_e, thetas, alpha: float, N: int) -> None:
        self.A, self.B, self.Q, self.R, self.K_e = (np.asarray(a, float) for a in (A, B, Q, R, K_e))
        self.thetas = np.asarray(thetas, dtype=float)
        self.alpha, self.N = float(alpha), int(N)
        self._varying = np.flatnonzero(self.thetas != 0.0)
        self._fixed = np.flatnonzero(self.thetas == 0.0)
        t = self.thetas[self._varying][:, None, None]
        self._t = t
        self._Q_pen = self.Q + self.alpha * (1 - t) ** 2 * (self.K_e.T @ self.R @ self.K_e)[None]
        self._Ke_part = (1 - t) * self.K_e[None]
        self._buffer = np.empty((self._varying.size, self.A.shape[0], self.N + 1))
        self._plan = doubling_plan(self.N)
        # Controllers with equal keys can share one batched evaluation (:meth:`many`).
        self.key = (self.A.tobytes(), self.B.tobytes(), self.Q.tobytes(), self.R.tobytes(),
                    self.K_e.tobytes(), self.thetas.tobytes(), self.alpha, self.N)
        if self._fixed.size:
            # theta = 0: P = sum (Phi_e^T)^i M_e Phi_e^i, by doubling on matrices.
            Phi = self.A + self.B @ self.K_e
            M = self.Q + (1 + self.alpha) * self.K_e.T @ self.R @ self.K_e
            self._P_fixed = _power_sum(Phi, M, self.N + 1)

    def __call__(self, x: np.ndarray, K_n: np.ndarray) -> np.ndarray:
        """Losses of every mode, shape (modes,), in the order of ``thetas``."""
        out = np.empty(self.thetas.size)
        if self._varying.size:
            Ks = self._t * K_n + self._Ke_part
            Phi = self.A + self.B @ Ks
            M = (self._Q_pen + np.swapaxes(Ks, 1, 2) @ (self.R @ Ks))
            out[self._varying] = stacked_horizon_loss(x, Phi, M, self.N, self._buffer, self._plan)
        if self._fixed.size:
            out[self._fixed] = x @ self._P_fixed @ x
        return out

    def many(self, xs: np.ndarray, K_ns: np.ndarray) -> np.ndarray:
        """Losses of every mode for S states and gains at once (one stacked evaluation).

        Parameters
        ----------
        xs : ndarray, shape (S, n)
        K_ns : ndarray, shape (S, m, n)

        Returns
        -------
        ndarray, shape (S, modes)
            Row s equals ``self(xs[s], K_ns[s])``.
        """
        xs, K_ns = np.asarray(xs, float), np.asarray(K_ns, float)
        S, n = xs.shape
        out = np.empty((S, self.thetas.size))
        V = self._varying.size
        if V:
            m = self.K_e.shape[0]
            Ks = (self._t[None] * K_ns[:, None] + self._Ke_part[None]).reshape(S * V, m, n)
            Phi = self.A + self.B @ Ks
            M = np.tile(self._Q_pen, (S, 1, 1)) + np.swapaxes(Ks, 1, 2) @ (self.R @ Ks)
            buffer = np.empty((S * V, n, self.N + 1))
            losses = stacked_horizon_loss(np.repeat(xs, V, axis=0), Phi, M, self.N, buffer, self._plan)
            out[:, self._varying] = losses.reshape(S, V)
        if self._fixed.size:
            out[:, self._fixed] = np.einsum("si,ij,sj->s", xs, self._P_fixed, xs)[:, None]
        return out


def _power_sum(Phi: np.ndarray, M: np.ndarray, terms: int) -> np.ndarray:
    """``sum_{i=0}^{terms-1} (Phi^T)^i M Phi^i`` by binary doubling (for a stable Phi)."""
    n = Phi.shape[0]
    total = np.zeros((n, n))
    acc = np.eye(n)  # Phi^(terms already summed)
    S, Pw = M.copy(), Phi.copy()  # S = sum of 2^j terms, Pw = Phi^(2^j)
    with np.errstate(over="ignore", invalid="ignore"):
        while terms:
            if terms & 1:
                total = total + acc.T @ S @ acc
                acc = acc @ Pw
            terms >>= 1
            if terms:
                S = S + Pw.T @ S @ Pw
                Pw = Pw @ Pw
    return np.where(np.isfinite(total), total, np.inf)

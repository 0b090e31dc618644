"""Linear predictions of the closed loop and their quadratic costs, by binary doubling.

``x_i = Phi^i x`` for ``i = 0..N`` in ``log2 N`` batched products (:func:`rollout`), the
quadratic loss of eq. (16) over stacked modes (:func:`stacked_horizon_loss`) and the matrix
power sum ``sum_i (Phi^T)^i M Phi^i`` (:func:`power_sum`) that the losses of
:mod:`core.loss` are built from.
"""

from __future__ import annotations

import numpy as np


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


def rollout(x: np.ndarray, Phi: np.ndarray, N: int, out: np.ndarray,
            plan: list[tuple[slice, slice, bool]]) -> list[np.ndarray]:
    """Predicted states ``X[q, :, i] = Phi_q^i x_q`` (i = 0..N) by doubling, written into ``out``.

    Parameters
    ----------
    x : ndarray, shape (n,) or (modes, n)
    Phi : ndarray, shape (modes, n, n)
    N : int
    out : ndarray, shape (modes, n, N + 1)
    plan : :func:`doubling_plan` ``(N)``

    Returns
    -------
    list of ndarray, shape (modes, n, n)
        The powers ``Phi^(2^j)`` for ``j = 0, 1, ...`` that the doubling formed.
    """
    out[:, :, 0] = x
    powers = [Phi]
    with np.errstate(over="ignore", invalid="ignore"):
        for src, dst, square in plan:
            np.matmul(powers[-1], out[:, :, src], out=out[:, :, dst])
            if square:
                powers.append(powers[-1] @ powers[-1])
    return powers


def finite_or_inf(loss: np.ndarray) -> np.ndarray:
    loss[~(loss < np.inf)] = np.inf  # overflow gives inf or NaN: both mean "unbounded"
    return loss


def stacked_horizon_loss(x: np.ndarray, Phi: np.ndarray, M: np.ndarray, N: int,
                         out: np.ndarray | None = None,
                         plan: list[tuple[slice, slice, bool]] | None = None,
                         product_out: np.ndarray | None = None) -> np.ndarray:
    """Quadratic loss ``sum_{i=0}^{N} x_i^T M_q x_i`` with ``x_i = Phi_q^i x``, per stacked mode q.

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
    product_out : ndarray, shape (modes, n, N + 1), optional
        Work buffer for ``M X``.

    Returns
    -------
    ndarray, shape (modes,)
        Non-negative losses; ``inf`` where the prediction overflowed.
    """
    modes, n, _ = Phi.shape
    X = out if out is not None else np.empty((modes, n, N + 1))
    if X.shape != (modes, n, N + 1):
        raise ValueError(f"out must be {(modes, n, N + 1)}, found {X.shape}")
    rollout(x, Phi, N, X, plan if plan is not None else doubling_plan(N))
    with np.errstate(over="ignore", invalid="ignore"):
        MX = M @ X if product_out is None else np.matmul(M, X, out=product_out)
        loss = np.vecdot(MX.reshape(modes, -1), X.reshape(modes, -1))
    return finite_or_inf(loss)


def power_sum(Phi: np.ndarray, M: np.ndarray, terms: int) -> np.ndarray:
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

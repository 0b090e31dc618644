"""Compiled kernel of the task-aware arbitration loss (:class:`core.loss.TaskModeLosses`).

Each mode's prediction ``x_i = Phi^i x`` is rolled out to its first step with ``y <= 0`` and
charged by the trial's own rule: the touchdown rule and the after-touchdown charge are the
plant's and the metrics' own functions (:func:`core.plant.touchdown_rule`,
:func:`core.metrics.after_touchdown_step_cost`), compiled here, not copied.
"""

from __future__ import annotations

import numba
import numpy as np

from .metrics import after_touchdown_step_cost
from .plant import touchdown_rule

Y = 1  # index of the height in the state vector

_rule = numba.njit(cache=True)(touchdown_rule)
_after = numba.njit(cache=True)(after_touchdown_step_cost)


#: Compiled with reassociation and FMA contraction allowed, but IEEE inf and NaN kept: an
#: overflowing prediction must still come out as +inf.
_FAST = {"reassoc", "contract"}


@numba.njit(cache=True, fastmath=_FAST)
def _quad(P, x):  # pragma: no cover - compiled
    """``x^T P x`` for a small dense P (explicit loops: a BLAS call costs more at n = 6)."""
    n = x.shape[0]
    total = 0.0
    for a in range(n):
        acc = 0.0
        for b in range(n):
            acc += P[a, b] * x[b]
        total += x[a] * acc
    return total


@numba.njit(cache=True, fastmath=_FAST)
def _contact_charge(x, prefix, c, N, c_start, Q, limits):  # pragma: no cover - compiled
    """The trial-cost rule on a prediction that reached the ground at step c with state x
    (its y is set to 0 here): the sum before it, the contact state's cost, and the rest of the
    horizon charged as a trial charges the steps after its touchdown."""
    x[Y] = 0.0
    speed = -x[3] if x[3] < 0.0 else 0.0
    _, _, forfeit = _rule(speed, abs(x[4]), abs(x[0]), limits[0], limits[1], limits[2], limits[3])
    c_contact = _quad(Q, x)
    return prefix + c_contact + (N - c) * _after(c_contact, c_start, forfeit)


@numba.njit(cache=True, fastmath=_FAST)
def _expert_loss(x0, c_start, N, E_powers, E_heights, E_prefix, Q, limits, x):  # pragma: no cover
    """theta = 0 from the precomputed powers: the first ``y_i = e_y^T Phi_e^i x0 <= 0``, the
    prefix ``x0^T P_c x0``, the contact state ``Phi_e^c x0``."""
    n = x0.shape[0]
    c = N + 1
    for i in range(1, N + 1):
        h = 0.0
        for b in range(n):
            h += E_heights[i, b] * x0[b]
        if h <= 0.0:
            c = i
            break
    total = _quad(E_prefix[c], x0)
    if c <= N:
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += E_powers[c, a, b] * x0[b]
            x[a] = acc
        total = _contact_charge(x, total, c, N, c_start, Q, limits)
    return total


@numba.njit(cache=True, fastmath=_FAST)
def _rolled_out_loss(x0, c_start, Phi, M, N, Q, limits, x, x_next, G):  # pragma: no cover
    """One prediction rolled out to its first ``y <= 0`` (or N + 1 states); the step costs as
    ``sum_i x_i^T M x_i = <M, sum_i x_i x_i^T>`` (the upper triangle of the sum is accumulated:
    21 products a step instead of 42)."""
    n = x0.shape[0]
    for a in range(n):
        x[a] = x0[a]
        for b in range(n):
            G[a, b] = 0.0
    c = N + 1
    for i in range(N + 1):
        if i > 0 and x[Y] <= 0.0:
            c = i
            break
        for a in range(n):
            xa = x[a]
            for b in range(a, n):
                G[a, b] += xa * x[b]
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += Phi[a, b] * x[b]
            x_next[a] = acc
        for a in range(n):
            x[a] = x_next[a]
    total = 0.0
    for a in range(n):
        total += M[a, a] * G[a, a]
        for b in range(a + 1, n):
            total += 2.0 * M[a, b] * G[a, b]
    if c <= N:
        total = _contact_charge(x, total, c, N, c_start, Q, limits)
    return total


@numba.njit(cache=True, fastmath=_FAST)
def task_losses(xs, K_ns, c_starts, thetas, A, B, Q, R, K_e, KeRKe, alpha, N,
                 E_powers, E_heights, E_prefix, limits, out):  # pragma: no cover - compiled
    """Every state's every mode (:meth:`core.loss.TaskModeLosses.many`), written into out (S, modes).

    Parameters
    ----------
    xs : ndarray, shape (S, n)
    K_ns : ndarray, shape (S, m, n)
    c_starts : ndarray, shape (S,)
        ``x0^T Q x0`` of each trial.
    thetas : ndarray, shape (modes,)
    A, B, Q, R, K_e : ndarray
        Plant, objective and expert gain; ``KeRKe = K_e^T R K_e``.
    alpha : float
    N : int
    E_powers, E_heights, E_prefix : ndarray, shapes (N + 1, n, n), (N + 1, n), (N + 2, n, n)
        ``Phi_e^i``, ``e_y^T Phi_e^i`` and ``sum_{i<c} (Phi_e^T)^i M_e Phi_e^i`` of the expert.
    limits : ndarray, shape (4,)
        Max landing speed, soft landing speed, max tilt, pad half width.
    out : ndarray, shape (S, modes)
    """
    S, n = xs.shape
    m = K_e.shape[0]
    Ks = np.empty((m, n))
    RKs = np.empty((m, n))
    Phi = np.empty((n, n))
    M = np.empty((n, n))
    G = np.empty((n, n))
    x = np.empty(n)
    x_next = np.empty(n)
    for s in range(S):
        for q in range(thetas.size):
            theta = thetas[q]
            if theta == 0.0:
                total = _expert_loss(xs[s], c_starts[s], N, E_powers, E_heights, E_prefix, Q, limits, x)
            else:
                # K_s = theta K_n + (1 - theta) K_e, Phi = A + B K_s,
                # M = Q + K_s^T R K_s + alpha (1 - theta)^2 K_e^T R K_e.
                pen = alpha * (1.0 - theta) ** 2
                for a in range(m):
                    for b in range(n):
                        Ks[a, b] = theta * K_ns[s, a, b] + (1.0 - theta) * K_e[a, b]
                for a in range(m):
                    for b in range(n):
                        acc = 0.0
                        for j in range(m):
                            acc += R[a, j] * Ks[j, b]
                        RKs[a, b] = acc
                for a in range(n):
                    for b in range(n):
                        phi, mm = A[a, b], Q[a, b] + pen * KeRKe[a, b]
                        for j in range(m):
                            phi += B[a, j] * Ks[j, b]
                            mm += Ks[j, a] * RKs[j, b]
                        Phi[a, b], M[a, b] = phi, mm
                total = _rolled_out_loss(xs[s], c_starts[s], Phi, M, N, Q, limits, x, x_next, G)
            out[s, q] = total if total < np.inf else np.inf  # NaN (inf - inf) means unbounded too

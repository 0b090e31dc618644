"""Compiled kernel of the saturated prediction and the recoverability test (:mod:`core.saturated_loss`).

Each mode's prediction is the plant itself, step by step: the shared input
``u = clip(theta clip(K_n x) + (1 - theta) clip(K_e x))``, ``x <- A x + B u``, the walls and
the ceiling (:func:`core.plant.domain_rule`), up to the first ``y <= 0``, which is judged by
the touchdown rule and charged by the trial's rule (:func:`core.plant.touchdown_rule`,
:func:`core.metrics.after_touchdown_step_cost`, through :mod:`core.loss_kernel`). From the
prediction's state after the mode's commitment the expert alone (``u = clip(K_e x)``) rolls
on: the mode is recoverable if that rollout lands.

Layout: every (session, mode) pair is a *lane*; a step advances all lanes in one loop over
the lane index, the innermost and contiguous dimension of the work arrays, so that the
compiler vectorises it (4 lanes an AVX2 instruction). A lane that has touched down is
frozen at its contact state (its steps no longer count), so no lane needs a branch of its
own. The plant has n = 6 states and m = 2 inputs; the step is written out for those sizes
(the caller checks the shapes). The walls and the ceiling are :func:`core.plant.domain_rule`
written with min/max and selects, which the compiler vectorises; a test checks the kernel
against the plant's own ``step``.
"""

from __future__ import annotations

import numba
import numpy as np

from .loss_kernel import _FAST, _contact_charge, _rule

#: Lanes a compiled loop handles at once: a compile-time constant, so that the rows of a
#: work block lie a known distance apart and the compiler vectorises without runtime
#: aliasing checks.
LANES = 16
#: Rows of a prediction block (each LANES values): the state, the sum of the step costs,
#: the steps taken, the novice gain (row-major 2 x 6), theta, the penalty alpha (1 - theta)^2,
#: the state after the commitment, the commitment (steps).
X, COST, STEPS, KN, THETA, PEN, XL, LOOK, ROWS = 0, 6, 7, 8, 20, 21, 22, 28, 29
#: Rows of an expert block: the state, the steps taken, the budget (steps).
E_STEPS, E_BUDGET, E_ROWS = 6, 7, 8


@numba.njit(cache=True, fastmath=_FAST)
def _predict(P, n, N, A, B, K_e, Q, R, bounds):  # pragma: no cover - compiled
    """Roll the first n (<= LANES) lanes of block P out N + 1 steps (or to their touchdowns), in place.

    On return rows X..X+5 hold each lane's last state (its contact state, y <= 0, if it
    touched down), COST the sum of its step costs, STEPS the steps taken (its touchdown step
    c, else N + 1), XL its state after LOOK steps (if it got that far).
    """
    Ln = LANES
    # The planar quadrotor's A and B are zero outside this pattern (checked by the caller).
    a00, a02, a04, a05, a11, a13 = A[0, 0], A[0, 2], A[0, 4], A[0, 5], A[1, 1], A[1, 3]
    a22, a24, a25, a33, a44, a45, a55 = A[2, 2], A[2, 4], A[2, 5], A[3, 3], A[4, 4], A[4, 5], A[5, 5]
    b00, b11, b20, b31, b40, b50 = B[0, 0], B[1, 1], B[2, 0], B[3, 1], B[4, 0], B[5, 0]
    k00, k01, k02, k03, k04, k05 = K_e[0, 0], K_e[0, 1], K_e[0, 2], K_e[0, 3], K_e[0, 4], K_e[0, 5]
    k10, k11, k12, k13, k14, k15 = K_e[1, 0], K_e[1, 1], K_e[1, 2], K_e[1, 3], K_e[1, 4], K_e[1, 5]
    # x^T Q x and u^T R u of the diagonal Q, R of eq. (4)'s features (checked by the caller).
    q0, q1, q2, q3, q4, q5, r0, r1 = Q[0, 0], Q[1, 1], Q[2, 2], Q[3, 3], Q[4, 4], Q[5, 5], R[0, 0], R[1, 1]
    x_lo, x_hi, y_hi, m = bounds[0], bounds[1], bounds[2], bounds[3]
    for i in range(N + 1):
        if i % 16 == 0 and i > 0:  # stop once every lane has touched down (frozen lanes keep)
            going = False
            for l in range(n):
                going = going or P[(X + 1) * Ln + l] > 0.0
            if not going:
                return
        for l in range(n):
            if P[LOOK * Ln + l] == i:  # the state after the commitment
                for a in range(6):
                    P[(XL + a) * Ln + l] = P[(X + a) * Ln + l]
        first = i == 0
        for l in range(n):
            x0, x1, x2 = P[X * Ln + l], P[(X + 1) * Ln + l], P[(X + 2) * Ln + l]
            x3, x4, x5 = P[(X + 3) * Ln + l], P[(X + 4) * Ln + l], P[(X + 5) * Ln + l]
            live = x1 > 0.0 or first  # touched down: frozen (the first step is always taken)
            h0 = (P[KN * Ln + l] * x0 + P[(KN + 1) * Ln + l] * x1 + P[(KN + 2) * Ln + l] * x2
                  + P[(KN + 3) * Ln + l] * x3 + P[(KN + 4) * Ln + l] * x4 + P[(KN + 5) * Ln + l] * x5)
            h1 = (P[(KN + 6) * Ln + l] * x0 + P[(KN + 7) * Ln + l] * x1 + P[(KN + 8) * Ln + l] * x2
                  + P[(KN + 9) * Ln + l] * x3 + P[(KN + 10) * Ln + l] * x4 + P[(KN + 11) * Ln + l] * x5)
            e0 = k00 * x0 + k01 * x1 + k02 * x2 + k03 * x3 + k04 * x4 + k05 * x5
            e1 = k10 * x0 + k11 * x1 + k12 * x2 + k13 * x3 + k14 * x4 + k15 * x5
            h0, h1 = min(max(h0, -m), m), min(max(h1, -m), m)
            e0, e1 = min(max(e0, -m), m), min(max(e1, -m), m)
            t = P[THETA * Ln + l]
            u0 = min(max(t * h0 + (1.0 - t) * e0, -m), m)
            u1 = min(max(t * h1 + (1.0 - t) * e1, -m), m)
            cost = (q0 * x0 * x0 + q1 * x1 * x1 + q2 * x2 * x2 + q3 * x3 * x3 + q4 * x4 * x4 + q5 * x5 * x5
                    + r0 * u0 * u0 + r1 * u1 * u1 + P[PEN * Ln + l] * (r0 * e0 * e0 + r1 * e1 * e1))
            P[COST * Ln + l] += cost if live else 0.0
            P[STEPS * Ln + l] += 1.0 if live else 0.0
            n0 = a00 * x0 + a02 * x2 + a04 * x4 + a05 * x5 + b00 * u0
            n1 = a11 * x1 + a13 * x3 + b11 * u1
            n2 = a22 * x2 + a24 * x4 + a25 * x5 + b20 * u0
            n3 = a33 * x3 + b31 * u1
            n4 = a44 * x4 + a45 * x5 + b40 * u0
            n5 = a55 * x5 + b50 * u0
            # core.plant.domain_rule (walls, then the ceiling) with min/max and selects.
            n2 = 0.0 if (n0 < x_lo or n0 > x_hi) else n2
            n0 = min(max(n0, x_lo), x_hi)
            n3 = min(n3, 0.0) if n1 > y_hi else n3
            n1 = min(n1, y_hi)
            P[X * Ln + l] = n0 if live else x0
            P[(X + 1) * Ln + l] = n1 if live else x1
            P[(X + 2) * Ln + l] = n2 if live else x2
            P[(X + 3) * Ln + l] = n3 if live else x3
            P[(X + 4) * Ln + l] = n4 if live else x4
            P[(X + 5) * Ln + l] = n5 if live else x5


@numba.njit(cache=True, fastmath=_FAST)
def _expert(E, n, H, A, B, K_e, bounds):  # pragma: no cover - compiled
    """The expert alone, ``u = clip(K_e x)``, from each of the first n lanes' states of block E for at most
    its budget (<= H) steps or to its touchdown, in place; E_STEPS counts the steps taken."""
    Ln = LANES
    # The planar quadrotor's A and B are zero outside this pattern (checked by the caller).
    a00, a02, a04, a05, a11, a13 = A[0, 0], A[0, 2], A[0, 4], A[0, 5], A[1, 1], A[1, 3]
    a22, a24, a25, a33, a44, a45, a55 = A[2, 2], A[2, 4], A[2, 5], A[3, 3], A[4, 4], A[4, 5], A[5, 5]
    b00, b11, b20, b31, b40, b50 = B[0, 0], B[1, 1], B[2, 0], B[3, 1], B[4, 0], B[5, 0]
    k00, k01, k02, k03, k04, k05 = K_e[0, 0], K_e[0, 1], K_e[0, 2], K_e[0, 3], K_e[0, 4], K_e[0, 5]
    k10, k11, k12, k13, k14, k15 = K_e[1, 0], K_e[1, 1], K_e[1, 2], K_e[1, 3], K_e[1, 4], K_e[1, 5]
    x_lo, x_hi, y_hi, m = bounds[0], bounds[1], bounds[2], bounds[3]
    for j in range(H):
        if j % 16 == 0:  # stop once every lane has touched down or used its budget
            going = False
            for l in range(n):
                going = going or (E[(X + 1) * Ln + l] > 0.0 and j < E[E_BUDGET * Ln + l])
            if not going:
                return
        for l in range(n):
            x0, x1, x2 = E[X * Ln + l], E[(X + 1) * Ln + l], E[(X + 2) * Ln + l]
            x3, x4, x5 = E[(X + 3) * Ln + l], E[(X + 4) * Ln + l], E[(X + 5) * Ln + l]
            live = x1 > 0.0 and j < E[E_BUDGET * Ln + l]
            u0 = min(max(k00 * x0 + k01 * x1 + k02 * x2 + k03 * x3 + k04 * x4 + k05 * x5, -m), m)
            u1 = min(max(k10 * x0 + k11 * x1 + k12 * x2 + k13 * x3 + k14 * x4 + k15 * x5, -m), m)
            E[E_STEPS * Ln + l] += 1.0 if live else 0.0
            n0 = a00 * x0 + a02 * x2 + a04 * x4 + a05 * x5 + b00 * u0
            n1 = a11 * x1 + a13 * x3 + b11 * u1
            n2 = a22 * x2 + a24 * x4 + a25 * x5 + b20 * u0
            n3 = a33 * x3 + b31 * u1
            n4 = a44 * x4 + a45 * x5 + b40 * u0
            n5 = a55 * x5 + b50 * u0
            n2 = 0.0 if (n0 < x_lo or n0 > x_hi) else n2
            n0 = min(max(n0, x_lo), x_hi)
            n3 = min(n3, 0.0) if n1 > y_hi else n3
            n1 = min(n1, y_hi)
            E[X * Ln + l] = n0 if live else x0
            E[(X + 1) * Ln + l] = n1 if live else x1
            E[(X + 2) * Ln + l] = n2 if live else x2
            E[(X + 3) * Ln + l] = n3 if live else x3
            E[(X + 4) * Ln + l] = n4 if live else x4
            E[(X + 5) * Ln + l] = n5 if live else x5


@numba.njit(cache=True, fastmath=_FAST)
def _landed(x, limits):  # pragma: no cover - compiled
    """The touchdown rule's verdict on a contact state x."""
    speed = -x[3] if x[3] < 0.0 else 0.0
    _, landed, _ = _rule(speed, abs(x[4]), abs(x[0]), limits[0], limits[1], limits[2], limits[3])
    return landed


@numba.njit(cache=True, fastmath=_FAST)
def saturated_losses(xs, K_ns, c_starts, looks, budgets, thetas, A, B, Q, R, K_e, alpha, N, test,
                     limits, bounds, out, recoverable):  # pragma: no cover - compiled
    """Every state's every mode (:meth:`core.saturated_loss.SaturatedModeLosses.evaluate`).

    Parameters
    ----------
    xs : ndarray, shape (S, 6)
    K_ns : ndarray, shape (S, 2, 6)
    c_starts : ndarray, shape (S,)
        ``x0^T Q x0`` of each trial.
    looks : ndarray of int64, shape (S, modes)
        Steps each mode keeps the shared input before the expert may take over, in [0, N].
    budgets : ndarray of int64, shape (S, modes)
        Steps the expert is given to land after each mode's commitment (>= 0).
    thetas : ndarray, shape (modes,)
    A, B, Q, R, K_e : ndarray
        Plant (zero outside the planar quadrotor's pattern), objective (diagonal) and expert gain.
    alpha : float
    N : int
        Prediction horizon, steps.
    test : bool
        Whether to run the recoverability test (False: every mode recoverable).
    limits : ndarray, shape (4,)
        Max landing speed, soft landing speed, max tilt, pad half width.
    bounds : ndarray, shape (4,)
        Left wall, right wall, ceiling, input bound (the ground is y = 0).
    out : ndarray, shape (S, modes)
        The losses, written here.
    recoverable : ndarray, shape (S, modes)
        1.0 where the mode is recoverable, else 0.0, written here.
    """
    S, V = xs.shape[0], thetas.size
    n_lanes = S * V
    Ln = LANES
    P = np.empty(ROWS * Ln)
    E = np.empty(E_ROWS * Ln)
    x = np.empty(6)
    # The expert rollouts still to run, gathered over all prediction blocks and then run in
    # full blocks: each one's start state, budget and lane.
    todo_x = np.empty((n_lanes, 6))
    todo_b = np.empty(n_lanes, dtype=np.int64)
    todo_lane = np.empty(n_lanes, dtype=np.int64)
    n_todo = 0
    for first in range(0, n_lanes, Ln):  # one block of LANES lanes (the last padded with lane 0)
        P[:] = 0.0
        for l in range(Ln):
            lane = first + l if first + l < n_lanes else 0
            s, q = lane // V, lane % V
            theta = thetas[q]
            for a in range(6):
                P[(X + a) * Ln + l] = xs[s, a]
                P[(XL + a) * Ln + l] = xs[s, a]
            for j in range(2):
                for b in range(6):
                    P[(KN + 6 * j + b) * Ln + l] = K_ns[s, j, b]
            P[THETA * Ln + l] = theta
            P[PEN * Ln + l] = alpha * (1.0 - theta) ** 2
            P[LOOK * Ln + l] = looks[s, q]
        used = min(Ln, n_lanes - first)
        _predict(P, used, N, A, B, K_e, Q, R, bounds)
        for l in range(used):
            lane = first + l
            s, q = lane // V, lane % V
            c = int(P[STEPS * Ln + l])
            total = P[COST * Ln + l]
            for a in range(6):
                x[a] = P[(X + a) * Ln + l]
            if c <= N:  # touched down at step c: the trial's rule charges the rest of the horizon
                total = _contact_charge(x, total, c, N, c_starts[s], Q, limits)
            out[s, q] = total if total < np.inf else np.inf
            recoverable[s, q] = 1.0
            if not test:
                continue
            look = looks[s, q]
            if c <= look:  # touched down within the commitment: judged by that touchdown
                recoverable[s, q] = 1.0 if _landed(x, limits) else 0.0
                continue
            b = budgets[s, q]
            if thetas[q] == 0.0 and look >= 1:
                # The expert's own mode: the prediction past the commitment *is* the expert's
                # rollout (the same input, clip(K_e x), and plant), so it is not run twice.
                if c <= N:  # it touched down c - look steps after the commitment
                    recoverable[s, q] = 1.0 if (c - look <= b and _landed(x, limits)) else 0.0
                    continue
                b -= N + 1 - look  # still flying after the horizon: the rest from there
                if b <= 0:
                    recoverable[s, q] = 0.0
                    continue
            else:
                for a in range(6):
                    x[a] = P[(XL + a) * Ln + l]
            if b <= 0:  # no step left to land in
                recoverable[s, q] = 0.0 if x[1] > 0.0 else (1.0 if _landed(x, limits) else 0.0)
                continue
            todo_x[n_todo] = x
            todo_b[n_todo] = b
            todo_lane[n_todo] = lane
            n_todo += 1
    # The expert alone from each gathered state, LANES at a time (the last block padded).
    for first in range(0, n_todo, Ln):
        E[:] = 0.0
        used = min(Ln, n_todo - first)
        H = 0
        for l in range(used):
            for a in range(6):
                E[(X + a) * Ln + l] = todo_x[first + l, a]
            E[E_BUDGET * Ln + l] = todo_b[first + l]
            H = max(H, todo_b[first + l])
        _expert(E, used, H, A, B, K_e, bounds)
        for l in range(used):
            lane = todo_lane[first + l]
            for a in range(6):
                x[a] = E[(X + a) * Ln + l]
            recoverable[lane // V, lane % V] = 1.0 if (x[1] <= 0.0 and _landed(x, limits)) else 0.0

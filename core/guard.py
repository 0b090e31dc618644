"""The hybrid guard's rule (eq. 19 with dwell, hysteresis and the recoverability veto), compiled.

One rule for S controllers sharing a batch key (:meth:`core.hybrid.HybridSharedController.decide_many`;
a single controller's ``step`` is S = 1): a compiled loop, because on a handful of sessions the
numpy calls of a vectorised version cost more than the arithmetic.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def guard(mode, since, k, evaluated, losses, rec, has_rec, c_start, continued, plan, warmup, dwell, take,
          give_back, floor, commitment, columns, new_mode, new_since, evidence, recoverable, new_plan):
    """The mode each controller is in after this step, and the evidence of the decision.

    Parameters
    ----------
    mode, since, k : ndarray of int64, shape (S,)
        Mode in force (index in authority order), steps since the last switch, step of the trial.
    evaluated : ndarray of bool, shape (S,)
        Whose modes were evaluated this step (``losses`` is read only there).
    losses : ndarray, shape (S, modes)
        Each mode's loss in authority order.
    rec : ndarray of bool, shape (S, modes)
        Whether each mode passed the recoverability test (read where ``has_rec``).
    has_rec : bool
        Whether the test ran (the default guard); else every mode is eligible.
    c_start : ndarray, shape (S,)
        ``x0^T Q x0`` of each trial (the switch floor is ``floor`` times it).
    continued : ndarray of bool, shape (S,)
        Whose mode in force passed only by the plan verified the step before.
    plan : ndarray of int64, shape (S,)
        Steps of the mode in force the last test verified.
    warmup, dwell : int
        Steps: the guard's losses may switch only past the warm-up and out of the dwell.
    take, give_back : float
        Relative margins to take authority and to give it back.
    floor : float
        The absolute switch floor, a fraction of ``c_start``.
    commitment : int
        Steps the test assumes a mode is kept (a fresh plan's length).
    columns : ndarray of int64, shape (3,)
        The mode (authority order) of the evidence columns theta = 1, 0.5, 0; -1: none.
    new_mode, new_since, new_plan : ndarray of int64, shape (S,)
        Written: the mode after this step, steps since its switch (1 after a switch), the plan.
    evidence : ndarray, shape (S, 3)
        Written: the losses of theta = 1, 0.5, 0 with +inf where a mode was not eligible (a
        controller none of whose modes passed excludes none); NaN where not evaluated.
    recoverable : ndarray, shape (S,)
        Written: 1.0 / 0.0 whether the chosen mode passed the test; NaN where not evaluated.
    """
    S, V = losses.shape
    L = np.empty(V)
    for s in range(S):
        m, sn = mode[s], since[s]
        new_mode[s], new_since[s], new_plan[s] = m, sn + 1, 0
        recoverable[s] = np.nan
        for c in range(3):
            evidence[s, c] = np.nan
        if not evaluated[s]:
            continue
        some = False
        for q in range(V):
            some = some or (has_rec and rec[s, q])
        for q in range(V):
            L[q] = losses[s, q] if (not has_rec or rec[s, q] or not some) else np.inf
        for c in range(3):
            if columns[c] >= 0:
                evidence[s, c] = L[columns[c]]
        low = L[0]
        for q in range(1, V):
            low = min(low, L[q])
        best = 0
        while best < V - 1 and not L[best] <= low * (1.0 + 1e-12):  # the first least: most authority
            best += 1
        if has_rec and some and not rec[s, m]:  # the mode in force would pass the point of no return
            new_mode[s], new_since[s] = best, 1
        elif k[s] >= warmup and sn >= dwell and best != m:
            current = L[m]
            margin = give_back if best < m else take
            if not current < np.inf or current - L[best] > max(margin * current, floor * c_start[s]):
                new_mode[s], new_since[s] = best, 1
        if has_rec:
            passed = rec[s, new_mode[s]]
            recoverable[s] = 1.0 if passed else 0.0
            if passed:
                new_plan[s] = plan[s] - 1 if continued[s] else commitment

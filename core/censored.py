"""Censored regression of the human's input: the default novice-gain estimator (eq. 7).

A human input at its bound is *censored*: the human wanted at least the bound, ``s u >= u_max``
with ``s`` its sign. :class:`CensoredSkillEstimator` is :class:`core.skill.RobustSkillEstimator`
(the same nondimensional state, memory, lag and ridge toward the expert prior) whose censored
samples enter as what they say. Per input axis j, with ``z = STATE_SCALE * x(k - lag)`` and
``rho = exp(-dt / tau)``, the estimate minimises

    ``sum_uncensored rho^age (u - K~_j z)^2 + sum_censored rho^age max(0, u_max - s K~_j z)^2
    + lam ||K~_j - K~prior_j||^2``:

a censored sample costs nothing where the estimate already asks for the bound in its
direction, and pulls the estimate up to the bound where it asks for less (a censored, or
Tobit-style, least squares). The uncensored samples are summed recursively (all of them,
decayed); the censored ones of the last ``window`` steps are kept, so that which of them
bind is decided anew for every estimate (an active-set iteration from the last estimate,
which converges in a step or two). :class:`core.skill.RobustSkillEstimator`'s rule decides
that once, when a sample arrives, and keeps a censored sample's pull toward the bound after
the estimate has passed it: it under-estimates a human who over-reacts.

Measured (tests/core/test_censored.py, docs/arbitration.md): the one-step prediction of
``u_h`` on saturating novices, and the guard's authority for near-experts who over-react.
"""

from __future__ import annotations

from functools import cached_property

import numba
import numpy as np

from .plant import PlanarQuadrotor
from .scaling import STATE_SCALE
from .skill import RobustSkillEstimator

#: Censored samples kept by default: 30 steps (1 s; the oldest weighs exp(-0.5) at tau = 2 s).
WINDOW = 30
#: Active-set iterations at most per update (a step or two are the rule).
MAX_ITERATIONS = 8


@numba.njit(cache=True)
def _solve_spd(M, r, out):  # pragma: no cover - compiled
    """``out = M^-1 r`` for a symmetric positive definite 6 x 6 M (Cholesky; M is overwritten)."""
    n = 6
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= M[j, k] * M[j, k]
        d = np.sqrt(d)
        M[j, j] = d
        for i in range(j + 1, n):
            v = M[i, j]
            for k in range(j):
                v -= M[i, k] * M[j, k]
            M[i, j] = v / d
    for i in range(n):  # L y = r
        v = r[i]
        for k in range(i):
            v -= M[i, k] * out[k]
        out[i] = v / M[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        v = out[i]
        for k in range(i + 1, n):
            v -= M[k, i] * out[k]
        out[i] = v / M[i, i]


def layout(window: int) -> dict[str, slice]:
    """Where each part of an estimator's state lies in its packed vector (one vector an
    estimator, so that S of them stack into one array and commit as one row each)."""
    parts = (("G", 72), ("b", 12), ("Zc", 6 * window), ("Sc", 2 * window), ("K", 12), ("head", 1))
    out, start = {}, 0
    for name, size in parts:
        out[name] = slice(start, start + size)
        start += size
    out["size"] = slice(0, start)
    return out


@numba.njit(cache=True)
def censored_update(Z, U, state, W, prior_b, lam, rho, limit, bound):  # pragma: no cover - compiled
    """One sample into each of S estimates, in place on their packed states.

    Parameters
    ----------
    Z : ndarray, shape (S, 6)
        Nondimensional (lagged) states of the samples.
    U : ndarray, shape (S, 2)
        The human inputs (clipped).
    state : ndarray, shape (S, 84 + 8 W + 13)
        Per estimator (:func:`layout`): the decayed sums ``z z^T`` (2 x 6 x 6) and ``u z``
        (2 x 6) of the uncensored samples per axis; the last W samples' states (W x 6) and per
        axis the sign of a censored input (W x 2, 0: not censored); the estimate K~ (2 x 6,
        nondimensional), updated from the last one; the ring slot the next sample goes to.
    W : int
        Censored samples kept.
    prior_b : ndarray, shape (2, 6)
        ``lam K~prior``.
    lam, rho, limit, bound : float
        Ridge weight, decay per step, the saturation test ``|u| >= limit`` and the input bound.
    """
    S = Z.shape[0]
    oG, ob, oZ = 0, 72, 84
    oS = oZ + 6 * W
    oK = oS + 2 * W
    oH = oK + 12
    M = np.empty((6, 6))
    r = np.empty(6)
    k_new = np.empty(6)
    active = np.empty(W, dtype=np.bool_)
    powers = np.empty(W)
    powers[0] = 1.0
    for i in range(1, W):
        powers[i] = powers[i - 1] * rho
    for s in range(S):
        st = state[s]
        h = int(st[oH])
        for a in range(6):
            st[oZ + 6 * h + a] = Z[s, a]
        for j in range(2):
            u = U[s, j]
            for a in range(6):
                st[ob + 6 * j + a] *= rho
                for c in range(6):
                    st[oG + 36 * j + 6 * a + c] *= rho
            if abs(u) < limit:
                st[oS + 2 * h + j] = 0.0
                for a in range(6):
                    st[ob + 6 * j + a] += u * Z[s, a]
                    for c in range(6):
                        st[oG + 36 * j + 6 * a + c] += Z[s, a] * Z[s, c]
            else:
                st[oS + 2 * h + j] = 1.0 if u > 0.0 else -1.0
        st[oH] = (h + 1) % W
        for j in range(2):
            for i in range(W):  # the censored samples that bind for the last estimate
                sg = st[oS + 2 * i + j]
                p = 0.0
                for a in range(6):
                    p += st[oK + 6 * j + a] * st[oZ + 6 * i + a]
                active[i] = sg != 0.0 and sg * p < bound
            for _ in range(MAX_ITERATIONS):
                for a in range(6):
                    r[a] = st[ob + 6 * j + a] + prior_b[j, a]
                    for c in range(6):
                        M[a, c] = st[oG + 36 * j + 6 * a + c]
                    M[a, a] += lam
                for i in range(W):
                    if active[i]:
                        w = powers[(h - i) % W]  # slot h holds this step's sample: age 0
                        sg = st[oS + 2 * i + j]
                        for a in range(6):
                            za = w * st[oZ + 6 * i + a]
                            r[a] += sg * bound * za
                            for c in range(6):
                                M[a, c] += za * st[oZ + 6 * i + c]
                _solve_spd(M, r, k_new)
                changed = False
                for i in range(W):
                    sg = st[oS + 2 * i + j]
                    p = 0.0
                    for a in range(6):
                        p += k_new[a] * st[oZ + 6 * i + a]
                    now = sg != 0.0 and sg * p < bound
                    if now != active[i]:
                        changed = True
                    active[i] = now
                for a in range(6):
                    st[oK + 6 * j + a] = k_new[a]
                if not changed:
                    break


class CensoredSkillEstimator(RobustSkillEstimator):
    """:class:`core.skill.RobustSkillEstimator` with censored samples as censored (see the module).

    Parameters
    ----------
    plant, prior_gain, tau, prior_weight, lag
        As for :class:`core.skill.RobustSkillEstimator`.
    window : int
        Censored samples kept (steps, >= 1).
    """

    def __init__(self, plant: PlanarQuadrotor, prior_gain: np.ndarray, tau: float = 2.0,
                 prior_weight: float = 2.0, lag: int = 0, window: int = WINDOW) -> None:
        if int(window) != window or window < 1:
            raise ValueError(f"window must be a positive whole number of steps, found {window}")
        self.window = int(window)
        self._bound = float(plant.params.u_max)
        super().__init__(plant, prior_gain, tau=tau, prior_weight=prior_weight, lag=lag, skip_saturated=True)

    def reset(self) -> None:
        super().reset()
        self._layout = layout(self.window)
        self._state = np.zeros(self._layout["size"].stop)
        self._state[self._layout["K"]] = self._prior_nd.ravel()

    @cached_property
    def batch_key(self) -> tuple:
        """Estimators with equal keys can be updated together (:meth:`update_many`)."""
        return ("censored", self.rho, self.lam, self.lag, self.window, self._u_limit, self._bound,
                self._prior_nd.tobytes())

    @staticmethod
    def update_many(estimators: list[CensoredSkillEstimator], X: np.ndarray, U_h: np.ndarray):
        """:meth:`update` of S estimators sharing a :attr:`batch_key`, in one compiled call.

        Nothing changes until the returned ``commit()`` is called.

        Parameters
        ----------
        estimators : list of CensoredSkillEstimator, length S
        X : ndarray, shape (S, 6)
            States now.
        U_h : ndarray, shape (S, 2)
            Human inputs now (clipped).

        Returns
        -------
        K : ndarray, shape (S, 2, 6)
            The gain estimates after the update (raw units).
        commit : callable
            Stores the update in the estimators.
        """
        e0 = estimators[0]
        Z_now = np.asarray(X, float) * STATE_SCALE
        if e0.lag == 0:  # the usual case: every estimator takes this step's sample
            rows, Z, ests = None, Z_now, estimators
        else:
            rows = [s for s, e in enumerate(estimators) if len(e._history) >= e.lag]
            ests = [estimators[s] for s in rows]
            Z = np.array([e._history[0] if e._history else Z_now[s] for s, e in zip(rows, ests)]).reshape(-1, 6)
        # Every estimator's gain after the update: the new estimates, and (with a lag) the
        # unchanged gains of those whose first sample is still to come.
        K = None if rows is None else np.array([e.K for e in estimators])
        new = None
        if ests:
            state = np.array([e._state for e in ests])
            censored_update(Z, np.ascontiguousarray(U_h if rows is None else U_h[rows], dtype=float), state,
                            e0.window, e0._prior_b, e0.lam, e0.rho, e0._u_limit, e0._bound)
            K_raw = state[:, e0._layout["K"]].reshape(-1, 2, 6) * STATE_SCALE
            if rows is None:
                K = K_raw
            else:
                K[rows] = K_raw
            new = (state, K_raw)

        def commit() -> None:
            if e0.lag:
                for s, e in enumerate(estimators):
                    e._history.append(Z_now[s])
                for e in ests:
                    e._history.popleft()
            if new is not None:
                for e, st, k in zip(ests, *new):
                    e._state, e.K = st, k

        return K, commit

    def update(self, x: np.ndarray, u_h: np.ndarray) -> None:
        """Absorb one sample (:meth:`update_many` of this estimator alone): x (6,), u_h (2,)."""
        _, commit = self.update_many([self], np.asarray(x, float)[None], np.asarray(u_h, float)[None])
        commit()


def compile_censored() -> None:
    """Compile (or load from numba's cache) the censored update now, on a tiny problem (see
    :func:`core.loss.compile_task_loss`)."""
    est = CensoredSkillEstimator(PlanarQuadrotor(), np.zeros((2, 6)), window=2)
    est.update(np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0]), np.array([1.0, 0.5]))

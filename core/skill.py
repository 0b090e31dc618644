"""Online estimates of the novice's feedback gain K^_n (eq. 7).

Two estimators share one interface (``reset()``, ``update(x, u_h)``, ``K``, ``ready``):

* :class:`DMDSkillEstimator` - the paper exactly: online DMD on ``y = A x + B u_h``
  (eqs. 8-11) and ``K^_n = B^+ (A~ - A)`` (eq. 12).
* :class:`RobustSkillEstimator` - the same regression (with ``y = A x + B u_n``,
  ``B^+(A~ - A)`` *is* the discounted regression of ``u_n`` on ``x``), made to work on
  real people: nondimensional state, saturated samples skipped per input axis, memory
  as a time constant, the human's reaction lag, and a ridge toward a prior gain that
  never fades (the prior is the expert gain: "no evidence of poor skill, keep authority").
"""

from __future__ import annotations

from collections import deque
from functools import cached_property

import numpy as np

from .dmd import OnlineDMD, novice_gain
from .plant import PlanarQuadrotor
from .scaling import STATE_SCALE


class DMDSkillEstimator:
    """Paper-exact estimator: online DMD with discount ``sigma`` (eqs. 8-12).

    Parameters
    ----------
    plant : PlanarQuadrotor
    sigma : float
        Column discount of eq. (9); paper: 0.9.
    init_steps : int
        Snapshot pairs collected before the batch initialisation (10); ``>= 6``.
        The paper waits 1.7 s (51 steps at 30 Hz).
    """

    def __init__(self, plant: PlanarQuadrotor, sigma: float = 0.9, init_steps: int = 51) -> None:
        n = plant.A.shape[0]
        if init_steps < n:
            raise ValueError(f"init_steps must be >= n = {n}, found {init_steps}")
        self.plant = plant
        self.sigma = sigma
        self.init_steps = int(init_steps)
        self.reset()

    def reset(self) -> None:
        self.dmd = OnlineDMD(self.plant.A.shape[0], self.sigma)
        self._X: list[np.ndarray] = []
        self._Y: list[np.ndarray] = []
        self.K: np.ndarray | None = None

    @property
    def ready(self) -> bool:
        return self.K is not None

    def update(self, x: np.ndarray, u_h: np.ndarray) -> None:
        """Absorb one snapshot ``(x, y = A x + B u_h)``; x (6,), u_h (2,)."""
        A, B = self.plant.A, self.plant.B
        y = A @ x + B @ u_h
        if not self.dmd.ready:
            self._X.append(np.array(x, dtype=float))
            self._Y.append(y)
            if len(self._X) >= self.init_steps:
                X, Y = np.array(self._X).T, np.array(self._Y).T
                if np.linalg.matrix_rank(X) == X.shape[0]:
                    self.dmd.initialize(X, Y)
                    self._X.clear()
                    self._Y.clear()
                else:  # keep collecting until the snapshots span the state space
                    self._X.pop(0)
                    self._Y.pop(0)
            if not self.dmd.ready:
                return
        else:
            self.dmd.update(np.asarray(x, dtype=float), y)
        self.K = novice_gain(self.dmd.A, A, B)


def informative(u_h: np.ndarray, predicted: np.ndarray, limit: float) -> np.ndarray:
    """Which human-input samples the estimate may use (the censoring rule, of one or S samples).

    A saturated sample (``|u_h| >= limit``) is censored: it only says "at least this much". It
    is uninformative (and would bias the gain down) when the current estimate already asks for
    the bound in the same direction; otherwise it shows the human demands more than the
    estimate does, so it is kept.

    Parameters
    ----------
    u_h, predicted : float or ndarray, shape (..., 2)
        The human's input and the current estimate's prediction of it (plain floats on the
        one-sample path, where they are cheaper than arrays).
    limit : float
        The input bound.

    Returns
    -------
    bool or ndarray of bool, shape of ``u_h``
    """
    return (abs(u_h) < limit) | (abs(predicted) < limit) | (predicted * u_h < 0)


class RobustSkillEstimator:
    """Exponentially forgotten ridge regression of ``u_h`` on the lagged state.

    Per input axis j, with ``z = STATE_SCALE * x(k - lag)`` and ``rho = exp(-dt / tau)``,
    ``K~_j`` minimises ``sum_i rho^(k-i) m_ij (u_ij - K~_j z_i)^2 + lam ||K~_j - K~prior_j||^2``
    where ``m_ij = 0`` when axis j was saturated at sample i and the estimate already
    predicted saturation there (see ``skip_saturated``). The prior keeps constant
    weight ``lam`` (it is re-added as the data are forgotten), so the information matrix
    is bounded below by ``lam I``: no wind-up while the state settles near zero.

    Parameters
    ----------
    plant : PlanarQuadrotor
    prior_gain : ndarray, shape (2, 6)
        Gain in raw units that the estimate shrinks toward (usually K_e).
    tau : float
        Memory time constant, s.
    prior_weight : float
        ``lam``, in units of nondimensional squared state (one sample of ``|z| = 1``
        has weight 1).
    lag : int
        Reaction lag in steps: ``u_h(k)`` is explained by ``x(k - lag)``.
    skip_saturated : bool
        Treat samples of an axis whose human input is at its bound as censored: drop
        them unless the current estimate asks for less than the bound (then the human
        evidently demands more than estimated, and the sample is kept).
    """

    def __init__(self, plant: PlanarQuadrotor, prior_gain: np.ndarray, tau: float = 2.0,
                 prior_weight: float = 2.0, lag: int = 3, skip_saturated: bool = True) -> None:
        prior_gain = np.asarray(prior_gain, dtype=float)
        if prior_gain.shape != plant.B.T.shape:
            raise ValueError(f"prior_gain must be {plant.B.T.shape}, found {prior_gain.shape}")
        if tau <= 0:
            raise ValueError(f"tau must be positive (seconds), found {tau}")
        if prior_weight <= 0:
            raise ValueError(f"prior_weight must be positive, found {prior_weight}")
        if lag < 0:
            raise ValueError(f"lag must be >= 0 steps, found {lag}")
        self.plant = plant
        self.rho = float(np.exp(-plant.dt / tau))
        self.lam = float(prior_weight)
        self.lag = int(lag)
        self.skip_saturated = bool(skip_saturated)
        self._prior_nd = prior_gain / STATE_SCALE  # K~ with u = K~ z
        # Re-adding (1 - rho) lam of prior each step while everything decays by rho keeps the
        # prior's weight at exactly lam: G = lam I + G_data, b = lam K~prior + b_data, where
        # only the data parts are stored and decayed.
        self._ridge = self.lam * np.eye(prior_gain.shape[1])
        self._prior_b = self.lam * self._prior_nd
        self._u_limit = plant.params.u_max - 1e-9
        self.reset()

    def reset(self) -> None:
        m, n = self._prior_nd.shape
        self._G = np.zeros((m, n, n))  # data part of the information matrix, per input axis
        self._b = np.zeros((m, n))  # data part of the right-hand side
        self._history: deque = deque()
        self._K_nd = self._prior_nd.copy()
        self.K = self._prior_nd * STATE_SCALE

    @property
    def ready(self) -> bool:
        return True  # the prior is a valid estimate from the start

    @cached_property
    def batch_key(self) -> tuple:
        """Estimators with equal keys can be updated together (:meth:`update_many`)."""
        return ("robust", self.rho, self.lam, self.lag, self.skip_saturated, self._u_limit,
                self._prior_nd.tobytes())

    @staticmethod
    def update_many(estimators: list[RobustSkillEstimator], X: np.ndarray, U_h: np.ndarray):
        """:meth:`update` of S estimators sharing a :attr:`batch_key`, in stacked arrays.

        Nothing changes until the returned ``commit()`` is called, so a failure anywhere in
        a batched tick leaves every estimator as it was.

        Parameters
        ----------
        estimators : list of RobustSkillEstimator, length S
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
        Z_now = X * STATE_SCALE
        lagged = []  # (row, z of `lag` steps ago) for the estimators whose history is full
        for s, e in enumerate(estimators):
            h = e._history
            if len(h) >= e.lag:  # after appending z_now, len > lag: the oldest one is used
                lagged.append((s, h[0] if h else Z_now[s]))
        K = np.array([e.K for e in estimators])
        new = None
        if lagged:
            rows = [s for s, _ in lagged]
            Z = np.array([z for _, z in lagged])  # (m, 6)
            uh = U_h[rows]  # (m, 2)
            K_nd = np.array([estimators[s]._K_nd for s in rows])  # (m, 2, 6)
            if e0.skip_saturated:
                use = informative(uh, (K_nd @ Z[:, :, None])[..., 0], e0._u_limit)
            else:
                use = np.ones(uh.shape, dtype=bool)
            w = use.astype(float)
            G = np.array([estimators[s]._G for s in rows]) * e0.rho  # (m, 2, 6, 6)
            b = np.array([estimators[s]._b for s in rows]) * e0.rho  # (m, 2, 6)
            G += w[:, :, None, None] * (Z[:, :, None] * Z[:, None, :])[:, None]
            b += (w * uh)[:, :, None] * Z[:, None, :]
            K_nd = np.linalg.solve(G + e0._ridge, (b + e0._prior_b)[..., None])[..., 0]
            K_raw = K_nd * STATE_SCALE
            K[rows] = K_raw
            new = (rows, G, b, K_nd, K_raw)

        def commit() -> None:
            for s, e in enumerate(estimators):
                e._history.append(Z_now[s])
            if new is not None:
                rows, G, b, K_nd, K_raw = new
                for j, s in enumerate(rows):
                    e = estimators[s]
                    e._history.popleft()
                    e._G, e._b, e._K_nd, e.K = G[j], b[j], K_nd[j], K_raw[j]

        return K, commit

    def update(self, x: np.ndarray, u_h: np.ndarray) -> None:
        """Absorb one sample (:meth:`update_many` of this estimator alone): state x (6,) now,
        human input u_h (2,) now (clipped)."""
        _, commit = self.update_many([self], np.asarray(x, dtype=float)[None], np.asarray(u_h, dtype=float)[None])
        commit()

"""Finite-horizon arbitration losses of the hybrid guard (eqs. 16-19), in closed form.

For a mode of authority theta the shared gain is ``K_s = theta K_n + (1 - theta) K_e``, the
closed loop ``Phi = A + B K_s`` and the predicted states ``x_i = Phi^i x`` (``i = 0..N``);
each predicted step costs ``x_i^T M x_i`` with
``M = Q + K_s^T R K_s + alpha (1 - theta)^2 K_e^T R K_e``.

Two losses are offered:

* **Quadratic** (eq. 16 exactly, :class:`ModeLosses`): ``L = sum_{i=0}^{N} x_i^T M x_i``.
  The prediction passes through ``y = 0`` as if the ground were not there, so a prediction
  that hits the ground at 140 px/s and one that lands at 30 px/s cost nearly the same.
* **Task-aware** (the default, :class:`TaskModeLosses`): the prediction is scored by the
  trial's own rule (:mod:`core.metrics`). With ``c`` the first step ``1 <= c <= N`` at which
  the predicted height is ``y_c <= 0``, the contact state ``xbar`` (``x_c`` with ``y = 0``) is
  classified by the plant's touchdown rule (forfeit ``f``) and

      ``L = sum_{i<c} x_i^T M x_i + c(xbar) + (N - c) [(1 - f) c(xbar) + f c(x0)]``,

  ``c(x) = x^T Q x`` and ``x0`` the trial's initial state; without a crossing ``L`` is the
  quadratic loss. A crash predicted inside the horizon forfeits the rest of it, as it
  forfeits the rest of a trial.

The prediction is linear (no input saturation): measured on simulated novices, clipping the
predicted inputs changed no crash and no landing (tests/core/test_prediction_saturation.py).

Evaluation, all modes of S sessions at once. Quadratic: the predicted states by doubling
(``[X, Phi^(2^j) X]``, ``log2 N`` batched products) and one stacked reduction. Task-aware: a
compiled kernel (:mod:`core.loss_kernel`) rolls each prediction out to its first crossing,
which costs one session about what the doubling costs a session in a group of 48, and about
a tenth of the doubling's numpy calls when it is alone. Modes with ``theta = 0`` do not
depend on the novice: their powers and sums are computed once. A destabilising gain that
overflows before any crossing gives ``+inf``, never NaN.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .loss_kernel import Y, task_losses
from .plant import PlanarQuadrotor
from .rollout import doubling_plan, power_sum, stacked_horizon_loss


def _shared_gains(K_e: np.ndarray, K_n: np.ndarray, thetas: np.ndarray) -> np.ndarray:
    t = thetas[:, None, None]
    return t * K_n[None] + (1.0 - t) * K_e[None]  # (modes, m, n)


class _Modes:
    """What both losses share: the modes, the objective, the expert's closed loop, the batch key."""

    def __init__(self, A, B, Q, R, K_e, thetas, alpha: float, N: int) -> None:
        self.A, self.B, self.Q, self.R, self.K_e = (np.asarray(a, float) for a in (A, B, Q, R, K_e))
        self.thetas = np.asarray(thetas, dtype=float)
        self.alpha, self.N = float(alpha), int(N)
        if self.N < 0:
            raise ValueError(f"the horizon N must be >= 0 steps, found {N}")
        self._varying = np.flatnonzero(self.thetas != 0.0)
        self._fixed = np.flatnonzero(self.thetas == 0.0)
        self._KeRKe = self.K_e.T @ self.R @ self.K_e
        # theta = 0: K_s = K_e, M = Q + (1 + alpha) K_e^T R K_e.
        self._Phi_e = self.A + self.B @ self.K_e
        self._M_e = self.Q + (1 + self.alpha) * self._KeRKe
        #: Controllers with equal keys can share one batched evaluation (:meth:`many`).
        self.key = (type(self).__name__, self.A.tobytes(), self.B.tobytes(), self.Q.tobytes(),
                    self.R.tobytes(), self.K_e.tobytes(), self.thetas.tobytes(), self.alpha, self.N)

    def evaluate(self, xs: np.ndarray, K_ns: np.ndarray, c_starts: np.ndarray, looks=None, left=None):
        """``(many(xs, K_ns, c_starts), None)``: these losses have no recoverability test (the
        interface of :meth:`core.saturated_loss.SaturatedModeLosses.evaluate`)."""
        return self.many(xs, K_ns, c_starts), None

    def __call__(self, x: np.ndarray, K_n: np.ndarray, c_start: float = 0.0) -> np.ndarray:
        """Losses of every mode, shape (modes,), in the order of ``thetas`` (:meth:`many` with S = 1)."""
        return self.many(np.asarray(x, float)[None], np.asarray(K_n, float)[None],
                         np.array([c_start], dtype=float))[0]


class ModeLosses(_Modes):
    """Quadratic losses (eq. 16) of all modes for a fixed plant, objective and expert.

    Parameters
    ----------
    A, B : ndarray, shapes (n, n), (n, m)
    Q, R : ndarray, shapes (n, n), (m, m)
        Expert objective.
    K_e : ndarray, shape (m, n)
        Expert gain (``u = K x``).
    thetas : sequence of float
        Authority of each mode.
    alpha : float
        Penalty on assistance (paper: 10).
    N : int
        Horizon in steps (paper: 200).
    """

    def __init__(self, A, B, Q, R, K_e, thetas, alpha: float, N: int) -> None:
        super().__init__(A, B, Q, R, K_e, thetas, alpha, N)
        t = self.thetas[self._varying][:, None, None]
        self._t = t
        self._Q_pen = self.Q + self.alpha * (1 - t) ** 2 * self._KeRKe[None]
        self._Ke_part = (1 - t) * self.K_e[None]
        self._plan = doubling_plan(self.N)
        self._buffer = np.empty((2, 0, self.A.shape[0], self.N + 1))
        if self._fixed.size:
            self._P_fixed = power_sum(self._Phi_e, self._M_e, self.N + 1)

    def _stacked(self, K_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Phi`` and ``M`` of the varying modes of S gains, shape (S * V, n, n), session-major."""
        S, m, n = K_ns.shape
        V = self._varying.size
        Ks = (self._t[None] * K_ns[:, None] + self._Ke_part[None]).reshape(S * V, m, n)
        Phi = self.A + self.B @ Ks
        KRK = np.swapaxes(Ks, 1, 2) @ (self.R @ Ks)
        M = (KRK.reshape(S, V, n, n) + self._Q_pen[None]).reshape(S * V, n, n)
        return Phi, M

    def _work(self, rows: int, which: int = 0) -> np.ndarray:
        """Reused (rows, n, N + 1) buffers (``which``: 0 the predicted states, 1 their product
        with M): a fresh ~1 MB array per call costs more than the products written into it
        (page faults)."""
        if self._buffer.shape[1] < rows:
            self._buffer = np.empty((2, rows, self.A.shape[0], self.N + 1))
        return self._buffer[which, :rows]

    def many(self, xs: np.ndarray, K_ns: np.ndarray, c_starts: np.ndarray | None = None) -> np.ndarray:
        """Losses of every mode for S states and gains at once (one stacked evaluation).

        Parameters
        ----------
        xs : ndarray, shape (S, n)
        K_ns : ndarray, shape (S, m, n)
        c_starts : ignored (the quadratic loss does not see the trial's start)

        Returns
        -------
        ndarray, shape (S, modes)
        """
        xs, K_ns = np.asarray(xs, float), np.asarray(K_ns, float)
        S, n = xs.shape
        out = np.empty((S, self.thetas.size))
        V = self._varying.size
        if V:
            Phi, M = self._stacked(K_ns)
            losses = stacked_horizon_loss(np.repeat(xs, V, axis=0), Phi, M, self.N, self._work(S * V),
                                          self._plan, self._work(S * V, 1))
            out[:, self._varying] = losses.reshape(S, V)
        if self._fixed.size:
            out[:, self._fixed] = (((xs @ self._P_fixed) * xs).sum(axis=1))[:, None]
        return out


class TaskModeLosses(_Modes):
    """Task-aware losses of all modes: each prediction scored by the trial's touchdown rule.

    Parameters
    ----------
    plant : PlanarQuadrotor
        Its ``A``, ``B`` and touchdown limits (:func:`core.plant.touchdown_rule`).
    Q, R : ndarray, shapes (6, 6), (2, 2)
        Expert objective (the trial cost's weights).
    K_e : ndarray, shape (2, 6)
    thetas : sequence of float
    alpha : float
    N : int
        As in :class:`ModeLosses`.
    """

    def __init__(self, plant: PlanarQuadrotor, Q, R, K_e, thetas, alpha: float, N: int) -> None:
        super().__init__(plant.A, plant.B, Q, R, K_e, thetas, alpha, N)
        self.plant = plant
        p = plant.params
        self._limits = np.array([p.max_landing_speed, p.soft_landing_speed, p.max_landing_tilt,
                                 p.pad_half_width], dtype=float)
        self.key = self.key + (self._limits.tobytes(),)
        if self._fixed.size:
            self._E_powers, self._E_heights, self._E_prefix = _expert_tables(
                self._Phi_e.tobytes(), self._M_e.tobytes(), self.A.shape[0], self.N)
        else:
            n = self.A.shape[0]
            self._E_powers, self._E_heights, self._E_prefix = _read_only(
                np.empty((0, n, n)), np.empty((0, n)), np.empty((1, n, n)))  # one compiled signature

    def many(self, xs: np.ndarray, K_ns: np.ndarray, c_starts: np.ndarray) -> np.ndarray:
        """Losses of every mode for S states, gains and trial starts at once.

        Parameters
        ----------
        xs : ndarray, shape (S, n)
            Current states.
        K_ns : ndarray, shape (S, m, n)
            Novice-gain estimates.
        c_starts : ndarray, shape (S,)
            ``x0^T Q x0`` of each trial's initial state (the charge of a forfeited step).

        Returns
        -------
        ndarray, shape (S, modes)
            Non-negative; ``inf`` where a prediction overflowed before reaching the ground.
        """
        xs = np.ascontiguousarray(xs, dtype=float)
        K_ns = np.ascontiguousarray(K_ns, dtype=float)
        c_starts = np.ascontiguousarray(c_starts, dtype=float).reshape(-1)
        S = xs.shape[0]
        if K_ns.shape != (S,) + self.K_e.shape or c_starts.shape != (S,):
            raise ValueError(f"need K_ns {(S,) + self.K_e.shape} and c_starts ({S},) for {S} states, "
                             f"found {K_ns.shape} and {c_starts.shape}")
        out = np.empty((S, self.thetas.size))
        task_losses(xs, K_ns, c_starts, self.thetas, self.A, self.B, self.Q, self.R, self.K_e,
                     self._KeRKe, self.alpha, self.N, self._E_powers, self._E_heights, self._E_prefix,
                     self._limits, out)
        return out


@lru_cache(maxsize=32)
def _expert_tables(Phi_e: bytes, M_e: bytes, n: int, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta = 0 does not depend on the novice: ``Phi_e^i`` (i = 0..N), the heights
    ``e_y^T Phi_e^i`` and the prefix sums ``sum_{i<c} (Phi_e^T)^i M_e Phi_e^i`` (c = 0..N + 1),
    computed once per expert, objective and horizon (read-only)."""
    Phi, M = np.frombuffer(Phi_e).reshape(n, n), np.frombuffer(M_e).reshape(n, n)
    powers = np.empty((N + 1, n, n))
    powers[0] = np.eye(n)
    for i in range(1, N + 1):
        powers[i] = Phi @ powers[i - 1]
    prefix = np.zeros((N + 2, n, n))
    np.cumsum(np.swapaxes(powers, 1, 2) @ M @ powers, axis=0, out=prefix[1:])
    return _read_only(powers, np.ascontiguousarray(powers[:, Y, :]), prefix)


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.flags.writeable = False
    return arrays


def compile_task_loss() -> None:
    """Compile (or load from numba's cache) the task-aware kernel now, on a tiny problem.

    The server calls this at start-up so that no tick pays for it (a cold compile takes ~2 s,
    a cached load ~0.15 s); elsewhere the first evaluation does it.
    """
    plant = PlanarQuadrotor()
    K = np.zeros((2, 6))
    losses = TaskModeLosses(plant, np.eye(6), np.eye(2), K, (1.0, 0.0), 0.0, 2)
    losses(np.array([0.0, 1.0, 0.0, -100.0, 0.0, 0.0]), K, 1.0)


def horizon_loss(x: np.ndarray, A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                 K_e: np.ndarray, K_n: np.ndarray, theta: float, alpha: float, N: int) -> float:
    """Quadratic loss ``L_theta^[t, t+N]`` of eq. (16) for one mode.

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


def task_horizon_loss(x: np.ndarray, x0: np.ndarray, plant: PlanarQuadrotor, Q: np.ndarray, R: np.ndarray,
                      K_e: np.ndarray, K_n: np.ndarray, theta: float, alpha: float, N: int) -> float:
    """Task-aware loss of one mode (see the module docstring).

    Parameters
    ----------
    x : ndarray, shape (6,)
        Current state.
    x0 : ndarray, shape (6,)
        The trial's initial state (a forfeited step is charged ``x0^T Q x0``).
    plant : PlanarQuadrotor
    Q, R, K_e, K_n, theta, alpha, N
        As in :func:`horizon_loss`.
    """
    losses = TaskModeLosses(plant, Q, R, K_e, [float(theta)], alpha, N)
    x0 = np.asarray(x0, float)
    return float(losses(x, K_n, float(x0 @ np.asarray(Q, float) @ x0))[0])

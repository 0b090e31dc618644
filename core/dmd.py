"""Online dynamic mode decomposition, exactly as in the paper (eqs. 8-12).

The recursive update is Zhang et al. (2019), the same as the ``odmd`` package with
``weighting = sigma**2``: the paper's sigma multiplies snapshot *columns* (eq. 9), so the
squared residuals are weighted by ``rho = sigma**2``.
"""

from __future__ import annotations

import numpy as np


class OnlineDMD:
    """Discounted least-squares fit of ``y = A~ x`` updated one snapshot pair at a time.

    Parameters
    ----------
    n : int
        State dimension.
    sigma : float
        Discount factor in (0, 1] on snapshot columns (eq. 8-9; paper: 0.9).

    Attributes
    ----------
    A : ndarray, shape (n, n)
        Current estimate ``A~(k) = Y(k) X(k)^+`` (eq. 10).
    P : ndarray, shape (n, n)
        ``(X W^2 X^T)^{-1} / rho``, the scaled inverse information matrix.
    timestep : int
        Number of snapshot pairs absorbed.
    """

    def __init__(self, n: int, sigma: float = 0.9) -> None:
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer, found {n!r}")
        if not 0.0 < sigma <= 1.0:
            raise ValueError(f"sigma must be in (0, 1], found {sigma}")
        self.n = int(n)
        self.sigma = float(sigma)
        self.rho = self.sigma**2
        self.A: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.timestep = 0

    @property
    def ready(self) -> bool:
        """True once :meth:`initialize` has run."""
        return self.A is not None

    def initialize(self, X: np.ndarray, Y: np.ndarray) -> None:
        """Batch solution (10) from the first ``p >= n`` snapshot pairs.

        Parameters
        ----------
        X, Y : ndarray, shape (n, p)
            Columns ``x(1) .. x(p)`` and ``y(1) .. y(p)``; column ``i`` is weighted
            ``sigma^(p - i)`` (eq. 9).
        """
        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float)
        if X.ndim != 2 or X.shape[0] != self.n or X.shape != Y.shape:
            raise ValueError(
                f"X and Y must both be ({self.n}, p), found {X.shape} and {Y.shape}"
            )
        p = X.shape[1]
        if p < self.n:
            raise ValueError(f"need p >= n = {self.n} snapshot pairs, found p = {p}")
        if np.linalg.matrix_rank(X) < self.n:
            raise ValueError("the initial snapshots X do not have full row rank; "
                             "collect more varied snapshots before initialising")
        weight = self.sigma ** np.arange(p - 1, -1, -1)
        Xh, Yh = X * weight, Y * weight
        self.A = Yh @ np.linalg.pinv(Xh)
        self.P = np.linalg.inv(Xh @ Xh.T) / self.rho
        self.timestep = p

    def update(self, x: np.ndarray, y: np.ndarray) -> None:
        """Recursive step (11): absorb the pair ``(x, y)``, each of shape (n,)."""
        if self.A is None:
            raise RuntimeError('Need to call "initialize" first.')
        Px = self.P @ x
        gamma = 1.0 / (1.0 + x @ Px)
        self.A += np.outer(gamma * (y - self.A @ x), Px)
        P = (self.P - gamma * np.outer(Px, Px)) / self.rho
        self.P = 0.5 * (P + P.T)
        self.timestep += 1


def novice_gain(A_tilde: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``K^_n = B^+ (A~ - A)`` (eq. 12); shape (m, n)."""
    return np.linalg.pinv(B) @ (A_tilde - A)

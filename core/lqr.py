"""Discrete-time LQR with the paper's sign convention (eq. 6: u = K x)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are


def _check(name: str, M: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    M = np.asarray(M, dtype=float)
    if M.shape != shape:
        raise ValueError(f"{name} must be {shape}, found {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} contains NaN or infinity")
    return M


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Infinite-horizon discrete LQR gain.

    Minimises ``sum_k x_k^T Q x_k + u_k^T R u_k`` subject to ``x_{k+1} = A x_k + B u_k``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    Q : ndarray, shape (n, n), positive semidefinite
    R : ndarray, shape (m, m), positive definite

    Returns
    -------
    K : ndarray, shape (m, n)
        Gain with ``u = K x``, i.e. ``K = -(R + B^T P B)^{-1} B^T P A``
        (python-control's ``dlqr`` returns ``-K``).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    A = _check("A", A, (n, n))
    B = np.asarray(B, dtype=float)
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B must be ({n}, m), found {B.shape}")
    m = B.shape[1]
    Q = _check("Q", Q, (n, n))
    R = _check("R", R, (m, m))
    P = solve_discrete_are(A, B, Q, R)
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)

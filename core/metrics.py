"""Trial metrics: the expert's objective J_e (eqs. 3-4), J_ratio, theta_avg and landing figures.

Cost after an early touchdown
-----------------------------
A trial lasts ``T`` steps (``T + 1`` states). When the quadrotor touches the ground at
step ``k_td < T`` the input is zero for the remaining ``T - k_td`` steps, and each of them
is charged

    ``(1 - f) c(x_td) + f c(x0)``,  ``c(x) = x^T Q x``,

with ``x_td`` the state as it was at contact (``y = 0``, contact velocities and attitude
kept) and ``f`` the touchdown's *forfeit* in [0, 1] (``Touchdown.forfeit``): 0 up to a soft
landing speed (50 px/s), rising linearly with the vertical speed to 1/2 at the crash
threshold (100 px/s) and 1 at 150 px/s; 1 for a tilted (|psi| > 0.3 rad) touchdown.
So a soft, level landing on the pad pays almost nothing more, one beside the pad keeps
paying its distance, and a hard landing gives back part or all of the trial, as if the
quadrotor were back at its start: diving into the ground (cheap under the expert's small
weight on vertical speed) cannot beat a careful approach, and being continuous in the
speed the rule does not split trials into two populations at a threshold. Hovering is not
rewarded either: the height is paid until step ``T``. The expert reference follows the
same rule from the same x0.
"""

from __future__ import annotations

import numpy as np


def quadratic_cost(xs: np.ndarray, us: np.ndarray, Q: np.ndarray, R: np.ndarray) -> float:
    """``J_e(D) = sum_k x_k^T Q x_k + u_k^T R u_k`` (eq. 3).

    Parameters
    ----------
    xs : ndarray, shape (K, 6)
    us : ndarray, shape (K, 2) or (K - 1, 2) (a missing last input counts as zero)
    """
    xs = np.asarray(xs, dtype=float)
    us = np.asarray(us, dtype=float)
    return float(np.einsum("ki,ij,kj->", xs, Q, xs) + np.einsum("ki,ij,kj->", us, R, us))


def trial_cost(xs: np.ndarray, us: np.ndarray, Q: np.ndarray, R: np.ndarray, T: int,
               forfeit: float = 0.0) -> float:
    """J_e (eq. 3) of a trial that may have ended early, by the touchdown rule above.

    Parameters
    ----------
    xs : ndarray, shape (k + 1, 6)
        States ``x_0 .. x_k``; ``x_k`` is the contact state when ``k < T``.
    us : ndarray, shape (k, 2)
        Inputs ``u_0 .. u_{k-1}`` (``u_k`` onward are zero).
    Q, R : ndarray, shapes (6, 6), (2, 2)
    T : int
        Trial length in steps.
    forfeit : float
        Fraction of each remaining step charged at ``x0`` instead of ``x_k``.
    """
    xs = np.asarray(xs, dtype=float)
    us = np.asarray(us, dtype=float).reshape(-1, 2)
    k = xs.shape[0] - 1
    if k > T:
        raise ValueError(f"trajectory has {k} steps, more than T = {T}")
    if us.shape[0] != k:
        raise ValueError(f"us must have {k} rows (one per step), found {us.shape[0]}")
    if not 0.0 <= forfeit <= 1.0:
        raise ValueError(f"forfeit must be in [0, 1], found {forfeit}")
    recorded = quadratic_cost(xs, us, Q, R)
    x_end, x0 = xs[-1], xs[0]
    return float(recorded + (T - k) * after_touchdown_step_cost(x_end @ Q @ x_end, x0 @ Q @ x0, forfeit))


def after_touchdown_step_cost(c_contact, c_start, forfeit):
    """Charge of each step after a touchdown: ``(1 - f) c(x_td) + f c(x0)`` (the rule above).

    Works elementwise on arrays (the task-aware arbitration loss charges stacked predictions
    by the same rule).

    Parameters
    ----------
    c_contact : float or ndarray
        ``x_td^T Q x_td`` of the contact state.
    c_start : float or ndarray
        ``x0^T Q x0`` of the trial's initial state.
    forfeit : float or ndarray
        ``f`` in [0, 1] (:meth:`core.plant.PlanarQuadrotor.touchdown_outcome`).
    """
    return (1.0 - forfeit) * c_contact + forfeit * c_start


def j_ratio(j_novice: float, j_expert: float) -> float:
    """``J_ratio = J_e(D_n) / J_e(D_e)`` (Sec. IV-C); closer to 1 is better."""
    if not j_expert > 0:
        raise ValueError(f"expert reference cost must be positive, found {j_expert}")
    return float(j_novice / j_expert)


def theta_avg(thetas: np.ndarray) -> float:
    """``theta_avg = 1/T sum_k theta(k)`` over the recorded ticks."""
    thetas = np.asarray(thetas, dtype=float)
    if thetas.size == 0:
        raise ValueError("theta_avg needs at least one tick")
    return float(thetas.mean())


def mode_switches(thetas: np.ndarray) -> int:
    """Number of ticks at which the control authority changed."""
    thetas = np.asarray(thetas, dtype=float)
    return int(np.count_nonzero(np.diff(thetas) != 0.0))

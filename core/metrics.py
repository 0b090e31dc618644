"""Trial metrics: the expert's objective J_e (eqs. 3-4), J_ratio, theta_avg and landing figures.

Cost after an early touchdown
-----------------------------
A trial lasts ``T`` steps (``T + 1`` states). When the quadrotor touches the ground at
step ``k_td < T`` the input is zero for the remaining steps and every remaining step is
charged at a frozen state:

* after a soft touchdown, the state *as it was at contact* (``y = 0``, the contact
  velocities and attitude kept): a level landing on the pad pays almost nothing more,
  one beside the pad keeps paying its distance;
* after a crash (too fast or too tilted, see ``PlantParams``), the *initial* state
  ``x0``: a crash forfeits the rest of the trial, as if the quadrotor were back at its
  start. Without this, diving into the ground would end the trial cheaply (the expert's
  weight on vertical speed is small), and a crash would beat a careful slow approach;
* hovering is not rewarded: the height keeps being paid until step ``T``.

The expert reference trajectory follows exactly the same rule from the same ``x0``.
"""

from __future__ import annotations

import numpy as np


def pad_after_touchdown(xs: np.ndarray, us: np.ndarray, T: int,
                        crashed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Extend a trajectory that ended early to ``T`` steps by the touchdown rule.

    Parameters
    ----------
    xs : ndarray, shape (k + 1, 6)
        States ``x_0 .. x_k`` with ``x_k`` the last (contact) state, ``k <= T``.
    us : ndarray, shape (k, 2)
        Inputs ``u_0 .. u_{k-1}``.
    T : int
        Trial length in steps.
    crashed : bool
        The trajectory ended in a crash: pad with ``x0 = xs[0]`` instead of ``xs[-1]``.

    Returns
    -------
    xs, us : ndarray, shapes (T + 1, 6) and (T + 1, 2)
        With ``u_T`` (and all inputs after contact) zero.
    """
    xs = np.asarray(xs, dtype=float)
    us = np.asarray(us, dtype=float).reshape(-1, 2)
    k = xs.shape[0] - 1
    if k > T:
        raise ValueError(f"trajectory has {k} steps, more than T = {T}")
    if us.shape[0] != k:
        raise ValueError(f"us must have {k} rows (one per step), found {us.shape[0]}")
    frozen = xs[:1] if crashed else xs[-1:]
    xs_full = np.vstack([xs, np.repeat(frozen, T - k, axis=0)])
    us_full = np.vstack([us, np.zeros((T + 1 - k, us.shape[1]))])
    return xs_full, us_full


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
               crashed: bool = False) -> float:
    """J_e of a (possibly early-ended) trial under the touchdown rule (module docstring)."""
    xs_full, us_full = pad_after_touchdown(xs, us, T, crashed)
    return quadratic_cost(xs_full, us_full, Q, R)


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

"""Planar quadrotor linearised at hover (paper Sec. IV-A, eq. 1).

State ``x = [x, y, xdot, ydot, psi, psidot]`` in (px, px, px/s, px/s, rad, rad/s);
input ``u = [u_x, u_y]`` in [-1, 1]^2 (u_x: torque, u_y: thrust deviation).
Continuous model: ``xddot = -g psi``, ``yddot = a_y u_y``, ``psiddot = b_psi u_x``,
discretised with a zero-order hold at ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.linalg import expm

N_STATE = 6
N_INPUT = 2
STATE_NAMES = ("x", "y", "xdot", "ydot", "psi", "psidot")
INPUT_NAMES = ("u_x", "u_y")


@dataclass(frozen=True)
class PlantParams:
    """Physical and task parameters of the landing simulator.

    Attributes
    ----------
    g : float
        Gravity in px/s^2 (9.81 m/s^2 at 50 px/m).
    a_y : float
        Vertical acceleration per unit thrust input, px/s^2.
    b_psi : float
        Angular acceleration per unit torque input, rad/s^2.
    dt : float
        Sampling interval, s (paper: 0.033).
    x_bounds, y_bounds : tuple of float
        State domain in px (paper: [-512, 512] x [0, 768]).
    u_max : float
        Input bound; inputs are clipped to [-u_max, u_max].
    x0_x_range, x0_y_range : tuple of float
        Initial-position distribution (paper: U[-412, 412] x U[568, 668]).
    max_landing_speed : float
        A touchdown with vertical speed above this (px/s) is a crash.
    soft_landing_speed : float
        Touchdowns at or below this vertical speed (px/s) forfeit nothing of the trial
        cost; above it the forfeited fraction rises linearly, reaching 1/2 at
        ``max_landing_speed`` and 1 at twice that excess (see :mod:`core.metrics`).
    max_landing_tilt : float
        A touchdown with ``|psi|`` above this (rad) is a crash.
    pad_half_width : float
        A soft touchdown with ``|x|`` at most this (px) is on the pad: landed.
    """

    g: float = 490.5
    a_y: float = 200.0
    b_psi: float = 5.0
    dt: float = 0.033
    x_bounds: tuple[float, float] = (-512.0, 512.0)
    y_bounds: tuple[float, float] = (0.0, 768.0)
    u_max: float = 1.0
    x0_x_range: tuple[float, float] = (-412.0, 412.0)
    x0_y_range: tuple[float, float] = (568.0, 668.0)
    max_landing_speed: float = 100.0
    soft_landing_speed: float = 50.0
    max_landing_tilt: float = 0.3
    pad_half_width: float = 64.0

    @classmethod
    def from_dict(cls, values: dict) -> PlantParams:
        """Build from a mapping, refusing unknown keys."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"unknown plant parameter(s) {unknown}; known: {sorted(known)}"
            )
        converted = {
            k: tuple(float(e) for e in v) if isinstance(v, (list, tuple)) else float(v)
            for k, v in values.items()
        }
        return cls(**converted)


@dataclass(frozen=True)
class Touchdown:
    """Ground contact: the state at contact and how it is classified."""

    speed: float  # vertical speed at contact, px/s (positive = downward)
    x: float  # horizontal position at contact, px
    tilt: float  # |psi| at contact, rad
    landed: bool  # soft, level and on the pad
    crashed: bool  # too fast or too tilted
    forfeit: float = 0.0  # fraction of the remaining trial forfeited, in [0, 1]


def touchdown_rule(speed: float, tilt: float, offset: float, max_speed: float, soft_speed: float,
                   max_tilt: float, pad_half_width: float) -> tuple[bool, bool, float]:
    """The one definition of how a touchdown is judged (:class:`PlantParams` holds the limits).

    Plain scalar arithmetic, so that the task-aware arbitration loss compiles this same
    function into its kernel (:mod:`core.loss`).

    Parameters
    ----------
    speed : float
        Vertical speed at contact, px/s, positive downward.
    tilt : float
        ``|psi|`` at contact, rad.
    offset : float
        ``|x|`` at contact, px.
    max_speed, soft_speed, max_tilt, pad_half_width : float
        ``PlantParams.max_landing_speed``, ``soft_landing_speed``, ``max_landing_tilt`` and
        ``pad_half_width``.

    Returns
    -------
    crashed : bool
        Too fast or too tilted.
    landed : bool
        Not crashed and on the pad.
    forfeit : float
        Fraction of the rest of the trial forfeited, in [0, 1] (see :mod:`core.metrics`).
    """
    tilted = tilt > max_tilt
    crashed = speed > max_speed or tilted
    landed = not crashed and offset <= pad_half_width
    if tilted:
        forfeit = 1.0
    else:
        forfeit = min(max((speed - soft_speed) / (2.0 * (max_speed - soft_speed)), 0.0), 1.0)
    return crashed, landed, forfeit


def domain_rule(X: np.ndarray, x_lo: float, x_hi: float, y_hi: float) -> None:
    """The one definition of the walls and the ceiling (the ground is :func:`touchdown_rule`'s).

    A state past a wall is put back on it with no horizontal speed; past the ceiling, on it
    with no upward speed. :meth:`PlanarQuadrotor.step_many` applies it to its stacked states
    and :meth:`PlanarQuadrotor.step` is ``step_many`` of one state. The hybrid guard's
    saturated prediction restates it lane by lane in its kernel (:mod:`core.saturated_kernel`;
    ``tests/core/test_saturated_loss.py`` checks it against the plant step by step).

    Parameters
    ----------
    X : ndarray, shape (S, 6)
        States after the step, changed in place.
    x_lo, x_hi, y_hi : float
        ``PlantParams.x_bounds`` and the ceiling ``PlantParams.y_bounds[1]``.
    """
    px = X[:, 0]
    out = (px < x_lo) | (px > x_hi)
    if out.any():
        X[out, 0] = np.minimum(np.maximum(px[out], x_lo), x_hi)
        X[out, 2] = 0.0
    ceiling = X[:, 1] > y_hi
    if ceiling.any():
        X[ceiling, 1] = y_hi
        X[ceiling, 3] = np.minimum(X[ceiling, 3], 0.0)


@dataclass(frozen=True)
class PlantStep:
    """Result of one :meth:`PlanarQuadrotor.step`."""

    x: np.ndarray  # (6,) next state
    u: np.ndarray  # (2,) input actually applied (clipped)
    touchdown: Touchdown | None  # set on the step that reached the ground


class PlanarQuadrotor:
    """Discrete-time LTI plant ``x(k+1) = A x(k) + B u(k)`` (eq. 1) with the task domain.

    Parameters
    ----------
    params : PlantParams, optional
        Defaults as in the guide (50 px/m scale).

    Attributes
    ----------
    A : ndarray, shape (6, 6)
    B : ndarray, shape (6, 2)
    dt : float
        Sampling interval, s.
    """

    def __init__(self, params: PlantParams | None = None) -> None:
        self.params = params or PlantParams()
        p = self.params
        Ac = np.zeros((N_STATE, N_STATE))
        Ac[0, 2] = 1.0
        Ac[1, 3] = 1.0
        Ac[2, 4] = -p.g
        Ac[4, 5] = 1.0
        Bc = np.zeros((N_STATE, N_INPUT))
        Bc[3, 1] = p.a_y
        Bc[5, 0] = p.b_psi
        # Zero-order hold: expm([[Ac, Bc], [0, 0]] dt) = [[A, B], [0, I]].
        aug = np.zeros((N_STATE + N_INPUT, N_STATE + N_INPUT))
        aug[:N_STATE, :N_STATE] = Ac
        aug[:N_STATE, N_STATE:] = Bc
        phi = expm(aug * p.dt)
        self.A = phi[:N_STATE, :N_STATE]
        self.B = phi[:N_STATE, N_STATE:]
        self.Ac, self.Bc = Ac, Bc
        self.dt = p.dt

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """Clip an input to the bounds ``[-u_max, u_max]^2``."""
        # np.minimum/np.maximum: np.clip's result at a fraction of its call overhead.
        m = self.params.u_max
        return np.minimum(np.maximum(np.asarray(u, dtype=float), -m), m)

    def is_saturated(self, u: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Per-axis flag: ``|u_j|`` at (or beyond) the bound."""
        return np.abs(np.asarray(u, dtype=float)) >= self.params.u_max - tol

    def step(self, x: np.ndarray, u: np.ndarray) -> PlantStep:
        """Advance one sample with clipped input and the state domain (:meth:`step_many` of one).

        Walls at ``x_bounds`` and the ceiling stop the motion across them (the
        velocity component into the wall is zeroed). Reaching ``y <= 0`` is a
        touchdown: the returned state has ``y = 0`` with the contact velocities and
        attitude kept, and ``touchdown`` classifies it (see :class:`PlantParams`).

        Parameters
        ----------
        x : ndarray, shape (6,)
        u : ndarray, shape (2,)
            Requested input; clipped to the bounds before use.
        """
        X, U, touchdowns = self.step_many(np.asarray(x, dtype=float)[None], np.asarray(u, dtype=float)[None])
        return PlantStep(x=X[0], u=U[0], touchdown=touchdowns.get(0))

    def step_many(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[int, Touchdown]]:
        """S plant steps at once (stacked rows): the walls and the ceiling by
        :func:`domain_rule`, the ground by :meth:`classify_touchdown`; :meth:`step` is this of one.

        Parameters
        ----------
        X : ndarray, shape (S, 6)
        U : ndarray, shape (S, 2)
            Requested inputs; clipped to the bounds before use.

        Returns
        -------
        X_next : ndarray, shape (S, 6)
        U_applied : ndarray, shape (S, 2)
        touchdowns : dict
            Row index -> :class:`Touchdown` for the rows that reached the ground.
        """
        p = self.params
        U = self.clip_input(U)
        Xn = X @ self.A.T + U @ self.B.T
        domain_rule(Xn, p.x_bounds[0], p.x_bounds[1], p.y_bounds[1])
        touchdowns = {}
        ground = Xn[:, 1] <= p.y_bounds[0]
        if ground.any():
            for s in np.flatnonzero(ground).tolist():
                Xn[s, 1] = p.y_bounds[0]
                touchdowns[s] = self.classify_touchdown(Xn[s])
        return Xn, U, touchdowns

    def classify_touchdown(self, x: np.ndarray) -> Touchdown:
        """Classify a contact state x (6,) with ``y = 0`` (see :class:`PlantParams`)."""
        p = self.params
        speed, tilt = max(-float(x[3]), 0.0), abs(float(x[4]))
        crashed, landed, forfeit = touchdown_rule(speed, tilt, abs(float(x[0])), p.max_landing_speed,
                                                  p.soft_landing_speed, p.max_landing_tilt, p.pad_half_width)
        return Touchdown(speed=speed, x=float(x[0]), tilt=tilt, landed=landed, crashed=crashed, forfeit=forfeit)

    def sample_initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """Draw x0 from the paper's distribution: x ~ U[-412, 412], y ~ U[568, 668], rest 0."""
        p = self.params
        x0 = np.zeros(N_STATE)
        x0[0] = rng.uniform(*p.x0_x_range)
        x0[1] = rng.uniform(*p.x0_y_range)
        return x0

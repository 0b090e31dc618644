"""One trial as a sans-I/O state machine: the server, bots and offline simulation step it.

``run = TrialRun(plant, arbiter, x0, T)``; each tick ``rec = run.step(u_h)`` applies the
arbiter to the current state, advances the plant, and returns the tick's record (the server
steps many runs at once with :func:`core.batch.step_many`); the trial is over when
``run.done`` (T steps or touchdown). ``run.summary(expert)`` gives the
metrics, with J_ratio against the expert reference from the same x0 (see
:mod:`core.metrics` for the cost after an early touchdown); :func:`trial_metrics` is what a
finished trial stores, online and offline.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from . import metrics
from .expert import ExpertModel
from .plant import PlanarQuadrotor, Touchdown

DEFAULT_STEPS = 300  # ~10 s at 30 Hz


@dataclass(frozen=True)
class TickRecord:
    """What happened at tick k: state x_k, inputs, authority, and the next state."""

    k: int
    x: np.ndarray  # (6,) state at the start of the tick
    u_h: np.ndarray  # (2,) human input (clipped)
    u_a: np.ndarray  # (2,) automation input
    u: np.ndarray  # (2,) shared input applied
    theta: float
    mode: int
    x_next: np.ndarray  # (6,)


@dataclass(frozen=True)
class TrialSummary:
    steps: int
    j_e: float
    j_expert: float
    j_ratio: float
    theta_avg: float
    mode_switches: int
    touched_down: bool
    landed: bool
    crashed: bool
    touchdown_speed: float | None  # px/s
    landing_error: float | None  # |x| at touchdown, px
    time_to_land: float | None  # s

    def to_dict(self) -> dict:
        return asdict(self)

    def to_record(self) -> dict:
        """:meth:`to_dict` for strict JSON storage: non-finite floats (a diverged trial's
        J_ratio) become None."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


class TrialRun:
    """A trial in progress.

    Parameters
    ----------
    plant : PlanarQuadrotor
    arbiter : Manual, MaxwellsDemon or HybridSharedController
        Reset here with x0 and T.
    x0 : ndarray, shape (6,)
    T : int
        Number of steps (states x_0 .. x_T).
    """

    def __init__(self, plant: PlanarQuadrotor, arbiter, x0: np.ndarray, T: int = DEFAULT_STEPS) -> None:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be 6 finite numbers, found {x0!r}")
        if int(T) != T or T < 1:
            raise ValueError(f"T must be a positive integer number of steps, found {T}")
        self.plant, self.arbiter, self.T = plant, arbiter, int(T)
        self.x0 = x0
        self.x = x0.copy()
        self.k = 0
        self.touchdown: Touchdown | None = None
        self.xs = [x0.copy()]
        self.us: list[np.ndarray] = []
        self.thetas: list[float] = []
        arbiter.reset(x0, steps=self.T)

    @property
    def done(self) -> bool:
        return self.k >= self.T or self.touchdown is not None

    def step(self, u_h: np.ndarray) -> TickRecord:
        """One tick: the arbiter on the current state and ``u_h``, then the plant."""
        if self.done:
            raise RuntimeError("the trial is over; start a new TrialRun")
        return self.apply(self.arbiter.step(self.x, u_h))

    def apply(self, d) -> TickRecord:
        """Advance the plant with an arbiter decision made on the current state."""
        if self.done:
            raise RuntimeError("the trial is over; start a new TrialRun")
        res = self.plant.step(self.x, d.u)
        rec = TickRecord(k=self.k, x=self.x, u_h=d.u_h, u_a=d.u_a, u=res.u,
                         theta=d.theta, mode=d.mode, x_next=res.x)
        self.advance(res.x, res.u, d.theta, res.touchdown)
        return rec

    def advance(self, x_next: np.ndarray, u: np.ndarray, theta: float, touchdown: Touchdown | None) -> None:
        """Record a step computed elsewhere (:func:`core.batch.step_many`): x_next (6,), u (2,)."""
        self.x = x_next
        self.xs.append(x_next)
        self.us.append(u)
        self.thetas.append(theta)
        self.touchdown = touchdown
        self.k += 1

    def summary(self, expert: ExpertModel, reference: tuple[np.ndarray, np.ndarray] | float | None = None
                ) -> TrialSummary:
        """Metrics of the trial so far. ``reference``: the expert trajectory from x0, or its cost
        J_e(D_e) (:func:`reference_costs`), precomputed; None: computed here."""
        if self.k == 0:
            raise ValueError("no ticks yet: the trial has no summary")
        td = self.touchdown
        j_n = metrics.trial_cost(np.array(self.xs), np.array(self.us), expert.Q, expert.R, self.T,
                                 forfeit=td.forfeit if td else 0.0)
        j_e = float(reference) if isinstance(reference, (float, np.floating)) else \
            reference_cost(self.plant, expert, self.x0, self.T, reference)
        return TrialSummary(
            steps=self.k, j_e=j_n, j_expert=j_e, j_ratio=metrics.j_ratio(j_n, j_e),
            theta_avg=metrics.theta_avg(self.thetas), mode_switches=metrics.mode_switches(self.thetas),
            touched_down=td is not None, landed=bool(td and td.landed), crashed=bool(td and td.crashed),
            touchdown_speed=td.speed if td else None, landing_error=abs(td.x) if td else None,
            time_to_land=self.k * self.plant.dt if td else None,
        )


def expert_reference(plant: PlanarQuadrotor, expert: ExpertModel, x0: np.ndarray,
                     T: int = DEFAULT_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """The expert's trajectory from x0 (D_e of J_ratio): :func:`expert_references` of one.

    The monitor and the exports draw it; J_ratio's denominator, live and offline alike, is
    :func:`reference_costs` of the same trajectories.

    Returns
    -------
    xs : ndarray, shape (k + 1, 6)
    us : ndarray, shape (k, 2)
        ``k = T`` or the touchdown step.
    """
    return expert_references(plant, expert, np.asarray(x0, dtype=float)[None], T)[0]


def expert_references(plant: PlanarQuadrotor, expert: ExpertModel, x0s: np.ndarray,
                      T: int = DEFAULT_STEPS) -> list[tuple[np.ndarray, np.ndarray]]:
    """The expert's trajectories ``u = clip(K_e x)`` through the plant from S initial states.

    Where the input is unsaturated and the state stays clear of walls, ceiling and ground,
    the closed loop is linear, ``x_{k+j} = (A + B K_e)^j x_k``: each trajectory takes those
    stretches in one product with cached powers; every other step is one stacked
    :meth:`PlanarQuadrotor.step_many` of the trajectories that need it. The result equals the
    step-by-step rollout through :meth:`PlanarQuadrotor.step` to rounding.

    Parameters
    ----------
    x0s : ndarray, shape (S, 6)
    T : int
        Steps of the trial.

    Returns
    -------
    list of (xs (k_s + 1, 6), us (k_s, 2)), one per initial state; ``k_s = T`` or its touchdown step
    """
    K, p = expert.K, plant.params
    T = int(T)
    X = np.array(x0s, dtype=float).reshape(-1, 6)
    S = X.shape[0]
    powers = _closed_loop_powers(plant.A, plant.B, K, T)  # (T, 6, 6): M^1 .. M^T
    lo, hi = p.x_bounds
    xs = np.empty((S, T + 1, 6))
    us = np.empty((S, T, 2))
    xs[:, 0] = X
    k = np.zeros(S, dtype=np.int64)
    steps = np.full(S, T)
    active = np.arange(S)
    while active.size:
        x = X[active]
        U = x @ K.T
        linear = np.abs(U).max(axis=1) <= p.u_max
        jumped = np.zeros(active.size, dtype=bool)
        if linear.any():
            rows = np.flatnonzero(linear)
            left = T - k[active[rows]]  # (m,) steps each trajectory has left
            L = int(left.max())  # one product: the stacked powers (L*6, 6) times the m states
            ahead = (powers[:L].reshape(-1, 6) @ x[rows].T).reshape(L, 6, -1).transpose(2, 0, 1)  # (m, L, 6)
            clear = (ahead[..., 0] >= lo) & (ahead[..., 0] <= hi) & (ahead[..., 1] <= p.y_bounds[1]) & \
                    (ahead[..., 1] > p.y_bounds[0]) & (np.arange(ahead.shape[1]) < left[:, None])
            clear[:, 1:] &= np.abs(ahead[:, :-1] @ K.T).max(axis=2) <= p.u_max  # input into step j
            n = np.where(clear.all(axis=1), ahead.shape[1], clear.argmin(axis=1))
            for j, (r, n_r) in enumerate(zip(rows.tolist(), n.tolist())):
                if n_r:
                    s, k_s = int(active[r]), int(k[active[r]])
                    xs[s, k_s + 1:k_s + 1 + n_r] = ahead[j, :n_r]
                    us[s, k_s:k_s + n_r] = np.vstack([x[r], ahead[j, :n_r - 1]]) @ K.T
                    X[s], k[s] = ahead[j, n_r - 1], k_s + n_r
                    jumped[r] = True
        stepping = np.flatnonzero(~jumped)
        if stepping.size:
            # One plant step each; again while every one of them is still saturated and flying
            # (none could take a linear stretch), without the bookkeeping of a new round.
            at, x_at, U_at = active[stepping], x[stepping], U[stepping]
            while True:
                X_next, U_applied, touchdowns = plant.step_many(x_at, U_at)
                k_at = k[at]
                xs[at, k_at + 1], us[at, k_at] = X_next, U_applied
                k[at] = k_at = k_at + 1
                for i in touchdowns:
                    steps[at[i]] = k_at[i]
                X[at] = x_at = X_next
                U_at = x_at @ K.T
                if touchdowns or (k_at >= steps[at]).any() or (np.abs(U_at).max(axis=1) <= p.u_max).any():
                    break
        going = k[active] < steps[active]
        active = active[going]
    return [(xs[s, :n + 1], us[s, :n]) for s, n in enumerate(steps.tolist())]


@lru_cache(maxsize=16)
def _powers_cached(A: bytes, B: bytes, K: bytes, T: int) -> np.ndarray:
    A_, B_, K_ = (np.frombuffer(b).reshape(shape) for b, shape in ((A, (6, 6)), (B, (6, 2)), (K, (2, 6))))
    M = A_ + B_ @ K_
    out = np.empty((T, 6, 6))
    out[0] = M
    for j in range(1, T):
        out[j] = M @ out[j - 1]
    out.flags.writeable = False
    return out


def _closed_loop_powers(A: np.ndarray, B: np.ndarray, K: np.ndarray, T: int) -> np.ndarray:
    """``(A + B K)^j`` for j = 1..T, shape (T, 6, 6), cached per plant, gain and T."""
    return _powers_cached(np.ascontiguousarray(A, float).tobytes(), np.ascontiguousarray(B, float).tobytes(),
                          np.ascontiguousarray(K, float).tobytes(), T)


def reference_cost(plant: PlanarQuadrotor, expert: ExpertModel, x0: np.ndarray, T: int,
                   reference: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """``J_e(D_e)``: cost of the expert reference from x0, under the same touchdown rule."""
    xs_e, us_e = reference if reference is not None else expert_reference(plant, expert, x0, T)
    forfeit = 0.0
    if len(xs_e) <= T:  # ended by touchdown: the same rule as any other trial
        forfeit = plant.classify_touchdown(xs_e[-1]).forfeit
    return metrics.trial_cost(xs_e, us_e, expert.Q, expert.R, T, forfeit=forfeit)


def reference_costs(plant: PlanarQuadrotor, expert: ExpertModel, x0s: np.ndarray,
                    T: int = DEFAULT_STEPS) -> np.ndarray:
    """``J_e(D_e)`` of S initial states: the trajectories of :func:`expert_references` (one stacked
    call), each costed by :func:`reference_cost`. Shape (S,). The denominator of J_ratio for a
    live session (``server/session/references.py``) and for the offline simulation alike."""
    x0s = np.asarray(x0s, dtype=float).reshape(-1, 6)
    return np.array([reference_cost(plant, expert, x0, T, ref)
                     for x0, ref in zip(x0s, expert_references(plant, expert, x0s, T))])


def trial_metrics(run: TrialRun, expert: ExpertModel, reference: tuple[np.ndarray, np.ndarray] | float | None,
                  stale_ticks: int, expert_model: str | None) -> dict:
    """What a finished trial stores as its metrics, for the live session and offline simulation alike.

    Parameters
    ----------
    run : TrialRun
        The trial, over.
    expert : ExpertModel
        The study's expert (Q, R of J_e and the reference's gain).
    reference : (xs, us), float or None
        Its :func:`expert_reference`, or that trajectory's cost (:func:`reference_costs`);
        computed here when None.
    stale_ticks : int
        Ticks that held zero input because none arrived in time (0 offline).
    expert_model : str or None
        Label of the expert model the study used.

    Returns
    -------
    dict
        :meth:`TrialSummary.to_record` with ``stale_ticks`` and ``expert_model``.
    """
    metrics = run.summary(expert, reference).to_record()
    metrics["stale_ticks"] = int(stale_ticks)
    metrics["expert_model"] = expert_model
    return metrics


def run_trial(plant: PlanarQuadrotor, arbiter, human, x0: np.ndarray, T: int = DEFAULT_STEPS) -> TrialRun:
    """Play one whole trial offline with a simulated human (same loop as the server)."""
    run = TrialRun(plant, arbiter, x0, T)
    human.reset(x0)
    while not run.done:
        run.step(human.act(run.x))
    human.end_trial()
    return run

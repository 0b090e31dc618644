"""One trial as a sans-I/O state machine: the server, bots and offline simulation step it.

``run = TrialRun(plant, arbiter, x0, T)``; each tick ``rec = run.step(u_h)`` applies the
arbiter to the current state, advances the plant, and returns the tick's record; the
trial is over when ``run.done`` (T steps or touchdown). ``run.summary(expert)`` gives the
metrics, with J_ratio against the expert reference from the same x0 (see
:mod:`core.metrics` for the cost after an early touchdown).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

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
        Reset here with x0.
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
        arbiter.reset(x0)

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
        self.x = res.x
        self.xs.append(res.x)
        self.us.append(res.u)
        self.thetas.append(d.theta)
        self.touchdown = res.touchdown
        self.k += 1
        return rec

    def summary(self, expert: ExpertModel, reference: tuple[np.ndarray, np.ndarray] | None = None) -> TrialSummary:
        """Metrics of the trial so far. ``reference``: precomputed expert trajectory."""
        if self.k == 0:
            raise ValueError("no ticks yet: the trial has no summary")
        td = self.touchdown
        j_n = metrics.trial_cost(np.array(self.xs), np.array(self.us), expert.Q, expert.R, self.T,
                                 forfeit=td.forfeit if td else 0.0)
        j_e = reference_cost(self.plant, expert, self.x0, self.T, reference)
        return TrialSummary(
            steps=self.k, j_e=j_n, j_expert=j_e, j_ratio=metrics.j_ratio(j_n, j_e),
            theta_avg=metrics.theta_avg(self.thetas), mode_switches=metrics.mode_switches(self.thetas),
            touched_down=td is not None, landed=bool(td and td.landed), crashed=bool(td and td.crashed),
            touchdown_speed=td.speed if td else None, landing_error=abs(td.x) if td else None,
            time_to_land=self.k * self.plant.dt if td else None,
        )


def step_many(runs: list[TrialRun], u_hs: list) -> list[TickRecord]:
    """One tick of several trials at once; the same records as ``run.step(u_h)`` each.

    Hybrid controllers that share a loss definition (``losses.key``: same plant, expert
    and parameters) have their mode losses evaluated in one stacked computation
    (:meth:`core.loss.ModeLosses.many`), which costs a fraction of separate calls; every
    other arbiter steps on its own.
    """
    decisions: list = [None] * len(runs)
    groups: dict = {}
    for i, (run, u_h) in enumerate(zip(runs, u_hs)):
        if run.done:
            raise RuntimeError(f"trial {i} of the batch is over; start a new TrialRun")
        arb = run.arbiter
        if hasattr(arb, "begin"):
            if arb.begin(run.x, u_h):
                groups.setdefault(arb.losses.key, []).append(i)
            else:
                decisions[i] = arb.end(None)
        else:
            decisions[i] = arb.step(run.x, u_h)
    for idx in groups.values():
        arbs = [runs[i].arbiter for i in idx]
        if len(idx) == 1:
            losses = [arbs[0].losses(arbs[0]._x, arbs[0].K_n)]
        else:
            losses = arbs[0].losses.many(np.array([a._x for a in arbs]), np.array([a.K_n for a in arbs]))
        for i, a, row in zip(idx, arbs, losses):
            decisions[i] = a.end(row)
    return [run.apply(d) for run, d in zip(runs, decisions)]


def expert_reference(plant: PlanarQuadrotor, expert: ExpertModel, x0: np.ndarray,
                     T: int = DEFAULT_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """The expert's trajectory ``u = clip(K_e x)`` from x0 through the plant (D_e of J_ratio).

    Returns
    -------
    xs : ndarray, shape (k + 1, 6)
    us : ndarray, shape (k, 2)
        ``k = T`` or the touchdown step.
    """
    x = np.asarray(x0, float)
    xs, us = [x], []
    for _ in range(T):
        res = plant.step(x, expert.K @ x)
        x = res.x
        xs.append(x)
        us.append(res.u)
        if res.touchdown is not None:
            break
    return np.array(xs), np.array(us)


def reference_cost(plant: PlanarQuadrotor, expert: ExpertModel, x0: np.ndarray, T: int,
                   reference: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """``J_e(D_e)``: cost of the expert reference from x0, under the same touchdown rule."""
    xs_e, us_e = reference if reference is not None else expert_reference(plant, expert, x0, T)
    forfeit = 0.0
    if len(xs_e) <= T:  # ended by touchdown: the same rule as any other trial
        forfeit = plant.classify_touchdown(xs_e[-1]).forfeit
    return metrics.trial_cost(xs_e, us_e, expert.Q, expert.R, T, forfeit=forfeit)


def run_trial(plant: PlanarQuadrotor, arbiter, human, x0: np.ndarray, T: int = DEFAULT_STEPS) -> TrialRun:
    """Play one whole trial offline with a simulated human (same loop as the server)."""
    run = TrialRun(plant, arbiter, x0, T)
    human.reset(x0)
    while not run.done:
        run.step(human.act(run.x))
    human.end_trial()
    return run

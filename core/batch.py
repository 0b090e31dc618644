"""Many trials stepped as one tick in stacked arrays (the server's shared clock).

``rec = step_many(runs, u_hs)`` gives, row by row, what ``run.step(u_h)`` gives for each run
(to rounding: a stacked product sums in another order): arbiters that share a
``batch_key`` decide together (``decide_many``: stacked clips and expert gains, one batched
estimator update and one stacked loss evaluation for the hybrid controllers), and every run
of a plant advances in one :meth:`PlanarQuadrotor.step_many`. Nothing in any run or
arbiter changes until every decision and plant step of the batch has been computed, so a
failure leaves the whole batch as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .trial import TickRecord, TrialRun


class TickRow(NamedTuple):
    """One trial's tick from a :class:`BatchRecord`, as plain Python numbers and lists."""

    k: int
    x: list[float]  # (6,) state at the start of the tick
    u_h: list[float]  # (2,)
    u_a: list[float]  # (2,)
    u: list[float]  # (2,) shared input applied
    theta: float
    mode: int
    x_next: list[float]  # (6,)


@dataclass(frozen=True)
class BatchRecord:
    """One tick of S trials; row s is trial s of the batch (fields as :class:`TickRecord`).

    Attributes
    ----------
    k : ndarray, shape (S,) int
    x, x_next : ndarray, shape (S, 6)
    u_h, u_a, u : ndarray, shape (S, 2)
    theta : ndarray, shape (S,)
    mode : ndarray, shape (S,) int
    losses : ndarray, shape (S, 3)
        The hybrid guard's loss of the modes theta = 1, 0.5, 0 (``inf``: not eligible; NaN: not
        evaluated this tick, or not a hybrid arbiter).
    recoverable : ndarray, shape (S,)
        1.0 / 0.0 whether the guard's recoverability test passed for the chosen mode; NaN: not
        evaluated.
    """

    k: np.ndarray
    x: np.ndarray
    u_h: np.ndarray
    u_a: np.ndarray
    u: np.ndarray
    theta: np.ndarray
    mode: np.ndarray
    x_next: np.ndarray
    losses: np.ndarray
    recoverable: np.ndarray

    def __len__(self) -> int:
        return len(self.k)

    def record(self, s: int) -> TickRecord:
        """Row s as a :class:`TickRecord` (arrays)."""
        return TickRecord(k=int(self.k[s]), x=self.x[s], u_h=self.u_h[s], u_a=self.u_a[s], u=self.u[s],
                          theta=float(self.theta[s]), mode=int(self.mode[s]), x_next=self.x_next[s])

    def rows(self) -> list[TickRow]:
        """Every row as a :class:`TickRow`: one ``tolist`` per field for the whole batch."""
        return list(map(TickRow._make, zip(self.k.tolist(), self.x.tolist(), self.u_h.tolist(),
                                           self.u_a.tolist(), self.u.tolist(), self.theta.tolist(),
                                           self.mode.tolist(), self.x_next.tolist())))


def step_many(runs: list[TrialRun], u_hs) -> BatchRecord:
    """One tick of S trials at once.

    Parameters
    ----------
    runs : list of TrialRun, length S
        None of them over.
    u_hs : array_like, shape (S, 2)
        Human input of each run (clipped by its arbiter).

    Returns
    -------
    BatchRecord
        Row s equals ``runs[s].step(u_hs[s])`` (to rounding).
    """
    S = len(runs)
    groups: dict = {}  # arbiter batch key -> (rows, arbiters)
    plant = runs[0].plant if S else None
    one_plant = True
    for s, run in enumerate(runs):
        if run.k >= run.T or run.touchdown is not None:
            raise RuntimeError(f"trial {s} of the batch is over; start a new TrialRun")
        arb = run.arbiter
        g = groups.get(key := arb.batch_key)
        if g is None:
            groups[key] = g = ([], [])
        g[0].append(s)
        g[1].append(arb)
        one_plant = one_plant and run.plant is plant
    # Work in group order, so that every group is a contiguous slice of the stacked arrays.
    order = [s for rows, _ in groups.values() for s in rows]
    grouped = order != list(range(S))
    if grouped:
        runs = [runs[s] for s in order]
    X = np.array([run.x for run in runs], dtype=float).reshape(S, -1)
    U_h = np.asarray(u_hs, dtype=float).reshape(S, 2)
    if grouped:
        U_h = U_h[order]
    u_h, u_a, u = np.empty((S, 2)), np.empty((S, 2)), np.empty((S, 2))
    theta, mode = np.empty(S), np.empty(S, dtype=int)
    losses, recoverable = np.full((S, 3), np.nan), np.full(S, np.nan)
    commits, start = [], 0
    for rows, arbiters in groups.values():
        ix = slice(start, start + len(rows))
        start += len(rows)
        d, commit = type(arbiters[0]).decide_many(arbiters, X[ix], U_h[ix])
        u_h[ix], u_a[ix], u[ix], theta[ix], mode[ix] = d.u_h, d.u_a, d.u, d.theta, d.mode
        if d.losses is not None:
            losses[ix] = d.losses
        if d.recoverable is not None:
            recoverable[ix] = d.recoverable
        commits.append(commit)
    if one_plant:
        X_next, U, touchdowns = plant.step_many(X, u)
    else:
        X_next, U, touchdowns = np.empty_like(X), np.empty_like(u), {}
        by_plant: dict = {}
        for s, run in enumerate(runs):
            by_plant.setdefault(id(run.plant), (run.plant, []))[1].append(s)
        for p, rows in by_plant.values():
            X_next[rows], U[rows], td = p.step_many(X[rows], u[rows])
            touchdowns.update((rows[i], t) for i, t in td.items())
    # Everything is computed: now change the arbiters and the runs.
    for commit in commits:
        commit()
    k = np.array([run.k for run in runs], dtype=int)
    for s, (run, th, x_next, u_s) in enumerate(zip(runs, theta.tolist(), X_next, U)):
        run.advance(x_next, u_s, th, touchdowns.get(s) if touchdowns else None)
    rec = BatchRecord(k=k, x=X, u_h=u_h, u_a=u_a, u=U, theta=theta, mode=mode, x_next=X_next,
                      losses=losses, recoverable=recoverable)
    if grouped:  # back to the callers' order
        back = np.argsort(order)
        rec = BatchRecord(*(getattr(rec, f)[back] for f in BatchRecord.__dataclass_fields__))
    return rec

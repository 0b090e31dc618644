"""30 Hz clocks that step sessions on absolute monotonic deadlines.

:class:`SharedClock` (default): one task per process. Sessions are spread over ``slots``
phase groups (the least-loaded slot on joining) so a batch is a fraction of all sessions;
slot j of period k has the deadline ``start + (k + j / slots) * dt``. Each group is stepped in
one synchronous batch (inputs of all, one :func:`core.batch.step_many`, outputs of all); sends
only enqueue, so a slow client never delays the batch. Sessions call :meth:`SharedClock.poll`
as they handle each client frame, so a due group runs before the rest of a burst of frames.
:class:`PerSessionClock`: one sleeping task per session (measured against in bench/load.py).
Neither clock ever sleeps "dt after the work": a late tick is followed by an on-time one, and
missed deadlines are caught up (stepped at once), never skipped. What a tick's rows become
(stored ticks) is the ``record`` hook's business (the sessions': ``server.session.adapter.record_ticks``).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from typing import Protocol

from core.batch import BatchRecord, TickRow, step_many

from .gc_pacing import CollectorPacing

log = logging.getLogger("hsc.clock")


class Tickable(Protocol):
    """A session as the clocks see it (server.session.adapter.ParticipantSession)."""

    def begin_tick(self, deadline: float): ...  # -> (TrialRun, u_h) or None

    def end_tick(self, row: TickRow, deadline: float): ...  # streams the tick's row; -> what record keeps

    def tick_failed(self) -> None: ...  # its step raised: end the session, keep its data


#: ``record(sessions, batch, rows, kept)``: after the sessions of a batched tick have streamed their
#: rows, what is kept of it (the sessions' stored ticks); ``kept``: what each ``end_tick`` returned
#: (None where it raised).
Record = Callable[[list, BatchRecord, list[TickRow], list], None]


class LatenessStats:
    """Histogram of tick lateness since the last :meth:`take`, for the stats endpoint.

    Bins of ``resolution`` seconds up to ``limit`` (later ticks share the last bin; the
    maximum is kept exactly): :meth:`add` is O(1) on the tick path and :meth:`take` costs
    the same for any number of ticks (sorting a list of every sample stalled the loop for
    ~15 ms per call at 300 sessions). Quantiles are the upper edge of their bin.
    """

    def __init__(self, resolution: float = 50e-6, limit: float = 0.2) -> None:
        self.resolution = resolution
        self._scale = 1.0 / resolution
        self._last = int(limit * self._scale)
        self._bins = [0] * (self._last + 1)
        self.ticks = 0
        self.max = None

    def add(self, lateness: float) -> None:
        self.ticks += 1
        i = int(lateness * self._scale)
        self._bins[i if 0 <= i < self._last else (0 if i < 0 else self._last)] += 1
        if self.max is None or lateness > self.max:
            self.max = lateness

    def take(self) -> dict:
        bins, n, mx = self._bins, self.ticks, self.max
        self._bins, self.ticks, self.max = [0] * (self._last + 1), 0, None
        if not n:
            return {"ticks": 0, "p50": None, "p99": None, "max": None}
        return {"ticks": n, "p50": self._quantile(bins, n, 0.5, mx), "p99": self._quantile(bins, n, 0.99, mx),
                "max": mx}

    def _quantile(self, bins: list[int], n: int, q: float, mx: float) -> float:
        rank, seen = min(n - 1, int(n * q)), 0
        for i, c in enumerate(bins):
            seen += c
            if seen > rank:
                return min((i + 1) * self.resolution, mx) if i < self._last else mx
        return mx


def _step_group(sessions: list, deadline: float, record: Record | None) -> None:
    """Tick a phase group together: inputs, one batched step of all runs, outputs, records.

    One :func:`core.batch.step_many` steps the whole group in stacked arrays. It changes
    nothing unless it succeeds, so when it fails the group is stepped again session by
    session; a session whose own step fails is ended (its data kept), never the others.
    """
    begun = []
    for s in sessions:
        try:
            b = s.begin_tick(deadline)
        except Exception:
            log.exception("session tick failed")
            continue
        if b is not None:
            begun.append((s, b))
    if not begun:
        return
    try:
        batch = step_many([b[0] for _, b in begun], [b[1] for _, b in begun])
    except Exception:
        log.exception("batched step failed; stepping the group's sessions one by one")
        for s, (run, u_h) in begun:
            try:
                one = step_many([run], [u_h])
            except Exception:
                log.exception("session step failed; ending that session")
                s.tick_failed()
                continue
            _emit([s], one, deadline, record)
        return
    _emit([s for s, _ in begun], batch, deadline, record)


def _emit(sessions: list, batch: BatchRecord, deadline: float, record: Record | None) -> None:
    """Each session streams its row of ``batch``; then the tick is recorded (for all at once)."""
    rows = batch.rows()
    kept = []
    for s, row in zip(sessions, rows):
        try:
            kept.append(s.end_tick(row, deadline))
        except Exception:
            log.exception("session tick failed")
            kept.append(None)
    if record is not None:
        record(sessions, batch, rows, kept)


class SharedClock:
    """The default clock; ``gc_pacing``: run the cyclic collector in the gaps between groups
    (:mod:`server.gc_pacing`) instead of wherever allocations trigger it.

    Ticks come before input handling: :meth:`poll`, which every session calls as it handles
    a client frame, steps any group whose deadline has passed right there. A burst of
    frames (after a catch-up, every client answers at once) is handled in one event-loop
    iteration, ~20 µs a frame, and would otherwise hold the next groups back for its whole
    length: with ``poll`` they wait at most one frame.
    """

    def __init__(self, dt: float, slots: int = 8, gc_pacing: bool = True, record: Record | None = None) -> None:
        self.dt, self.slots, self.record = dt, slots, record
        self._groups: list[dict[Tickable, None]] = [{} for _ in range(slots)]
        self._task: asyncio.Task | None = None
        self.start = time.monotonic()
        self.pacing = CollectorPacing() if gc_pacing else None
        self._k, self._j = 0, 0  # the next group to step: slot j of period k
        self._next = math.inf  # its deadline (monotonic s); inf while the clock is not running
        self._stepping = False

    def add(self, session: Tickable) -> None:
        min(self._groups, key=len)[session] = None
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._run(), name="hsc-clock")

    def discard(self, session: Tickable) -> None:
        for g in self._groups:
            g.pop(session, None)

    def __len__(self) -> int:
        return sum(map(len, self._groups))

    def poll(self) -> None:
        """Step the groups that are due, if any (cheap when none is: one clock read)."""
        if time.monotonic() >= self._next:
            self._step_due()

    def _step_due(self) -> None:
        """Step, in order, every group whose deadline has passed (late ones at once: caught
        up, never skipped)."""
        if self._stepping:  # a poll from inside a group's own step
            return
        self._stepping = True
        try:
            while self._next <= time.monotonic():
                deadline, group = self._next, self._groups[self._j]
                self._j += 1
                if self._j == self.slots:
                    self._k, self._j = self._k + 1, 0
                self._next = self.start + self._k * self.dt + self._j * (self.dt / self.slots)
                if group:
                    _step_group(list(group), deadline, self.record)
        finally:
            self._stepping = False

    async def _run(self) -> None:
        self.start = time.monotonic()
        self._k, self._j, self._next = 0, 0, self.start
        pacing = self.pacing
        if pacing is not None:
            pacing.start()
        try:
            while True:
                deadline = self._next
                if pacing is not None:
                    pacing.collect_before(deadline)
                delay = deadline - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                self._step_due()
        finally:
            self._next = math.inf
            if pacing is not None:
                pacing.stop()

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass


class PerSessionClock:
    def __init__(self, dt: float, record: Record | None = None) -> None:
        self.dt, self.record = dt, record
        self._tasks: dict[Tickable, asyncio.Task] = {}

    def add(self, session: Tickable) -> None:
        self._tasks[session] = asyncio.get_running_loop().create_task(self._run(session))

    def discard(self, session: Tickable) -> None:
        task = self._tasks.pop(session, None)
        if task is not None:
            task.cancel()

    def __len__(self) -> int:
        return len(self._tasks)

    def poll(self) -> None:
        """Nothing to do: each session's task keeps its own deadlines."""

    async def _run(self, session: Tickable) -> None:
        start, k = time.monotonic(), 0
        while True:
            deadline = start + k * self.dt
            delay = deadline - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            _step_group([session], deadline, self.record)
            k += 1

    async def stop(self) -> None:
        for s in list(self._tasks):
            self.discard(s)

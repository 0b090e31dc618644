"""Garbage collection in the shared clock's gaps between phase groups, not inside a tick.

CPython's cyclic collector runs whenever enough objects have been allocated, wherever that
happens to be: in the middle of a phase group it stalls every session of the group (gen-0/1
passes of 0.1-3 ms, full passes of tens of ms measured under 300 sessions). With
:class:`CollectorPacing` the automatic collector is off while the clock runs; after each
group the clock asks :meth:`CollectorPacing.collect_before` to run whatever collection is due
(CPython's own generation thresholds) if it fits before the next deadline. Full collections
are bounded to one every ``full_every`` seconds; they are the only pauses left that may be
longer than a gap.
"""

from __future__ import annotations

import gc
import time


class CollectorPacing:
    """Run due collections in the gaps of a clock.

    Parameters
    ----------
    full_every : float
        Seconds between full (generation 2) collections, at least.
    """

    def __init__(self, full_every: float = 60.0) -> None:
        self.threshold0, self.threshold1, _ = gc.get_threshold()
        self.full_every = float(full_every)
        self._last_full = time.monotonic()
        self._cost = [2e-4, 2e-3, 5e-2]  # s: running estimate of one pass per generation
        self.passes = [0, 0, 0]
        self.longest = [0.0, 0.0, 0.0]
        self._was_enabled = False

    def start(self) -> None:
        """Take over from the automatic collector."""
        self._was_enabled = gc.isenabled()
        gc.disable()

    def stop(self) -> None:
        if self._was_enabled:
            gc.enable()

    def due(self, now: float) -> int | None:
        """The generation CPython would collect now (None: nothing due)."""
        count0, count1, _ = gc.get_count()
        if count0 < self.threshold0:
            return None
        if count1 < self.threshold1:
            return 0
        return 2 if now - self._last_full >= self.full_every else 1

    def collect_before(self, deadline: float) -> None:
        """Run the due collection if it is expected to end before ``deadline`` (monotonic s).

        A due collection that does not fit waits for a later gap, unless allocations have
        run far past the threshold (then it runs anyway); a due full collection always runs.
        """
        now = time.monotonic()
        gen = self.due(now)
        if gen is None:
            return
        fits = now + 1.5 * self._cost[gen] < deadline
        if not fits and gen < 2 and gc.get_count()[0] < 20 * self.threshold0:
            return
        t0 = time.perf_counter()
        gc.collect(gen)
        took = time.perf_counter() - t0
        self._cost[gen] = 0.8 * self._cost[gen] + 0.2 * took
        self.passes[gen] += 1
        self.longest[gen] = max(self.longest[gen], took)
        if gen == 2:
            self._last_full = now

    def stats(self) -> dict:
        return {"passes": list(self.passes), "longest_ms": [round(t * 1e3, 3) for t in self.longest]}

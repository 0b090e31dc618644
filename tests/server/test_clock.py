"""The shared clock's parts that need no server: poll steps due groups in order, lateness quantiles."""

from __future__ import annotations

import asyncio
import time

import pytest


class _Recorder:
    """A Tickable that is never in a trial: records the deadlines it was ticked at."""

    def __init__(self, clock=None) -> None:
        self.deadlines, self.clock = [], clock

    def begin_tick(self, deadline):
        self.deadlines.append(deadline)
        if self.clock is not None:
            self.clock.poll()  # from inside a group's step: must not step again
        return None


def test_poll_steps_the_due_groups_at_once_in_order_never_twice():
    from server.clock import SharedClock

    dt, slots = 0.04, 4
    clock = SharedClock(dt, slots, gc_pacing=False)

    async def run():
        sessions = [_Recorder(clock) if j == 0 else _Recorder() for j in range(slots)]  # one per slot
        for s in sessions:
            clock.add(s)
        await asyncio.sleep(0.06)  # the clock task runs its first groups
        before = sum(len(s.deadlines) for s in sessions)
        time.sleep(0.1)  # the loop is held past ~10 deadlines (as by a burst of input frames)
        clock.poll()
        polled_at = time.monotonic()
        after = [list(s.deadlines) for s in sessions]
        await asyncio.sleep(0.1)
        await clock.stop()
        return before, polled_at, after, sessions

    before, polled_at, after, sessions = asyncio.run(run())
    due = [clock.start + k * dt + j * dt / slots for k in range(20) for j in range(slots)]
    due = [d for d in due if d <= polled_at - 1e-3]
    stepped = sorted(d for ds in after for d in ds)
    assert len(stepped) > before + 8, "poll stepped the groups that came due while the loop was held"
    assert stepped[:len(due)] == pytest.approx(due, abs=1e-9), "every due group, in deadline order, once"
    for j, ds in enumerate(after):  # each slot's own deadlines: its phase, one period apart
        assert ds == pytest.approx([clock.start + k * dt + j * dt / slots for k in range(len(ds))], abs=1e-9)
    assert all(s.deadlines == sorted(set(s.deadlines)) for s in sessions)


def test_lateness_quantiles_match_the_sorted_samples_to_a_bin():
    import numpy as np

    from server.clock import LatenessStats

    rng = np.random.default_rng(4)
    samples = np.concatenate([rng.exponential(1e-3, 20000), rng.uniform(0.02, 0.5, 300), [-1e-4]])
    stats = LatenessStats()
    for v in samples.tolist():
        stats.add(v)
    got = stats.take()
    s = np.sort(samples)
    n = len(s)
    assert got["ticks"] == n and got["max"] == s[-1]
    for q, key in ((0.5, "p50"), (0.99, "p99")):
        exact = s[min(n - 1, int(n * q))]
        assert exact <= got[key] <= exact + stats.resolution, (key, exact, got[key])
    assert stats.take() == {"ticks": 0, "p50": None, "p99": None, "max": None}
    stats.add(0.7)  # beyond the last bin: the exact maximum
    assert stats.take()["p99"] == 0.7

"""Parts of the tick loop that need no server: collector pacing, the outbox, the writer's priority."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from server.session import Outbox
from records.store import Store
from server.writer import TickWriter

ROOT = Path(__file__).resolve().parents[2]


# The collector is process-wide and a live test server's clock collects in its own gaps, so the
# pacing is checked in a fresh interpreter.
PACING_CHECKS = r"""
import gc, time, weakref
from server.gc_pacing import CollectorPacing

class Node:
    def __init__(self):
        self.other = self

def garbage(n):
    return [weakref.ref(Node()) for _ in range(n)]  # unreachable cycles, alive until collected

gc.collect()
p = CollectorPacing(full_every=3600)
p.start()
assert not gc.isenabled()
refs = garbage(5 * p.threshold0)
assert all(r() is not None for r in refs), "the automatic collector ran"
p.collect_before(time.monotonic() + 1.0)  # a 1 s gap: the due pass fits
assert sum(p.passes) == 1 and all(r() is None for r in refs), p.passes

refs = garbage(2 * p.threshold0)
p.collect_before(time.monotonic() - 1.0)  # no time left before the deadline: wait
assert sum(p.passes) == 1 and all(r() is not None for r in refs), p.passes
refs += garbage(25 * p.threshold0)  # far past the threshold: runs anyway
p.collect_before(time.monotonic() - 1.0)
assert sum(p.passes) == 2 and all(r() is None for r in refs), p.passes
for _ in range(3 * p.threshold1):
    garbage(p.threshold0 + 10)
    p.collect_before(time.monotonic() + 1.0)
assert p.passes[1] > 0 and p.passes[2] == 0, p.passes  # full passes bounded by full_every
p.stop()
assert gc.isenabled()

q = CollectorPacing(full_every=0.0)
q.start()
for _ in range(3 * q.threshold1):
    garbage(q.threshold0 + 10)
    q.collect_before(time.monotonic() + 1.0)
assert q.passes[2] > 0, q.passes
q.stop()
print("ok", p.stats(), q.stats())
"""


def test_collector_pacing_in_a_fresh_interpreter():
    res = subprocess.run([sys.executable, "-c", PACING_CHECKS], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("ok"), res.stdout + res.stderr


def test_outbox_keeps_control_frames_and_the_newest_states():
    async def run():
        box = Outbox(max_states=3)
        box.put("hello")
        for k in range(10):
            box.put(f"s{k}", state=True)
            if k == 4:
                box.put("trial_end")
        got = [await box.get() for _ in range(len(box))]
        assert got == ["hello", "trial_end", "s7", "s8", "s9"]
        assert box.dropped_states == 7
        waiter = asyncio.create_task(box.get())
        await asyncio.sleep(0)
        assert not waiter.done()
        box.put("s10", state=True)  # wakes the waiting send task
        assert await asyncio.wait_for(waiter, 1) == "s10"

    asyncio.run(run())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice is Linux-only")
def test_the_writer_thread_runs_at_the_lowest_priority(tmp_path):
    mine = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    writer = TickWriter(Store(tmp_path / "db.sqlite3"))
    writer.start()
    try:
        time.sleep(0.05)
        stat = Path(f"/proc/self/task/{writer._thread.native_id}/stat").read_text().rsplit(")", 1)[1].split()
        assert int(stat[16]) == 19, stat[16]  # field 19 of stat: nice
    finally:
        writer.stop()
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == mine, "only the writer's thread"


class _Recorder:
    """A Tickable that is never in a trial: records the deadlines it was ticked at."""

    tick_t = tick_late = tick_stale = 0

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


def test_state_frames_go_out_at_once_and_queue_behind_a_paused_transport():
    """ParticipantSession._send_state against an ASGI send that waits while "paused", as
    uvicorn's does (``await writable.wait()``) when a client stops reading."""
    from server.session import ParticipantSession

    async def run():
        sent, writable = [], asyncio.Event()
        writable.set()

        async def asgi_send(message):
            await writable.wait()
            sent.append(message["text"])

        s = ParticipantSession.__new__(ParticipantSession)  # only the send path is exercised
        s.outbox, s._send, s._sending, s._send_failed = Outbox(max_states=2), asgi_send, False, False
        s._socket = None  # not the platform's uvicorn protocol: the ASGI path
        sender = asyncio.create_task(s._send_loop())
        s._send_state(b"s0")
        assert sent == ["s0"], "sent within the call, no task switch"
        writable.clear()  # the transport pauses
        for k in range(1, 6):
            s._send_state(f"s{k}".encode())
        assert sent == ["s0"] and s._sending
        await asyncio.sleep(0.01)
        assert sent == ["s0"], "nothing overtakes the waiting send"
        writable.set()
        for _ in range(50):
            await asyncio.sleep(0.001)
            if not s._sending and not len(s.outbox):
                break
        assert sent == ["s0", "s1", "s4", "s5"] and s.outbox.dropped_states == 2  # s2, s3 dropped
        s._send_state(b"s6")
        assert sent[-1] == "s6"
        sender.cancel()

    asyncio.run(run())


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

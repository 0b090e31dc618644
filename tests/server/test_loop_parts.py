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
from server.store import Store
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
def test_the_writer_thread_runs_at_a_lower_priority(tmp_path):
    writer = TickWriter(Store(tmp_path / "db.sqlite3"))
    writer.start()
    try:
        time.sleep(0.05)
        tid = writer._thread.native_id
        stat = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        mine = Path(f"/proc/self/task/{threading.get_native_id()}/stat").read_text().rsplit(")", 1)[1].split()
        assert int(stat[16]) == int(mine[16]) + 10 or int(stat[16]) == 19, (stat[16], mine[16])
    finally:
        writer.stop()
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == int(mine[16])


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

"""Parts of the tick loop that need no server: collector pacing, the outbox, the writer's priority."""

from __future__ import annotations

import asyncio
import gc
import os
import sys
import threading
import time
import weakref
from pathlib import Path

import pytest

from server.gc_pacing import CollectorPacing
from server.session import Outbox
from server.store import Store
from server.writer import TickWriter


class Node:
    def __init__(self):
        self.other = self


@pytest.fixture
def pacing():
    p = CollectorPacing(full_every=3600)
    gc.collect()
    p.start()
    try:
        yield p
    finally:
        p.stop()


def cyclic_garbage(n: int) -> list[weakref.ref]:
    refs = []
    for _ in range(n):
        node = Node()
        refs.append(weakref.ref(node))
    return refs  # each Node is unreachable but alive in its cycle until a collection


def test_pacing_turns_the_automatic_collector_off_and_collects_in_gaps(pacing):
    assert not gc.isenabled()
    refs = cyclic_garbage(5 * pacing.threshold0)
    assert all(r() is not None for r in refs), "no automatic collection ran"
    pacing.collect_before(time.monotonic() + 1.0)  # a gap of 1 s: the due pass fits
    assert pacing.passes[0] + pacing.passes[1] == 1
    assert all(r() is None for r in refs)


def test_pacing_waits_for_a_gap_unless_far_behind(pacing):
    refs = cyclic_garbage(2 * pacing.threshold0)
    pacing.collect_before(time.monotonic() - 1.0)  # no time left before the deadline
    assert pacing.passes == [0, 0, 0] and all(r() is not None for r in refs)
    refs += cyclic_garbage(25 * pacing.threshold0)  # far past the threshold: runs anyway
    pacing.collect_before(time.monotonic() - 1.0)
    assert sum(pacing.passes) == 1 and all(r() is None for r in refs)


def test_pacing_bounds_full_collections():
    p = CollectorPacing(full_every=0.0)
    p.start()
    try:
        for _ in range(3 * p.threshold1):  # enough gen-0 passes to make gen 1 due each time
            cyclic_garbage(p.threshold0 + 10)
            p.collect_before(time.monotonic() + 1.0)
        assert p.passes[2] > 0, p.passes
    finally:
        p.stop()
    assert gc.isenabled()
    q = CollectorPacing(full_every=3600.0)
    q.start()
    try:
        for _ in range(3 * q.threshold1):
            cyclic_garbage(q.threshold0 + 10)
            q.collect_before(time.monotonic() + 1.0)
        assert q.passes[2] == 0 and q.passes[1] > 0, q.passes
    finally:
        q.stop()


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

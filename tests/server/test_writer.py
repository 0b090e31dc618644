"""The tick writer on a store whose disk is full: no call is told it was saved unless it was,
no id is handed out before its commit, the data of failed batches is written once space returns.

SQLite: the disk is a real tmpfs filled to the last byte (root); where mounting is impossible,
SQLite's own SQLITE_FULL is provoked on the writer's connection with ``PRAGMA max_page_count``.
PostgreSQL: every COMMIT fails with the server's disk-full error (a deferred constraint trigger
that raises at commit: the statements all succeed, the COMMIT itself does not).
"""

from __future__ import annotations

import asyncio
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from records.status import TrialStatus
from records.backends import open_store
from records.store import Store
from server.health import StoreHealth
from server.writer import StoreUnavailable, TickWriter
from tests.support import SmallDisk, checkpoint_wal

TICK_BYTES = 8 * 31  # 31 float64 a tick, as documented (docs/protocol.md)


class FullDisk:
    """Fills (and frees) the store's disk: a real tmpfs, else an injected SQLITE_FULL."""

    def __init__(self, tmp_path) -> None:
        self.disk = SmallDisk.mount(tmp_path / "disk", 16)
        self.folder = self.disk.path if self.disk else tmp_path / "disk"
        self.conn = None  # the writer's connection, for the fallback

    def open(self) -> Store:
        return Store(self.folder / "hsc.sqlite3")

    async def fill(self, store: Store, writer: TickWriter) -> None:
        if self.disk is not None:
            checkpoint_wal(store.path)  # the next commit must grow the WAL
            self.disk.fill()
        else:
            self.conn = await writer.call(lambda conn: conn)
            pages = self.conn.execute("PRAGMA page_count").fetchone()[0]
            self.conn.execute(f"PRAGMA max_page_count = {pages}")

    def free(self) -> None:
        if self.disk is not None:
            self.disk.free()
        else:
            self.conn.execute("PRAGMA max_page_count = 4294967294")

    def close(self) -> None:
        if self.disk is not None:
            self.disk.umount()


FAIL_COMMITS = """
CREATE FUNCTION fail_commit() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN RAISE EXCEPTION 'could not write: disk full (injected)' USING ERRCODE = 'disk_full'; END $$;
""" + "".join(f"""CREATE CONSTRAINT TRIGGER fail_commit AFTER INSERT OR UPDATE ON {t} DEFERRABLE INITIALLY DEFERRED
FOR EACH ROW EXECUTE FUNCTION fail_commit();
""" for t in ("tick_blocks", "trials", "config"))


class FailingCommits:
    """A PostgreSQL store whose COMMITs fail (disk full) between fill() and free()."""

    def __init__(self, url: str, tmp_path) -> None:
        self.url, self.folder = url, tmp_path

    def open(self) -> Store:
        self.store = open_store(self.url)
        return self.store

    async def fill(self, store: Store, writer: TickWriter) -> None:
        await asyncio.to_thread(lambda: store.connect().executescript(FAIL_COMMITS))

    def free(self) -> None:
        c = self.store.connect()
        c.executescript("".join(f"DROP TRIGGER fail_commit ON {t};" for t in ("tick_blocks", "trials", "config")))
        c.close()

    def close(self) -> None:
        pass


@pytest.fixture(params=["sqlite", "postgresql"])
def full(request, tmp_path):
    f = FullDisk(tmp_path) if request.param == "sqlite" else FailingCommits(request.getfixturevalue("pg_url"), tmp_path)
    yield f
    f.close()


def running_trials(store: Store, n: int) -> tuple[int, list[int]]:
    study = store.create_study("s", {}, seed=1)
    pid = store.add_participant(study["id"], "tok", "novice", 0, ["manual"], 0)
    ids = [store.create_trial(pid, i, 0, "manual", [0.0] * 6, i, 300, 0.033)["id"] for i in range(n)]
    for t in ids:
        store.transition_trial(t, TrialStatus.RUNNING)
    return pid, ids


def block(k0: int, n: int = 5) -> bytes:
    rows = np.zeros((n, TICK_BYTES // 8))
    rows[:, 0] = np.arange(k0, k0 + n)
    return rows.astype("<f8").tobytes()


async def until(cond, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.05)


def test_a_failed_commit_fails_every_call_and_keeps_the_ticks(full):
    store = full.open()
    pid, (a, b) = running_trials(store, 2)
    health = StoreHealth(full.folder, 0)
    writer = TickWriter(store, interval=0.1, health=health)

    async def scenario():
        health.attach(asyncio.get_running_loop())
        writer.start()
        writer.ticks(a, pid, 0, 5, block(0))
        await writer.flush()
        await full.fill(store, writer)
        # One batch: ticks of both trials (more than the pages have room for: the database must grow),
        # a trial insert (its id must not be handed out), a transition.
        for k0 in range(5, 1000, 5):
            writer.ticks(a, pid, k0, 5, block(k0))
        writer.ticks(b, pid, 0, 5, block(0))
        created = writer.call(store.create_trial, pid, 7, 0, "manual", [0.0] * 6, 7, 300, 0.033)
        ended = writer.call(store.transition_trial, a, TrialStatus.COMPLETED, reason="time")
        fence = writer.flush()
        results = await asyncio.wait_for(asyncio.gather(created, ended, fence, return_exceptions=True), 10)
        assert all(isinstance(r, StoreUnavailable) for r in results), results
        assert health.state == "degraded" and "full" in health.write_error
        # A durable call is kept; while the store fails, later calls fail at once (a probe first).
        interrupted = writer.call(store.transition_trial, b, TrialStatus.INTERRUPTED, reason="x", durable=True)
        t0 = time.monotonic()
        with pytest.raises(StoreUnavailable):
            await asyncio.wait_for(writer.call(store.get_trial, a), 10)
        assert time.monotonic() - t0 < 5
        assert not interrupted.done()
        full.free()
        await until(lambda: health.ok)
        await asyncio.wait_for(interrupted, 10)
        row = await writer.call(store.create_trial, pid, 8, 0, "manual", [0.0] * 6, 8, 300, 0.033)
        return row

    try:
        row = asyncio.run(scenario())
    finally:
        writer.stop()
    # What a fresh connection sees: every kept tick, in its own trial; the failed calls left nothing.
    db = store.stream_conn()
    ticks = {t: sorted(k0 for (k0,) in db.execute("SELECT k0 FROM tick_blocks WHERE trial_id = ?", (t,)))
             for t in (a, b)}
    assert ticks == {a: list(range(0, 1000, 5)), b: [0]}
    status = dict(db.execute("SELECT id, status FROM trials"))
    assert status[a] == "running" and status[b] == "interrupted"
    assert db.execute("SELECT COUNT(*) FROM trials WHERE idx = 7").fetchone()[0] == 0
    assert status[row["id"]] == "created" and row["idx"] == 8
    assert writer.failed_batches >= 1 and writer.retained == 0
    db.close()
    store.close()


def test_retained_ticks_are_bounded(full):
    store = full.open()
    pid, (a,) = running_trials(store, 1)
    writer = TickWriter(store, interval=0.1, retain_bytes=10 * 5 * TICK_BYTES)

    async def scenario():
        writer.start()
        await full.fill(store, writer)
        for i in range(30):
            writer.ticks(a, pid, 5 * i, 5, block(5 * i))
        with pytest.raises(StoreUnavailable):
            await asyncio.wait_for(writer.flush(), 10)
        full.free()
        await until(lambda: writer.retained == 0 and writer.health.ok)
        await writer.flush()

    try:
        asyncio.run(scenario())
    finally:
        writer.stop()
    stored = [t["k"] for t in store.get_ticks(a)]
    assert writer.dropped_ticks == 100 and len(stored) == 50
    assert stored == list(range(100, 150))  # the oldest were dropped, the newest kept in order
    assert store.get_trial(a)["dropped_ticks"] == 100  # the trial says what it lost, once the store is back
    store.close()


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


def test_waiting_on_a_writer_that_is_not_running_is_an_error(tmp_path):
    """A flush nobody would ever answer (before start, after stop) raises at once."""
    writer = TickWriter(Store(tmp_path / "db.sqlite3"))

    async def flush():
        await writer.flush()

    with pytest.raises(RuntimeError, match="not running"):
        asyncio.run(flush())
    writer.start()
    asyncio.run(asyncio.wait_for(flush(), 5.0))  # running: the fence comes back
    writer.stop()
    with pytest.raises(RuntimeError, match="not running"):
        asyncio.run(flush())

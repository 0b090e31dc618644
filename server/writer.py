"""Batched, ordered writes off the tick path.

Sessions append blocks of tick rows, event rows and small calls (trial transitions) to one
queue; a thread drains it every ``interval`` seconds (deadlines ``interval`` apart, or at once
when a call is queued) and
commits everything drained in one transaction, in order. A ``kill -9`` therefore loses at
most ``interval`` of queued ticks, plus the block a session is still filling.
``await writer.flush()`` returns once everything queued before it is committed.

A batch is committed whole or not at all, and a caller learns its result only after the
commit. The store opens the batch (``Store.begin_write``: SQLite's ``BEGIN IMMEDIATE``, a
plain ``BEGIN`` on PostgreSQL, where several processes' writers commit side by side) and
stores its tick blocks by its fastest safe path (``executemany`` on SQLite, binary ``COPY``
on PostgreSQL). When a batch fails (disk full, I/O error, the PostgreSQL connection lost;
SQLite has then often rolled the transaction back itself, so a ROLLBACK may fail with "no
transaction is active"; a PostgreSQL COMMIT that the server turned into a rollback raises):

- every call and fence in it fails with :class:`StoreUnavailable`: a result such as a new
  trial's id is never handed out before it is committed;
- its tick blocks and events (and *durable* calls, see :meth:`TickWriter.call`) are kept, in
  order, and written first by the next batch that commits: nothing is lost while the store
  recovers, up to ``retain_bytes`` (past that the oldest blocks are dropped, counted, logged,
  and each trial that lost ticks gets them counted in its ``dropped_ticks`` once the store is
  back);
- no connection to be had (PostgreSQL down, restarting) fails the batch the same way;
- the store's health is *degraded*. Until a write succeeds, each batch first tries a
  one-row probe write, failing its calls at once when that fails, and the writer probes on
  its own with back-off (0.25 s doubling to 2 s), so the health returns to ok by itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import queue
import sqlite3
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from .health import StoreHealth
from .threadwork import deliver, lower_priority
from records import ticks
from records.store import UPSERT_CONFIG, Store

log = logging.getLogger("hsc.writer")

_TICK, _EVENT, _CALL, _FENCE = range(4)
MAX_BACKOFF = 2.0


class StoreUnavailable(RuntimeError):
    """A write batch failed (disk full, I/O error): nothing of it was committed."""


class TickWriter:
    def __init__(self, store: Store, interval: float = 0.25, health: StoreHealth | None = None,
                 retain_bytes: int = 64 * 2**20) -> None:
        self.store, self.interval = store, interval
        self.health = health or StoreHealth(store.path.parent if store.path else Path("."), 0)
        self.retain_bytes = retain_bytes
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = threading.Event()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._retained: list = []  # (kind, payload) of failed batches: data and durable calls
        self._retained_size = 0
        self._failures = 0  # consecutive failed batches (or probes)
        self._last_exc: BaseException | None = None
        self.rows_written = 0
        self.commits = 0
        self.failed_batches = 0
        self.refused_blocks = 0  # tick blocks the store refused (no such trial, another's, ended)
        self.dropped_ticks = 0  # retained ticks dropped past retain_bytes

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="hsc-writer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Commit everything queued (if the store takes it), then end the thread."""
        self._stop = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10)

    # -- producers (event-loop thread) -------------------------------------------------------
    def ticks(self, trial_id: int, participant_id: int, k0: int, n: int, data: bytes) -> None:
        """A block: ticks k0 .. k0 + n - 1 of the participant's trial, in the layout of :mod:`records.ticks`."""
        ticks.check_block(n, data)  # checked here: a bad block must never poison a retried batch
        self._q.put((_TICK, (trial_id, participant_id, k0, n, data)))

    def event(self, row: tuple) -> None:
        self._q.put((_EVENT, row))

    def call(self, fn: Callable, *args, durable: bool = False, **kwargs) -> asyncio.Future:
        """Run ``fn(*args, conn=..., **kwargs)`` in order in the writer's transaction; await it.

        The future fails with :class:`StoreUnavailable` when the batch does not commit, or
        with what ``fn`` raised (only that call is rolled back). ``durable=True``: a failed
        batch does not fail the call; it is kept and run again, in order, until a batch with
        it commits (for writes nobody waits for, such as marking a trial interrupted).
        """
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._q.put((_CALL, (fn, args, kwargs, durable, loop, fut)))
        self._wake.set()
        return fut

    def flush(self) -> asyncio.Future:
        """A future done once everything queued before it is committed (or has failed)."""
        if self._thread is None or not self._thread.is_alive():
            # Nothing would ever take the fence off the queue: say so instead of waiting forever.
            raise RuntimeError("the tick writer is not running (start it, e.g. Runtime.start(), before waiting "
                               "for it to commit)")
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._q.put((_FENCE, (loop, fut)))
        self._wake.set()
        return fut

    @property
    def retained(self) -> int:
        """Items of failed batches waiting to be written."""
        return len(self._retained)

    # -- writer thread -------------------------------------------------------------------------
    def _run(self) -> None:
        lower_priority()
        started = time.monotonic()
        while True:
            # A batch starts ``interval`` after the last one started (a deadline, not a sleep
            # after the work): a batch that takes t leaves interval - t to the next, so a queued
            # tick waits at most ~2 x interval, and the store's whole throughput is used first.
            wait = self.interval if not self._failures else min(MAX_BACKOFF, self.interval * 2 ** (self._failures - 1))
            self._wake.wait(max(0.0, started + wait - time.monotonic()))
            self._wake.clear()
            started = time.monotonic()
            stopping = self._stop
            try:
                self._drain()
            except Exception:  # a bug in the writer itself: keep going, the failure is in the log
                log.exception("tick writer batch failed")
            if stopping:
                if self._retained:
                    log.error("stopping with %d item(s) not written (%d tick block(s)): the store kept failing",
                              len(self._retained), sum(k == _TICK for k, _ in self._retained))
                return

    def _take(self) -> list:
        items = []
        while True:
            try:
                items.append(self._q.get_nowait())
            except queue.Empty:
                return items

    def _drain(self) -> None:
        items = self._take()
        if not items and not self._retained and not self._failures:
            return
        with contextlib.ExitStack() as stack:
            try:
                # The batch's one connection (PostgreSQL: from the pool, a broken one replaced); none
                # to be had (the database down) fails the batch like a failed commit: nothing is lost.
                conn = stack.enter_context(self.store.holding())
            except Exception as exc:
                log.error("no store connection for the writer (%d item(s) waiting): %s", len(items) + len(self._retained), exc)
                self._fail(items, exc)
                return
            self._drain_on(conn, items)

    def _drain_on(self, conn, items: list) -> None:
        if self._failures:
            if not self._probe(conn):
                self._fail(items, self._last_exc)
                return
            self._recovered()
        batch, self._retained, self._retained_size = self._retained + items, [], 0
        if not batch:
            return
        done: list = []  # (loop, fut, result, exc), resolved after the commit
        try:
            self._write_batch(conn, batch, done)
        except Exception as exc:
            _rollback(conn)
            log.error("a write batch of %d item(s) failed, nothing of it committed: %s", len(batch), exc)
            self._fail(batch, exc)
            return
        self.commits += 1
        self._recovered()
        for loop, fut, result, exc in done:
            deliver(loop, fut, result, exc)

    def _recovered(self) -> None:
        if self._failures:
            log.warning("the store takes writes again (after %d failed attempt(s))", self._failures)
        self._failures = 0
        self.health.write_ok()

    def _write_batch(self, conn, batch: list, done: list) -> None:
        ticks: list = []
        events: list = []
        self.store.begin_write(conn)
        for kind, payload in batch:
            if kind == _TICK:
                ticks.append(payload)
                continue
            if kind == _EVENT:
                events.append(payload)
                continue
            # Calls and fences see every tick queued before them.
            self._write(conn, ticks, events)
            ticks, events = [], []
            if kind == _CALL:
                fn, args, kwargs, _, loop, fut = payload
                conn.execute("SAVEPOINT call")
                try:
                    result = fn(*args, conn=conn, **kwargs)
                except Exception as exc:
                    if not conn.in_transaction or _storage_error(exc):  # the batch cannot commit
                        raise
                    conn.execute("ROLLBACK TO call")  # just this call; it gets its own error
                    conn.execute("RELEASE call")
                    done.append((loop, fut, None, exc))
                    continue
                conn.execute("RELEASE call")
                done.append((loop, fut, result, None))
            else:
                loop, fut = payload
                done.append((loop, fut, None, None))
        self._write(conn, ticks, events)
        conn.execute("COMMIT")

    def _write(self, conn, ticks: list, events: list) -> None:
        if ticks:
            refused = self.store.insert_tick_bytes(ticks, conn=conn)
            if refused:
                self.refused_blocks += refused
                log.error("%d tick block(s) refused: their trial does not exist, is another participant's, "
                          "or has ended (trials %s)", refused, sorted({b[0] for b in ticks}))
            self.rows_written += sum(b[3] for b in ticks)
        if events:
            self.store.insert_events(events, conn=conn)

    def _probe(self, conn) -> bool:
        """One small write of its own: does the store take writes again?"""
        try:
            self.store.begin_write(conn)
            conn.execute(UPSERT_CONFIG, ("writer_probe", repr(time.time())))
            conn.execute("COMMIT")
            return True
        except Exception as exc:
            _rollback(conn)
            self._last_exc = exc
            return False

    def _fail(self, batch: list, exc: BaseException) -> None:
        """A failed batch (or probe): its calls and fences fail, its data and durable calls are kept."""
        self.failed_batches += bool(batch)
        self._failures += 1
        self._last_exc = exc
        self.health.write_failed(exc)
        err = StoreUnavailable(f"the store could not commit ({exc}); nothing of this write was saved")
        for kind, payload in batch:
            if kind == _TICK or kind == _EVENT or (kind == _CALL and payload[3]):
                self._retained.append((kind, payload))
                self._retained_size += _size(kind, payload)
            elif kind == _CALL:
                deliver(payload[4], payload[5], None, err)
            else:
                deliver(payload[0], payload[1], None, err)
        self._bound_retained()

    def _bound_retained(self) -> None:
        if self._retained_size <= self.retain_bytes:
            return
        keep, by_trial = [], {}
        for kind, payload in self._retained:  # oldest first
            if self._retained_size > self.retain_bytes and kind in (_TICK, _EVENT):
                self._retained_size -= _size(kind, payload)
                if kind == _TICK:
                    by_trial[payload[0]] = by_trial.get(payload[0], 0) + payload[3]
                continue
            keep.append((kind, payload))
        # Each trial that lost ticks says so once the store takes writes again (trials.dropped_ticks):
        # a durable call, kept like the trial's own transitions.
        for trial_id, n in by_trial.items():
            keep.append((_CALL, (self.store.add_dropped_ticks, (trial_id, n), {}, True, None, None)))
        self._retained = keep
        dropped = sum(by_trial.values())
        self.dropped_ticks += dropped
        log.error("the store has been failing for a while: dropped the %d oldest unwritten tick(s) of trial(s) %s "
                  "to keep at most %d MB in memory (counted in each trial's dropped_ticks)", dropped,
                  sorted(by_trial), self.retain_bytes // 2**20)


def _size(kind: int, payload) -> int:
    if kind == _TICK:
        return len(payload[4])
    if kind == _EVENT:
        return 64 + len(payload[4] or "")
    return 256 if payload[4] is not None else 0  # the writer's own counts are not what the bound is for


def _storage_error(exc: BaseException) -> bool:
    """The database could not write (full, I/O, locked, read-only, the connection lost...), as
    opposed to a call's own error (an IllegalTransition, a NotFound, a constraint such as a
    duplicate attempt)."""
    if isinstance(exc, sqlite3.Error):
        return not isinstance(exc, sqlite3.IntegrityError)
    psycopg = sys.modules.get("psycopg")  # loaded only by a PostgreSQL store
    return psycopg is not None and isinstance(exc, psycopg.Error) and not isinstance(exc, psycopg.IntegrityError)


def _rollback(conn) -> None:
    """Roll back what is left of a failed transaction (often nothing: SQLite already did)."""
    if not conn.in_transaction:
        return
    try:
        conn.execute("ROLLBACK")
    except Exception as exc:  # e.g. "cannot rollback - no transaction is active"
        log.warning("rollback after a failed batch: %s", exc)

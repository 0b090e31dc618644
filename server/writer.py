"""Batched, ordered writes off the tick path.

Sessions append blocks of tick rows, event rows and small calls (trial transitions) to one
queue; a thread drains it every ``interval`` seconds (or at once when flushed) and commits
everything drained in one transaction, in order. A ``kill -9`` therefore loses at most
``interval`` of queued ticks, plus the block a session is still filling.
``await writer.flush()`` returns once everything queued before it is committed.
"""

from __future__ import annotations

import asyncio
import logging
import os
import queue
import threading
from collections.abc import Callable

from .store import Store

log = logging.getLogger("hsc.writer")

_TICK, _EVENT, _CALL, _FENCE = range(4)


class TickWriter:
    def __init__(self, store: Store, interval: float = 0.25) -> None:
        self.store, self.interval = store, interval
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = threading.Event()
        self._stop = False
        self._thread: threading.Thread | None = None
        self.rows_written = 0
        self.commits = 0
        self.refused_blocks = 0  # tick blocks the store refused (no such trial, another's, ended)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="hsc-writer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Commit everything queued, then end the thread."""
        self._stop = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10)

    # -- producers (event-loop thread) -------------------------------------------------------
    def ticks(self, trial_id: int, participant_id: int, k0: int, n: int, data: bytes) -> None:
        """A block: ticks k0 .. k0 + n - 1 of the participant's trial, as ``store.tick_table`` rows."""
        self._q.put((_TICK, (trial_id, participant_id, k0, n, data)))

    def event(self, row: tuple) -> None:
        self._q.put((_EVENT, row))

    def call(self, fn: Callable, *args, **kwargs) -> asyncio.Future:
        """Run ``fn(*args, conn=..., **kwargs)`` in order in the writer's transaction; await it."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._q.put((_CALL, (fn, args, kwargs, loop, fut)))
        self._wake.set()
        return fut

    def flush(self) -> asyncio.Future:
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._q.put((_FENCE, (loop, fut)))
        self._wake.set()
        return fut

    # -- writer thread -------------------------------------------------------------------------
    def _run(self) -> None:
        _lower_priority()
        while True:
            self._wake.wait(self.interval)
            self._wake.clear()
            stopping = self._stop
            try:
                self._drain()
            except Exception:  # keep writing later batches; the failure is in the log
                log.exception("tick writer batch failed")
            if stopping:
                return

    def _drain(self) -> None:
        items = []
        while True:
            try:
                items.append(self._q.get_nowait())
            except queue.Empty:
                break
        if not items:
            return
        conn = self.store.conn()
        done: list = []  # (loop, fut, result, exc) resolved after commit
        ticks: list = []
        events: list = []
        conn.execute("BEGIN IMMEDIATE")
        try:
            for kind, payload in items:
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
                    fn, args, kwargs, loop, fut = payload
                    conn.execute("SAVEPOINT call")
                    try:
                        done.append((loop, fut, fn(*args, conn=conn, **kwargs), None))
                        conn.execute("RELEASE call")
                    except Exception as exc:  # roll back just this call, report it to the caller
                        conn.execute("ROLLBACK TO call")
                        conn.execute("RELEASE call")
                        done.append((loop, fut, None, exc))
                else:
                    loop, fut = payload
                    done.append((loop, fut, None, None))
            self._write(conn, ticks, events)
            conn.execute("COMMIT")
            self.commits += 1
        except Exception as exc:
            conn.execute("ROLLBACK")
            for i, (loop, fut, _, _) in enumerate(done):
                done[i] = (loop, fut, None, exc)
            for kind, payload in items:
                if kind in (_CALL, _FENCE) and not any(payload[-1] is d[1] for d in done):
                    done.append((payload[-2], payload[-1], None, exc))
            raise
        finally:
            for loop, fut, result, exc in done:
                loop.call_soon_threadsafe(_resolve, fut, result, exc)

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


def _resolve(fut: asyncio.Future, result, exc) -> None:
    if fut.done():
        return
    if exc is not None:
        fut.set_exception(exc)
    else:
        fut.set_result(result)


def _lower_priority(niceness: int = 19) -> None:
    """Give this thread the lowest OS priority (Linux: per-thread nice 19).

    Its SQLite work runs without the GIL, so on the loop's core the scheduler gives it time
    slices while a phase group waits to run: at nice +10 it still took 4-6 ms from a group
    now and then at 300 sessions. At nice 19 (weight 15 against the loop's 1024) it yields
    almost at once and mostly runs while the loop waits between groups. ``SCHED_IDLE``
    (never run while the loop is runnable) starved it instead: at 350 sessions a trial's
    end waited up to 0.35 s for its commit, against 0.05-0.1 s at nice 19.
    """
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), niceness)
    except (AttributeError, OSError):  # not Linux, or not permitted: keep the default priority
        log.debug("could not lower the writer thread's priority")

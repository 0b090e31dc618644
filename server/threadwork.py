"""What a worker thread of the server needs: a lower OS priority than the event loop, and a way to
hand results back to the loop's futures (the tick writer, :mod:`server.writer`)."""

from __future__ import annotations

import asyncio
import logging
import os
import threading

log = logging.getLogger("hsc.writer")


def deliver(loop: asyncio.AbstractEventLoop | None, fut: asyncio.Future | None, result, exc) -> None:
    """Resolve ``fut`` on its ``loop`` from this thread (None: nobody waits; an error is logged)."""
    if loop is None:  # e.g. the writer's own call (a dropped-ticks count)
        if exc is not None:
            log.error("a write nobody waits for failed: %s", exc)
        return
    try:
        loop.call_soon_threadsafe(resolve, fut, result, exc)
    except RuntimeError:  # the loop is closed: nobody waits any more
        pass


def resolve(fut: asyncio.Future, result, exc) -> None:
    if fut.done():
        return
    if exc is not None:
        fut.set_exception(exc)
    else:
        fut.set_result(result)


def lower_priority(niceness: int = 19) -> None:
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

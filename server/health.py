"""Whether the store can take new trials: ``ok``, or ``degraded`` with the reasons why.

The store is *degraded* while its last write failed (a writer batch or a REST write: disk
full, I/O error), while the data folder's free space is below the floor, or (a shared store)
while the worker cannot reach the database (its once-a-second heartbeat fails: PostgreSQL
down or restarting). The runtime checks the free space at start and every few seconds; the
writer reports each batch. While degraded the sessions start no new trial, and
``GET /api/health`` says so.
"""

from __future__ import annotations

import asyncio
import logging
import os
import threading
import time
from pathlib import Path

MB = 2**20
log = logging.getLogger("hsc")


class StoreHealth:
    """Thread-safe: the writer thread reports batches, the event loop reads and waits."""

    def __init__(self, folder: Path, min_free_bytes: int) -> None:
        self.folder, self.min_free_bytes = Path(folder), int(min_free_bytes)
        self._lock = threading.Lock()
        self.write_error: str | None = None  # the last write's error, while writes fail
        self.unreachable: str | None = None  # why the database cannot be reached, while it cannot
        self.failing_since: float | None = None
        self.free_bytes: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ok: asyncio.Event | None = None

    # -- state -----------------------------------------------------------------------------
    @property
    def ok(self) -> bool:
        return self.write_error is None and self.unreachable is None and not self.low_space

    @property
    def low_space(self) -> bool:
        return self.free_bytes is not None and self.free_bytes < self.min_free_bytes

    @property
    def state(self) -> str:
        return "ok" if self.ok else "degraded"

    def reasons(self) -> list[str]:
        out = []
        if self.write_error is not None:
            out.append(f"writes are failing ({self.write_error})")
        if self.unreachable is not None:
            out.append(f"the database cannot be reached ({self.unreachable})")
        if self.low_space:
            out.append(f"free space in {self.folder} is {self.free_bytes / MB:.1f} MB, below the floor of "
                       f"{self.min_free_bytes / MB:.1f} MB")
        return out

    def describe(self) -> dict:
        return {"state": self.state, "reasons": self.reasons(), "free_mb": None if self.free_bytes is None
                else round(self.free_bytes / MB, 1), "min_free_mb": round(self.min_free_bytes / MB, 1)}

    def message(self) -> str:
        """For participants and logs: why nothing new starts, and that it resumes by itself."""
        return ("the server cannot save data right now (" + "; ".join(self.reasons()) + "); "
                "nothing is lost so far, and it goes on by itself as soon as saving works again")

    # -- reports ---------------------------------------------------------------------------
    def write_failed(self, exc: BaseException) -> None:
        with self._lock:
            if self.write_error is None:
                self.failing_since = time.monotonic()
            self.write_error = str(exc) or type(exc).__name__
        self._notify()

    def write_ok(self) -> None:
        if self.write_error is None:
            return
        with self._lock:
            self.write_error, self.failing_since = None, None
        self._notify()

    def store_unreachable(self, exc: BaseException) -> None:
        with self._lock:
            self.unreachable = (str(exc) or type(exc).__name__).strip().splitlines()[0]
        self._notify()

    def store_reachable(self) -> None:
        if self.unreachable is None:
            return
        with self._lock:
            self.unreachable = None
        self._notify()

    def check_space(self) -> int:
        """Measure the data folder's free space (for an unprivileged process) now."""
        st = os.statvfs(self.folder)
        self.free_bytes = st.f_bavail * st.f_frsize
        self._notify()
        return self.free_bytes

    # -- waiting (event loop) ----------------------------------------------------------------
    async def watch_space(self, interval: float) -> None:
        """Free space in the data folder, every ``interval`` s (statvfs: a few µs); logged when it
        crosses the floor (the runtime's task on a SQLite store)."""
        was_low = self.low_space
        while True:
            await asyncio.sleep(interval)
            try:
                self.check_space()
            except OSError as exc:
                log.error("could not measure the free space in %s: %s", self.folder, exc)
                continue
            if self.low_space != was_low:
                was_low = self.low_space
                if was_low:
                    log.warning("no new trial will start: %s", "; ".join(self.reasons()))
                else:
                    log.warning("free space is above the floor again (%.0f MB)", self.free_bytes / MB)

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        """Call on the event loop that will :meth:`wait_ok`."""
        self._loop, self._ok = loop, asyncio.Event()
        self._sync()

    async def wait_ok(self) -> None:
        while not self.ok:
            if self._ok is None:
                await asyncio.sleep(0.25)
            else:
                await self._ok.wait()

    def _notify(self) -> None:
        loop = self._loop
        if loop is None:
            return
        try:
            loop.call_soon_threadsafe(self._sync)
        except RuntimeError:  # the loop is closed (shutting down)
            pass

    def _sync(self) -> None:
        if self._ok is None:
            return
        if self.ok:
            self._ok.set()
        else:
            self._ok.clear()

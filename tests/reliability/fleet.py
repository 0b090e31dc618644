"""Many bots and a REST poller against a running server, each in a thread, with timed logs.

:class:`Fleet` plays every participant's protocol with :func:`reliability_helpers.timed_play`
on one event loop of its own (until stopped); :class:`Poller` sends REST requests on fresh
connections (so that ``SO_REUSEPORT`` spreads them over the workers) and keeps every status.
"""

from __future__ import annotations

import asyncio
import threading
import time

import httpx

from reliability_helpers import AUTH, Timed, timed_play


class Fleet:
    def __init__(self, url: str, people: list[dict], **play) -> None:
        self.runs = [Timed() for _ in people]
        self._loop = asyncio.new_event_loop()
        self._tasks: list[asyncio.Task] = []

        async def everyone():
            self._tasks = [asyncio.ensure_future(timed_play(url, p["token"], r, **play))
                           for p, r in zip(people, self.runs)]
            await asyncio.gather(*self._tasks, return_exceptions=True)

        self._thread = threading.Thread(target=lambda: self._loop.run_until_complete(everyone()), daemon=True)
        self._thread.start()

    def wait(self, what, timeout: float, why: str, runs: list[Timed] | None = None) -> None:
        """Until ``what(run)`` holds for every run (of ``runs``, default all)."""
        deadline = time.monotonic() + timeout
        while not all(what(r) for r in (self.runs if runs is None else runs)):
            assert time.monotonic() < deadline, f"{why}: {[len(r.ended()) for r in self.runs]} trials ended"
            time.sleep(0.05)

    def ends_between(self, t0: float, t1: float) -> list[int]:
        """Per run, the trial_end messages that arrived in [t0, t1] (monotonic)."""
        return [sum(1 for at, m in r.log if m["type"] == "trial_end" and t0 <= at <= t1) for r in self.runs]

    def stop(self) -> None:
        """Close every bot's socket (as a participant closing the tab) and end the loop."""
        for t in self._tasks:
            self._loop.call_soon_threadsafe(t.cancel)
        self._thread.join(timeout=30)
        assert not self._thread.is_alive(), "the bots did not stop"


class Poller:
    """GET ``paths`` in turn on new connections, ``threads`` at a time, until stopped."""

    def __init__(self, url: str, paths: list[str], threads: int = 2, timeout: float = 15.0) -> None:
        self.url, self.paths, self.timeout = url, paths, timeout
        # (monotonic, path, status, the body's first 2000 characters, Retry-After or None)
        self.log: list[tuple[float, str, int, str, str | None]] = []
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._run, args=(i,), daemon=True) for i in range(threads)]
        for t in self._threads:
            t.start()

    def _run(self, i: int) -> None:
        n = i
        with httpx.Client(base_url=self.url, headers=AUTH, timeout=self.timeout,
                          limits=httpx.Limits(max_keepalive_connections=0)) as c:
            while not self._stop.is_set():
                path = self.paths[n % len(self.paths)]
                n += 1
                try:
                    r = c.get(path)
                    self.log.append((time.monotonic(), path, r.status_code, r.text[:2000],
                                     r.headers.get("retry-after")))
                except httpx.HTTPError as exc:  # no answer at all: kept as status 0
                    self.log.append((time.monotonic(), path, 0, repr(exc), None))
                self._stop.wait(0.05)

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=30)

    def statuses(self, t0: float = 0.0, t1: float = float("inf"), path: str | None = None) -> list[int]:
        return [s for at, p, s, _, _ in self.log if t0 <= at <= t1 and (path is None or p == path)]

"""What a worker of a shared store does for the other workers, and they for it.

Once a second (:meth:`Peers.run`; the store work in a thread):

- **leases**: ``leases.refresh()`` checks the lease connection; after PostgreSQL closed it (a
  restart, a failover, a terminated backend) every held lease is taken again on a new one. A
  lease another connection took meanwhile ends its local session (close 1012: the page
  reconnects and finds where the participant stands);
- **heartbeat**: this worker's live sessions (``live_sessions``) and its row of ``workers`` (its
  session count, a link to its 3D monitor) are published (:mod:`records.live`);
- **recovery**: every 5 s, the running trials that no live session owns are interrupted — only
  once this worker has reached the store for ``LIVE_S`` seconds in a row, so that after an
  outage every live worker has published again and taken its leases again first;
- **health**: a beat that cannot reach the store makes it *degraded* (no new trial starts;
  ``GET /api/health`` says why); the next beat that does makes it ok.

Notices (:mod:`records.notices`) arrive on a thread of their own that ``LISTEN``\\ s on a
connection of its own (back-off 0.25 s doubling to 2 s while it cannot). Each time it listens
anew it reads the store for what it may have missed: the local sessions of participants
withdrawn or deleted meanwhile are ended.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time

from records import notices
from records.live import LIVE_S

log = logging.getLogger("hsc.peers")
BEAT_S = 1.0
RECOVER_EVERY = 5  # beats
LINK_REFRESH_S = 60.0  # a worker's published monitor link is at most this old
MAX_BACKOFF = 2.0


class Peers:
    def __init__(self, rt) -> None:
        self.rt = rt
        self._task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = threading.Event()
        self._listener: threading.Thread | None = None
        self._ending: set[asyncio.Task] = set()
        self._link: tuple[str | None, float] = (None, 0.0)
        self.up_since: float | None = None  # monotonic: the store reached without a failure since then
        self.listening = threading.Event()  # set while the notice connection listens

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.up_since = time.monotonic()
        self._listener = threading.Thread(target=self._listen, name="hsc-notices", daemon=True)
        self._listener.start()
        self._task = self._loop.create_task(self.run())

    async def stop(self) -> None:
        self._stop.set()
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
        if self._listener is not None:
            await asyncio.to_thread(self._listener.join, 5.0)
        try:
            await asyncio.to_thread(self.rt.store.forget_worker, self.rt.worker)
        except Exception as exc:  # the others see its rows go stale instead
            log.warning("could not remove this worker's live rows: %s", exc)

    # -- the beat ---------------------------------------------------------------------------------
    async def run(self) -> None:
        n = 0
        while True:
            await asyncio.sleep(BEAT_S)
            n += 1
            rt, health = self.rt, self.rt.health
            views = [s.describe() for s in rt.sessions]
            try:
                lost = await asyncio.to_thread(self._beat, views, self._monitor_link())
            except Exception as exc:
                if health.unreachable is None:
                    log.warning("cannot reach the store (%s): the sessions go on, nothing new starts until it is "
                                "back", str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
                health.store_unreachable(exc)
                self.up_since = None
                continue
            if self.up_since is None:
                self.up_since = time.monotonic()
                log.warning("the store is reachable again")
            health.store_reachable()
            for pid in lost:
                self.end_local(pid, moved=True)
            if n % RECOVER_EVERY == 0 and time.monotonic() - self.up_since >= LIVE_S:
                try:
                    ids = await asyncio.to_thread(rt.store.recover, None, "worker stopped")
                except Exception as exc:
                    log.warning("could not look for a stopped worker's trials: %s", exc)
                    continue
                if ids:
                    log.warning("marked %d trial(s) of a stopped worker interrupted: %s", len(ids), ids)

    def _beat(self, views: list[dict], link: str | None) -> set[int]:
        store, worker = self.rt.store, self.rt.worker
        lost = store.leases.refresh()
        store.publish_live(worker, views)
        store.publish_worker(worker, len(views), link)
        return lost

    def _monitor_link(self) -> str | None:
        """This worker's monitor link for the others to list, minted anew every minute."""
        mon = self.rt.monitor
        if mon is None:
            return None
        link, at = self._link
        if link is None or time.monotonic() - at > LINK_REFRESH_S:
            link = mon.login_url()
            self._link = (link, time.monotonic())
        return link

    def monitor_links(self, own: dict) -> list[dict]:
        """Every live worker's 3D-monitor link (``worker``, ``url``, ``live`` sessions), this
        one's the fresh ``own`` (GET /api/monitor); a worker without a monitor is left out."""
        rows = {w["worker"]: w for w in self.rt.store.live_workers()}
        out = [{"worker": self.rt.worker, "url": own["url"], "live": own["live"]}]
        for name, w in sorted(rows.items()):
            if name != self.rt.worker and w["monitor_link"]:
                out.append({"worker": name, "url": w["monitor_link"], "live": w["sessions"]})
        return out

    # -- ending sessions --------------------------------------------------------------------------
    def end_local(self, participant_id: int, moved: bool = False) -> bool:
        """End this worker's session of the participant, if it has one (the loop's thread)."""
        session = next((s for s in self.rt.sessions if s.protocol.pid == participant_id), None)
        if session is None:
            return False
        task = asyncio.get_running_loop().create_task(session.end_participation(moved=moved))
        self._ending.add(task)
        task.add_done_callback(self._ending.discard)
        return True

    async def end_elsewhere(self, participant_id: int, reason: str, timeout: float = 10.0) -> bool:
        """Tell every worker to end the participant's session; True once no connection holds its
        lease (its worker has closed it and stored what it wrote), False after ``timeout``."""
        store = self.rt.store
        await asyncio.to_thread(store.notify, "end_session", participant_id=participant_id, reason=reason)
        deadline = time.monotonic() + timeout
        while participant_id not in await asyncio.to_thread(store.leases.unheld, {participant_id}):
            if time.monotonic() > deadline:
                log.warning("participant %d's session elsewhere did not end within %.0f s", participant_id, timeout)
                return False
            await asyncio.sleep(0.05)
        return True

    # -- notices (a thread) -----------------------------------------------------------------------
    def _listen(self) -> None:
        delay, said = 0.25, False
        while not self._stop.is_set():
            try:
                conn = self.rt.store.connect("notices")
                try:
                    conn.raw.execute(f"LISTEN {notices.CHANNEL}")
                    self.listening.set()
                    delay, said = 0.25, False
                    self._loop.call_soon_threadsafe(self._sweep)  # what was missed while not listening
                    while not self._stop.is_set():
                        for n in conn.raw.notifies(timeout=0.5):
                            msg = notices.decode(n.payload)
                            if msg is not None:
                                self._loop.call_soon_threadsafe(self._on_notice, msg)
                finally:
                    self.listening.clear()
                    conn.close()
            except Exception as exc:
                if self._stop.is_set():
                    return
                if not said:
                    log.warning("not listening for the other workers' notices (%s); retrying", exc)
                    said = True
                self._stop.wait(delay)
                delay = min(2 * delay, MAX_BACKOFF)

    def _on_notice(self, msg: dict) -> None:
        if msg["kind"] == "end_session" and self.end_local(msg["participant_id"]):
            log.info("ended participant %d's session: %s on another worker", msg["participant_id"], msg["reason"])

    def _sweep(self) -> None:
        task = asyncio.get_running_loop().create_task(self._end_unenrolled())
        self._ending.add(task)
        task.add_done_callback(self._ending.discard)

    async def _end_unenrolled(self) -> None:
        pids = {s.protocol.pid for s in self.rt.sessions}
        if not pids:
            return
        try:
            active = await asyncio.to_thread(self.rt.store.still_enrolled, pids)
        except Exception as exc:
            log.warning("could not check the live sessions' participants: %s", exc)
            return
        for pid in pids - active:
            self.end_local(pid)

"""The running platform: settings, store, writer, clock, live sessions, loaded studies.

One :class:`Runtime` per app (held in ``app.state.runtime``); nothing module-global. Its
concepts live in their own modules, mixed in: the experimenter's token
(:mod:`server.admin_token`), the studies and their cache (:mod:`server.study_catalogue`),
enrollment, withdrawal and deletion (:mod:`server.participation`), the store's health and the
disk watcher (:mod:`server.health`). This module wires them and owns the lifecycle: start,
the monitor, stop.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import socket
import sys
from typing import TYPE_CHECKING

from core.censored import compile_censored
from core.loss import compile_task_loss
from core.saturated_loss import compile_saturated_loss
from core.plant import PlanarQuadrotor
from records.backends import open_store
from studies.study import LoadedStudy

from .admin_token import AdminToken
from .clock import LatenessStats, PerSessionClock, SharedClock
from .datalock import DataLock
from .health import MB, StoreHealth
from .participation import Participation
from .peers import Peers
from .session.adapter import record_ticks
from .session.context import SessionContext
from .session.registry import LiveSessions
from .settings import Settings
from .study_catalogue import StudyCatalogue
from .throttle import AuthThrottle, SharedBuckets, VisitThrottle
from .writer import TickWriter

if TYPE_CHECKING:
    from .monitor.live import Monitor  # viser is imported only when the monitor is on (start_monitor)

log = logging.getLogger("hsc")


class Runtime(AdminToken, StudyCatalogue, Participation):
    """Owns the data folder while it lives: its lock is taken before the store is touched
    (``lock``: one already taken, e.g. by the CLI) and released by :meth:`stop`."""

    def __init__(self, settings: Settings, lock: DataLock | None = None) -> None:
        self.settings = settings
        target = settings.store_target
        # A SQLite file has one server (the data folder's lock); a shared store has many workers.
        self.lock = lock or (None if target.shared else DataLock.acquire(settings.data_dir, "an hsc server"))
        try:
            self.store = open_store(target, pool_size=settings.db_pool_size)
            self.recovered = self.store.recover()  # the trials no live session of any process owns
            if self.recovered:
                log.warning("marked %d trial(s) interrupted after an unclean stop: %s",
                            len(self.recovered), self.recovered)
            self.generated_token = self._init_admin_token()
            self.default_study_id = self._ensure_default_study()
        except BaseException:
            if hasattr(self, "store"):
                self.store.close()
            if self.lock is not None:
                self.lock.release()
            raise
        # The free-space floor is the data folder's; a shared store's disk is its server's.
        self.health = StoreHealth(settings.data_dir, 0 if target.shared else int(settings.min_free_mb * MB))
        if not target.shared and self.health.check_space() < self.health.min_free_bytes:
            log.warning("no new trial will start: %s", "; ".join(self.health.reasons()))
        self.writer = TickWriter(self.store, settings.flush_interval, self.health,
                                 retain_bytes=int(settings.writer_retain_mb * MB))
        # A shared store's workers count in the same buckets (records.buckets); SQLite's one server in memory.
        shared = (lambda kind: SharedBuckets(self.store, kind)) if target.shared else (lambda kind: None)
        self.auth = AuthThrottle(settings.auth_failures_burst, settings.auth_failures_per_s, buckets=shared("auth"))
        self.visits = VisitThrottle(settings.link_burst, settings.link_per_s, buckets=shared("visit"))  # /s/ links
        self._watch: asyncio.Task | None = None
        self.peers = Peers(self) if target.shared else None  # heartbeat, leases, recovery, notices
        dt = PlanarQuadrotor().dt
        self.clock = (SharedClock(dt, settings.clock_slots, record=record_ticks) if settings.scheduler == "shared"
                      else PerSessionClock(dt, record=record_ticks))
        self.lateness = LatenessStats()
        self.sessions = LiveSessions()  # participant token -> live session
        self.refused_origins: set[str] = set()  # page origins refused on the participant socket (logged once)
        self.monitor: Monitor | None = None  # while running, when settings.monitor
        self._studies: dict[int, LoadedStudy] = {}
        self.worker = f"{socket.gethostname()}:{os.getpid()}"  # this process, among a shared store's workers

    # -- lifecycle -----------------------------------------------------------------------------
    def session_context(self) -> SessionContext:
        """What a participant session may use of the platform (not this whole object)."""
        return SessionContext(self.settings, self.store, self.writer, self.health, self.clock, self.lateness,
                              self.sessions, self.study, self.monitor)

    def start(self) -> None:
        # Worker threads (trial preparation, summaries, the writer) hold the GIL in slices;
        # a short switch interval keeps the tick loop's wake-ups within ~1 ms of the deadline.
        sys.setswitchinterval(0.001)
        # The hybrid guard's kernels (the saturated prediction, the task-aware loss, the
        # censored estimate): compile (or load) them now, not inside the first hybrid tick (a
        # cold compile takes seconds, a cached load ~0.15 s each).
        compile_saturated_loss()
        compile_task_loss()
        compile_censored()
        # Start-up objects (numpy, FastAPI, pydantic models) never die: keep them out of the
        # cyclic GC, whose full passes over them otherwise stall every session for ~100 ms.
        gc.collect()
        gc.freeze()
        self.health.attach(asyncio.get_running_loop())
        loop = asyncio.get_running_loop()
        if self.peers is not None:
            self.peers.start()
        else:
            self._watch = loop.create_task(self.health.watch_space(self.settings.space_check_interval))
        self.writer.start()

    def live_sessions(self) -> list[dict]:
        """Every live session's view: this worker's, and on a shared store the other workers'
        (published within the last seconds), each with its ``worker``."""
        own = [{**s.describe(), "worker": self.worker} for s in self.sessions]
        if not self.store.shared:
            return own
        mine = {v["participant_id"] for v in own}
        return own + [v for v in self.store.live_elsewhere(self.worker) if v["participant_id"] not in mine]

    def start_monitor(self) -> None:
        """Start the viser monitor on its own port and threads (blocks well under a second)."""
        from .monitor.live import Monitor  # viser is imported only when the monitor is on

        public = None if self.settings.monitor_host not in ("0.0.0.0", "::") else self.settings.host
        self.monitor = Monitor(self.store, host=self.settings.monitor_host, public_host=public,
                               link_ttl=self.settings.monitor_link_ttl).start()

    async def stop(self) -> None:
        if self.monitor is not None:
            self.monitor.stop()
            self.monitor = None
        for session in self.sessions:
            await session.shutdown()
        await self.clock.stop()
        if self._watch is not None:
            self._watch.cancel()
        if self.peers is not None:
            await self.peers.stop()
        self.writer.stop()
        self.store.close()
        if self.lock is not None:
            self.lock.release()

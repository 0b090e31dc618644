"""The running platform: settings, store, writer, clock, live sessions, loaded studies.

One :class:`Runtime` per app (held in ``app.state.runtime``); nothing module-global.
"""

from __future__ import annotations

import asyncio
import gc
import hashlib
import hmac
import logging
import os
import secrets
import socket
import sys
from typing import TYPE_CHECKING

from core.expert import ExpertModel
from core.censored import compile_censored
from core.loss import compile_task_loss
from core.saturated_loss import compile_saturated_loss
from core.plant import PlanarQuadrotor
from records.backends import open_store
from studies import plan
from studies import protocol as protocols
from studies.enrollment import enroll, enroll_visitor
from studies.study import LoadedStudy, load_study

from .clock import LatenessStats, PerSessionClock, SharedClock
from .datalock import DataLock
from .health import MB, StoreHealth
from .peers import Peers
from .session.adapter import record_ticks
from .session.context import SessionContext
from .session.registry import LiveSessions
from .settings import ADMIN_TOKEN_ENV, Settings
from .throttle import AuthThrottle, SharedBuckets, VisitThrottle
from .writer import TickWriter

if TYPE_CHECKING:
    from .monitor.live import Monitor  # viser is imported only when the monitor is on (start_monitor)

log = logging.getLogger("hsc")
ADMIN_HASH_KEY = "admin_token_sha256"
DEFAULT_STUDY_NAME = "paper-2022"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    return secrets.token_urlsafe(18)


class TokenMismatch(ValueError):
    """The configured experimenter token is not the one stored in the data folder."""


class Runtime:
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

    # -- auth ----------------------------------------------------------------------------------
    def _init_admin_token(self) -> str | None:
        """The first start stores the hash of the configured token, or of a generated one;
        later starts only check that a configured token is the stored one (replacing it is
        ``hsc token --reset``'s job, never a start's).

        Returns the token in clear only when it was just generated (to print once).
        """
        stored = self.store.get_config(ADMIN_HASH_KEY)
        given = self.settings.admin_token
        if stored is None:
            token = given or new_token()
            self.store.set_config(ADMIN_HASH_KEY, hash_token(token))
            return None if given else token
        if given and not hmac.compare_digest(hash_token(given), stored):
            folder, target = self.settings.data_dir, self.settings.store_target
            where, flag = (str(folder), f"--data {folder}") if not target.shared else (str(target), "--database URL")
            raise TokenMismatch(f"{ADMIN_TOKEN_ENV} is not the experimenter token stored in {where!r}; unset "
                                f"it to keep the stored token, or replace the stored one with `hsc token --reset "
                                f"{flag}` (while no server runs on that store)")
        return None

    def check_admin(self, token: str | None) -> bool:
        expected = self.store.get_config(ADMIN_HASH_KEY)
        return bool(token and expected) and hmac.compare_digest(hash_token(token), expected)

    # -- studies -------------------------------------------------------------------------------
    def _ensure_default_study(self) -> int:
        found = self.store.default_study()
        if found:
            return found["id"]
        s = self.settings
        plant = PlanarQuadrotor()
        protocol = plan.default_protocol(s.trials_per_block, s.trial_steps, s.countdown,
                                         expert_trials=s.trials_per_block)
        expert = plan.fit_default_expert(plant, s.expert_demos, s.expert_seed)
        study = self.store.create_study(DEFAULT_STUDY_NAME, protocol, seed=s.expert_seed,
                                        expert=expert, is_default=True)
        log.info("created the default study %s (id %d)", study["name"], study["id"])
        return study["id"]

    def study(self, study_id: int) -> LoadedStudy:
        """The loaded study (cached; the protocol and expert are fixed once participants run)."""
        rt = self._studies.get(study_id)
        if rt is None:
            rt = self._studies[study_id] = load_study(self.store, study_id)
        return rt

    def session_context(self) -> SessionContext:
        """What a participant session may use of the platform (not this whole object)."""
        return SessionContext(self.settings, self.store, self.writer, self.health, self.clock, self.lateness,
                              self.sessions, self.study, self.monitor)

    def forget_study(self, study_id: int) -> None:
        """Drop the cached study (after its expert model changed): new sessions reload it."""
        self._studies.pop(study_id, None)

    def create_study(self, name: str, protocol: dict, seed: int | None = None, expert: dict | None = None,
                     base: str | dict = protocols.DEFAULT_PROTOCOL) -> dict:
        """A study from the shipped protocol ``base`` (or a .toml path, or a stored protocol: a copy)
        with ``protocol`` overrides."""
        protocol = plan.validate_protocol(protocol, base, self.settings.protocols_dir)
        if expert is None:  # reuse the default study's fitted expert
            expert = self.store.get_study(self.default_study_id)["expert"]
        else:
            ExpertModel.from_dict(PlanarQuadrotor(), expert)  # validate before storing
        seed = secrets.randbits(62) if seed is None else seed
        return self.store.create_study(name, protocol, seed=seed, expert=expert)

    def enroll(self, study_id: int, role: str = "novice") -> dict:
        return enroll(self.store, study_id, new_token(), role)

    def enroll_visitor(self, study_id: int, panel: dict, consent_digest: str | None) -> tuple[dict, bool]:
        """A consenting visitor of the public link: ``(participant, resumed)`` (studies.enrollment)."""
        return enroll_visitor(self.store, study_id, new_token(), panel, consent_digest)

    def protocol_names(self) -> list[str]:
        return protocols.available(self.settings.protocols_dir)

    def set_link(self, study_id: int, is_open: bool) -> dict:
        """Open or close the study's public link (its slug is made the first time, then kept)."""
        return self.store.set_link(study_id, secrets.token_urlsafe(9), is_open)

    def link_url(self, slug: str | None, base: str | None = None) -> str | None:
        return None if slug is None else f"{(base or self.settings.base_url).rstrip('/')}/s/{slug}"

    async def _end_session(self, participant_id: int, reason: str = "withdrawn") -> None:
        """Close a live session of the participant (4403), on this worker or any other (a notice,
        records.notices), and wait until all it wrote is stored."""
        p = await asyncio.to_thread(self.store.get_participant, participant_id)
        if p["token"] in self.sessions:
            await self.sessions[p["token"]].end_participation()
        elif self.peers is not None:
            await self.peers.end_elsewhere(participant_id, reason)
        await self.writer.flush()

    async def withdraw(self, participant_id: int, reason: str | None = None) -> dict:
        """Mark a participant withdrawn: out of the balancing counts from now on; a live session is
        closed (its page shows the refusal) and the link runs nothing more."""
        p = await asyncio.to_thread(self.store.withdraw_participant, participant_id, reason)
        await self._end_session(participant_id)
        return p

    async def delete_participant(self, participant_id: int, reason: str | None = None) -> dict:
        """Erase the participant's rows (after closing a live session); returns the audit row."""
        await asyncio.to_thread(self.store.withdraw_participant, participant_id, "deleting")
        await self._end_session(participant_id, "deleted")
        return await asyncio.to_thread(self.store.delete_participant, participant_id, reason)

    async def delete_study(self, study_id: int, reason: str | None = None) -> dict:
        """Erase a study (not the default one) and everything of its participants."""
        if study_id == self.default_study_id:
            raise ValueError("the default study cannot be deleted (hsc serve's participant links use it); "
                             "delete its participants one by one instead")
        people = await asyncio.to_thread(self.store.list_participants, study_id)
        for p in people:
            if p["withdrawn_at"] is None:
                await asyncio.to_thread(self.store.withdraw_participant, p["id"], "deleting")
            await self._end_session(p["id"], "deleted")
        audit = await asyncio.to_thread(self.store.delete_study, study_id, reason)
        self.forget_study(study_id)
        return audit

    def participant_url(self, token: str, base: str | None = None) -> str:
        return f"{(base or self.settings.base_url).rstrip('/')}/p/{token}"

    # -- lifecycle -----------------------------------------------------------------------------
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
            self._watch = loop.create_task(self._watch_space())
        self.writer.start()

    async def _watch_space(self) -> None:
        """Free space in the data folder, every ``space_check_interval`` s (statvfs: a few µs)."""
        was_low = self.health.low_space
        while True:
            await asyncio.sleep(self.settings.space_check_interval)
            try:
                self.health.check_space()
            except OSError as exc:
                log.error("could not measure the free space in %s: %s", self.settings.data_dir, exc)
                continue
            if self.health.low_space != was_low:
                was_low = self.health.low_space
                if was_low:
                    log.warning("no new trial will start: %s", "; ".join(self.health.reasons()))
                else:
                    log.warning("free space is above the floor again (%.0f MB)", self.health.free_bytes / MB)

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

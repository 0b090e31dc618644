"""The writes a live session waits for, and its waits on the store (docs/protocol.md, *When the
server cannot save*).

Mixed into :class:`server.session.adapter.ParticipantSession`. Each write the protocol's next
step depends on is committed, then the protocol hears of it: a trial's end in the order
:class:`~server.session.actions.TrialEnd` gives (``saved`` or ``not_saved``), a new attempt
(``announce``), answers or a device check (``committed`` or ``not_saved``).
:meth:`Commits._until_ok` waits for a degraded store to be ok again, :meth:`Commits._commit`
awaits a write and queues it again with back-off after a failed batch; the participant is told
once why it waits. Every wait ends at once when the connection goes.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

from ..writer import MAX_BACKOFF, StoreUnavailable
from .actions import CreateTrial, TrialEnd
from .states import SessionState

log = logging.getLogger("hsc.session")


class Commits:
    """Mixed in: the session's ``ctx`` (its ``health``, ``settings``), ``protocol``, ``_act``,
    ``_write``, ``_insert``, ``_queued``, ``tick_failed`` and ``_gone`` (set when the connection closes)."""

    async def _create_then_announce(self, a: CreateTrial) -> None:
        """A new attempt of ``a.step``: its insert's row (the one queued with the last trial's
        completion, if it committed), else inserted here, retried while the store is degraded;
        then announced."""
        row = None
        if a.queued and self._queued is not None:
            queued, self._queued = self._queued, None
            try:
                row = await queued
            except StoreUnavailable:
                pass
        try:
            while row is None:  # no new trial while the store is degraded; retried until it is created
                if not await self._until_ok():
                    return
                row = await self._commit(self._insert(a.args), lambda: self._insert(a.args), "storage_unavailable",
                                         self.ctx.health.message, limit=math.inf)
        except StoreUnavailable:  # the connection closed while retrying
            return
        self.protocol.announce(a.step, row)
        self._act()

    async def _finish(self) -> None:
        """Trial over: its end committed in the protocol's order (:class:`TrialEnd`), then saved.

        The next trial's row is queued with the commit, so both are written in one writer
        transaction: one round trip between trials instead of two (the pause between trials
        was 0.1-0.2 s at p99 with 400 sessions, each round trip waiting on the writer).
        If the commit fails, neither is written; the end is retried (see :meth:`_commit`) and
        the next trial created once it is saved and the store is ok.
        """
        p = self.protocol
        end: TrialEnd = p.trial_over()  # ~0.1 ms, on the loop (see ParticipantProtocol.announce)
        completed = self._write(end.complete)
        created = self._queued = self._insert(end.create) if end.create is not None else None
        try:
            await self._commit(completed, lambda: self._write(end.complete), "saving_failed", p.saving_failed_message,
                               limit=self.ctx.settings.save_retry_seconds)
        except StoreUnavailable:
            # Given up (or the participant left): the end stays queued and is written when the store
            # recovers; the participant is not told it ended, and resumes after it when reconnecting.
            self._write(end.complete, durable=True).add_done_callback(log_failure)
            p.not_saved()
            self._act()
            return
        except Exception:  # a bug (e.g. an illegal transition): said, logged, closed; the trial is kept
            log.exception("could not store the end of trial %s", end.complete.trial_id)
            self.tick_failed()
            return
        finally:
            if created is not None:
                created.add_done_callback(log_failure)
        p.saved(end)  # trial_end, then the next step
        self._act()

    async def _save_then_next(self, save, what: str) -> None:
        """A write the next step waits for (a questionnaire's answers, a device check): committed
        (retried like a trial's end), then the next step; given up: kept (durable) and said.
        ``save(durable=False)`` queues the write."""
        p = self.protocol
        try:
            await self._commit(save(), save, "saving_failed", lambda: f"{what} could not be saved yet; please "
                               "wait: the server keeps trying", limit=self.ctx.settings.save_retry_seconds)
        except StoreUnavailable:
            save(durable=True).add_done_callback(log_failure)
            p.not_saved()
            self._act()
            return
        p.committed()
        self._act()

    async def _until_ok(self) -> bool:
        """Wait until the store is ok (True) or the connection is gone (False); the participant is
        told why (``storage_unavailable``) when it has to wait."""
        health = self.ctx.health
        if health.ok:
            return self.protocol.state is not SessionState.CLOSED
        self.protocol.tell("storage_unavailable", health.message())
        self._act()
        waits = {asyncio.ensure_future(health.wait_ok()), asyncio.ensure_future(self._gone.wait())}
        try:
            await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for w in waits:
                w.cancel()
        return self.protocol.state is not SessionState.CLOSED and health.ok

    async def _commit(self, fut: asyncio.Future, again, code: str, message, limit: float):
        """The result of the writer call ``fut`` once it commits. After a failed batch the call is
        queued again (``again()``) with back-off, 0.25 s doubling to 2 s; the participant is told
        once (error ``code``, ``message()``). Raises StoreUnavailable after ``limit`` seconds,
        or at once when the connection is gone."""
        delay, told, give_up = 0.25, False, time.monotonic() + limit
        while True:
            try:
                return await fut
            except StoreUnavailable:
                if self.protocol.state is SessionState.CLOSED or time.monotonic() + delay > give_up:
                    raise
                if not told:
                    told = True
                    self.protocol.tell(code, message())
                    self._act()
            try:  # sleep, unless the connection goes
                await asyncio.wait_for(self._gone.wait(), delay)
            except TimeoutError:
                pass
            delay = min(2 * delay, MAX_BACKOFF)
            fut = again()


def log_failure(fut: asyncio.Future) -> None:
    """For writes nobody awaits: a bug is logged (a failed batch is logged by the writer)."""
    if not fut.cancelled() and fut.exception() is not None and not isinstance(fut.exception(), StoreUnavailable):
        log.error("trial transition failed: %s", fut.exception())

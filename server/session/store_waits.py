"""A live session's waits on the store (docs/protocol.md, *When the server cannot save*).

Mixed into :class:`server.session.adapter.ParticipantSession`: :meth:`StoreWaits._until_ok`
waits for a degraded store to be ok again, :meth:`StoreWaits._commit` awaits a write and queues
it again with back-off after a failed batch; the participant is told once why it waits. Both
end at once when the connection goes.
"""

from __future__ import annotations

import asyncio
import logging
import time

from ..writer import MAX_BACKOFF, StoreUnavailable
from .states import SessionState

log = logging.getLogger("hsc.session")


class StoreWaits:
    """Mixed in: the session's ``ctx`` (its ``health``), ``protocol``, ``_act`` and ``_gone``
    (set when the connection closes)."""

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

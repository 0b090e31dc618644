"""The participant WebSocket, ``/ws/participant/{token}``: the doors, then a session.

:class:`ParticipantSockets` is ASGI middleware that takes the socket straight to
:func:`participant_endpoint`, so the session exchanges its 30 Hz frames with the server's own
``receive``/``send``, without the routing and exception-handling wrappers every frame would
otherwise pass through (about 3 µs a frame). Every other request goes on to the app.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from studies.lifecycle import needs_consent

from .adapter import ParticipantSession
from .messages import error
from .states import CloseCode

log = logging.getLogger("hsc.session")
#: How long a new connection waits for the same participant's old session to end before it is
#: refused as a second tab (4409): the old one may still be closing after a drop.
RECONNECT_GRACE = 0.5


async def refuse(ws: WebSocket, code: str, message: str, close_code: CloseCode) -> None:
    """Accept only to say why, then close (a browser cannot read an HTTP rejection)."""
    await ws.accept()
    await ws.send_text(error(code, message))
    await ws.close(close_code)


async def refuse_twice(ws: WebSocket) -> None:
    """4409: the participant has a live session (in this process, or another worker's: its lease)."""
    await refuse(ws, "already_connected", "this participant is already connected in another tab or window; "
                 "close it first, then reload", CloseCode.ALREADY_CONNECTED)


async def refuse_for_now(ws: WebSocket, exc: Exception) -> None:
    """1013: the store cannot be reached to open the session; the page reconnects after a while."""
    log.warning("a participant connection waits for the store: %s", exc)
    await refuse(ws, "storage_unavailable", "the server cannot reach its database right now; nothing is lost, "
                 "and this page reconnects by itself in a few seconds", CloseCode.TRY_LATER)


async def participant_endpoint(ws: WebSocket, token: str, receive, send) -> None:
    rt = ws.app.state.runtime
    try:
        await _endpoint(rt, ws, token, receive, send)
    except rt.store.unreachable_errors as exc:  # PostgreSQL down or restarting: never a 500
        if ws.application_state is WebSocketState.CONNECTING:  # not accepted yet: say why
            await refuse_for_now(ws, exc)
        else:
            log.warning("a participant session ended: the store could not be reached (%s)", exc)
            with contextlib.suppress(Exception):
                await ws.close(CloseCode.TRY_LATER)


async def _endpoint(rt, ws: WebSocket, token: str, receive, send) -> None:
    origin = ws.headers.get("origin")
    if origin is not None and origin not in rt.settings.participant_origins:
        # A page of another site (a browser always sends Origin; the bot and scripts send none):
        # refused in the handshake (HTTP 403), before the token is even looked up.
        if len(rt.refused_origins) < 100 and origin not in rt.refused_origins:  # said once per origin
            rt.refused_origins.add(origin)
            log.warning("refused a participant WebSocket from a page of %r (allowed origins: %s; add one with "
                        "--allow-origin)", origin[:200], ", ".join(sorted(rt.settings.participant_origins)))
        await ws.close(code=1008)
        return
    participant = await asyncio.to_thread(rt.store.participant_by_token, token)
    if participant is None:
        await refuse(ws, "unknown_participant", "no participant has this token; check the link you were given",
                     CloseCode.UNKNOWN_PARTICIPANT)
        return
    if participant.get("withdrawn_at") is not None:
        await refuse(ws, "withdrawn", "the experimenter has withdrawn this participation, so this link no longer "
                     "runs trials; your data so far are kept. Contact the experimenter if this is a mistake",
                     CloseCode.WITHDRAWN)
        return
    if needs_consent(participant, rt.study(participant["study_id"]).protocol):  # nothing runs before it
        await refuse(ws, "consent_required", "this participant has not answered the study's consent page yet: open "
                     "the link in a browser", CloseCode.WITHDRAWN)
        return
    if token in rt.sessions:  # a reconnect right after a drop may meet its old session still closing
        try:
            await asyncio.wait_for(rt.sessions[token].ended.wait(), RECONNECT_GRACE)
        except (TimeoutError, KeyError):
            pass
    if token in rt.sessions:
        await refuse_twice(ws)
        return
    session = ParticipantSession(rt.session_context(), ws, participant, receive, send)
    rt.sessions.claim(token, session)  # claimed before the first await below: no double claim
    pid, leases = participant["id"], rt.store.leases
    try:
        taken = await asyncio.to_thread(leases.take, pid)  # the store's lease: a session of another worker?
    except BaseException:
        rt.sessions.release(token, session)
        raise
    if not taken:
        rt.sessions.release(token, session)
        await refuse_twice(ws)
        return
    try:
        if rt.store.shared:  # a trial still running is a dead worker's (its lease was free): interrupted
            await asyncio.to_thread(rt.store.recover, pid, "worker stopped")
        await ws.accept()
        await session.serve()
    except WebSocketDisconnect:
        pass
    finally:
        rt.sessions.release(token, session)
        if session.withdrawn:  # a deletion (on any worker) waits for the lease: all written first
            await asyncio.gather(asyncio.wait_for(rt.writer.flush(), 10.0), return_exceptions=True)
        # After the session's close (its trial's interruption committed): the lease is free.
        await asyncio.to_thread(leases.release, pid)


class ParticipantSockets:
    """ASGI middleware: ``/ws/participant/{token}`` goes straight to :func:`participant_endpoint`."""

    PREFIX = "/ws/participant/"

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "websocket":
            path, root = scope["path"], scope.get("root_path", "")
            if root and path.startswith(root):
                path = path[len(root):]
            token = path[len(self.PREFIX):] if path.startswith(self.PREFIX) else ""
            if token and "/" not in token:
                await participant_endpoint(WebSocket(scope, receive, send), token, receive, send)
                return
        await self.app(scope, receive, send)

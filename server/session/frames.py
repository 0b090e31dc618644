"""A connection's outgoing frames: state frames at once where possible, control frames in order.

:class:`FrameSender` writes a ``state`` frame straight to the socket when nothing is queued
or being sent (:meth:`server.session.socket_protocol.SessionSocketProtocol.write_text`: no
send task, no ASGI send). Where that declines it runs the ASGI send right there, and when that
has to wait (the client is not reading and the transport paused writing) the send task
finishes it and later states queue in the bounded :class:`Outbox` behind it, the oldest
dropped first (counted). Control frames (hello, trial, errors, close) always queue and are
never dropped.
"""

from __future__ import annotations

import asyncio
from collections import deque

from starlette.websockets import WebSocketDisconnect

from .socket_protocol import SessionSocketProtocol
from .states import CloseCode


class Outbox:
    """Per-connection send buffer: control frames always kept, at most ``max_states`` states."""

    def __init__(self, max_states: int) -> None:
        self.max_states = max_states
        self._items: deque[tuple[bool, object]] = deque()
        self._states = 0
        self._waiter: asyncio.Future | None = None  # the send task, when it waits for a frame
        self.dropped_states = 0

    def put(self, text, state: bool = False) -> None:
        if state:
            if self._states >= self.max_states:
                for i, (is_state, _) in enumerate(self._items):
                    if is_state:
                        del self._items[i]
                        break
                self._states -= 1
                self.dropped_states += 1
            self._states += 1
        self._items.append((state, text))
        w = self._waiter
        if w is not None:
            self._waiter = None
            if not w.done():
                w.set_result(None)

    async def get(self):
        while not self._items:
            self._waiter = w = asyncio.get_running_loop().create_future()
            try:
                await w
            finally:
                if self._waiter is w:
                    self._waiter = None
        is_state, text = self._items.popleft()
        if is_state:
            self._states -= 1
        return text

    def __len__(self) -> int:
        return len(self._items)


class _Resume:
    """A send that began in :meth:`FrameSender.state` and had to wait (the transport paused
    writing): the send task finishes it, exactly as a task would run it."""

    __slots__ = ("coro", "waiting")

    def __init__(self, coro, waiting) -> None:
        self.coro, self.waiting = coro, waiting

    async def finish(self) -> None:
        coro, waiting = self.coro, self.waiting
        try:
            while True:
                try:
                    if waiting is None:  # a bare yield
                        await asyncio.sleep(0)
                    else:  # a future: wait for it as a task would (which clears the flag first)
                        waiting._asyncio_future_blocking = False
                        await waiting
                except BaseException as exc:  # cancellation or failure: into the send, as a task would
                    waiting = coro.throw(exc)
                    continue
                waiting = coro.send(None)
        except StopIteration:
            return


class FrameSender:
    """The frames of one connection over its ASGI ``send`` (and its socket's fast path, if any).

    :meth:`run` is the send task; :meth:`put` queues a control frame, :meth:`close` a close
    (after everything queued before it), :meth:`state` sends a state frame.
    """

    def __init__(self, send, max_states: int) -> None:
        self._send = send
        self.socket = SessionSocketProtocol.of(send)  # the fast paths, under the platform's uvicorn config
        self.outbox = Outbox(max_states)
        self.sending = False  # the send task is in the middle of a send
        self.failed = False  # the connection refused a send: stop sending

    def put(self, text: str) -> None:
        self.outbox.put(text)

    def close(self, code: CloseCode) -> None:
        self.outbox.put(code)

    async def run(self) -> None:
        get, send = self.outbox.get, self._send
        try:
            while True:
                item = await get()
                self.sending = True
                try:
                    if type(item) is _Resume:
                        await item.finish()
                    elif isinstance(item, CloseCode):
                        await send({"type": "websocket.close", "code": int(item), "reason": ""})
                        return
                    else:
                        await send({"type": "websocket.send", "text": item})
                finally:
                    self.sending = False
        except (WebSocketDisconnect, RuntimeError, OSError):
            self.failed = True  # the receive loop sees the disconnect and cleans up

    def state(self, payload: bytes) -> None:
        """Send a state frame (UTF-8 JSON) at once when nothing is queued or being sent, else queue it."""
        if self.sending or len(self.outbox) or self.failed:
            if not self.failed:
                self.outbox.put(payload.decode(), state=True)
            return
        if self.socket is not None and self.socket.write_text(payload):
            return
        coro = self._send({"type": "websocket.send", "text": payload.decode()})
        try:
            waiting = coro.send(None)
        except StopIteration:
            return
        except (WebSocketDisconnect, RuntimeError, OSError):
            self.failed = True
            return
        self.sending = True  # until the send task has finished this send
        self.outbox.put(_Resume(coro, waiting))

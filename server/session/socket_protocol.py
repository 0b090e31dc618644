"""uvicorn's sans-I/O WebSocket protocol with two fast paths for the 30 Hz participant frames.

The ASGI path costs more than the frames themselves at 300 sessions. Each input frame is a
message dict, an ``asyncio.Queue`` put and get, a task wake-up and a pause and resume of
the socket's reading (two ``epoll_ctl`` calls). Each state frame is a coroutine, an
``asyncio.Event`` wait and a ``websockets`` ``Frame`` object. Together they are ~15 % of the
server's time. :class:`SessionSocketProtocol` is the protocol class the platform gives
uvicorn (``ws=``, see ``server.cli.uvicorn_config``). It adds:

- :meth:`~SessionSocketProtocol.tap_text`: from then on, text messages go straight to a
  callback as the parser completes them, in order, instead of through the queue. Binary
  messages, invalid UTF-8 and disconnects keep uvicorn's own path. Reading is then never
  paused for the app: the session handles each frame at once, and its rate limit deals with
  floods.
- :meth:`~SessionSocketProtocol.write_text`: writes one unmasked, final text frame (RFC 6455
  §5.2), but only in the state where uvicorn's ``send`` would write it at once: handshake
  done, open, no close sent, transport writable, no extension. In any other state it
  declines, and the caller uses the ASGI ``send``, which then waits, raises or closes as
  usual.

Everything else is uvicorn's. The subclass uses attributes of uvicorn's class
(``frames``, ``curr_msg_data_type``, ``close_sent``, ``writable``, ``read_paused``,
``queue``, ``conn``), so ``pyproject.toml`` bounds uvicorn's version, and
``tests/server/test_socket_protocol.py`` checks both paths against a real server.
"""

from __future__ import annotations

from collections.abc import Callable

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.protocol import State

_TEXT_FIN = 0x81  # FIN bit + text opcode


def frame_header(n: int) -> bytes:
    """Header of an unmasked, final text frame with an ``n``-byte payload (RFC 6455 §5.2)."""
    if n < 126:
        return bytes((_TEXT_FIN, n))
    if n < 65536:
        return bytes((_TEXT_FIN, 126)) + n.to_bytes(2, "big")
    return bytes((_TEXT_FIN, 127)) + n.to_bytes(8, "big")


class SessionSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's ``websockets-sansio`` protocol, plus :meth:`tap_text` and :meth:`write_text`."""

    on_text: Callable[[str], None] | None = None

    @staticmethod
    def of(send) -> SessionSocketProtocol | None:
        """The protocol behind an ASGI ``send`` callable, if it is this class's (else None)."""
        proto = getattr(send, "__self__", None)
        return proto if isinstance(proto, SessionSocketProtocol) else None

    def tap_text(self, on_text: Callable[[str], None]) -> bool:
        """Deliver later text messages to ``on_text(text)`` as they arrive.

        Only taken when no message waits in the ASGI queue, so that nothing is delivered out
        of order; returns whether it was taken (else call again after the next ``receive``).
        ``on_text`` runs inside the protocol's ``data_received``: it must not raise.
        """
        if not self.queue.empty():
            return False
        self.on_text = on_text
        if self.read_paused:  # nothing is queued, so nothing is left to wait for
            self.read_paused = False
            self.transport.resume_reading()
        return True

    def send_receive_event_to_app(self) -> None:
        on_text = self.on_text
        if on_text is None or self.close_sent or self.curr_msg_data_type != "text":
            return super().send_receive_event_to_app()
        frames = self.frames
        try:
            text = (frames[0] if len(frames) == 1 else b"".join(frames)).decode()
        except UnicodeDecodeError:
            return super().send_receive_event_to_app()  # uvicorn's 1007 close
        self.frames = []
        on_text(text)

    def write_text(self, payload: bytes) -> bool:
        """Write ``payload`` (UTF-8) as one text frame; False: not now, use the ASGI send."""
        conn = self.conn
        if (self.disconnected or self.close_sent or not self.handshake_complete or self.initial_response is not None
                or not self.writable.is_set() or conn.state is not State.OPEN or conn.extensions
                or self.transport.is_closing()):
            return False
        self.transport.write(frame_header(len(payload)) + payload)
        return True

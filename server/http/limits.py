"""Size limits on HTTP requests, enforced as the bytes arrive, before the app sees anything.

uvicorn's httptools protocol reads any header and any body: a 64 MB header stalled every
session for 860 ms and cost 197 MB of memory, because the parser keeps growing the header
value it has not finished. :func:`limited_httptools` makes the protocol class the platform
gives uvicorn (``http=``, see ``server.cli.uvicorn_config``):

- the request line and headers may take ``max_header_bytes``: the parser is never fed more
  of a head than that, and a longer head is answered ``431`` and the connection closed;
- a declared ``Content-Length`` above ``max_body_bytes`` is answered ``413`` as soon as the
  headers are parsed (the app never runs), and a chunked body is cut off at the limit the
  same way.

A WebSocket handshake is a request head like any other. uvicorn is pinned to 0.56.x
(``pyproject.toml``) because this subclass uses its parser callbacks; the tests in
``tests/server/test_http_limits.py`` check it against a real server.
"""

from __future__ import annotations

import json

from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol


class LimitedHttpToolsProtocol(HttpToolsProtocol):
    max_header_bytes = 32 * 1024
    max_body_bytes = 2**20

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._in_head = True  # parsing a request line or headers (or waiting for the next request)
        self._head_bytes = 0
        self._body_bytes = 0
        self._refused = False

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        if self._in_head:
            room = self.max_header_bytes - self._head_bytes
            if len(data) > room:
                self._head_bytes += room
                super().data_received(data[:room])
                if self._in_head:  # the head did not end within the limit
                    self._refuse(431, f"the request's headers exceed {self.max_header_bytes} bytes")
                    return
                data = data[room:]
                if not data or self._refused:
                    return
            else:
                self._head_bytes += len(data)
        super().data_received(data)

    def on_headers_complete(self) -> None:
        self._in_head = False
        declared = next((v for k, v in self.headers if k == b"content-length"), None)
        if declared is not None and declared.strip().isdigit() and int(declared) > self.max_body_bytes:
            self._refuse(413, f"the request's body of {int(declared)} bytes exceeds {self.max_body_bytes} bytes")
            return
        self._body_bytes = 0
        super().on_headers_complete()

    def on_body(self, body: bytes) -> None:
        if self._refused:
            return
        self._body_bytes += len(body)
        if self._body_bytes > self.max_body_bytes:
            self._refuse(413, f"the request's body exceeds {self.max_body_bytes} bytes")
            return
        super().on_body(body)

    def on_message_complete(self) -> None:
        if self._refused:
            return
        super().on_message_complete()
        self._in_head, self._head_bytes = True, 0  # a next request on this connection starts its head

    def _refuse(self, status: int, message: str) -> None:
        """Answer ``status`` (unless the app already answered) and close: nothing more is read."""
        self._refused = True
        cycle = self.cycle
        if cycle is not None and not cycle.response_complete:
            cycle.disconnected = True  # the app's receive() ends, its sends are dropped
            cycle.message_event.set()
        if cycle is None or cycle.response_complete or not cycle.response_started:
            body = json.dumps({"detail": message}).encode()  # the one error body (server.http.errors.Error)
            self.transport.write(b"".join([STATUS_LINE[status], b"content-type: application/json\r\n",
                                           b"content-length: ", str(len(body)).encode(), b"\r\n",
                                           b"connection: close\r\n\r\n", body]))
        self.logger.info("refused a request from %s: %s", self.client, message)
        self.transport.close()


def limited_httptools(max_header_bytes: int, max_body_bytes: int) -> type[LimitedHttpToolsProtocol]:
    """The protocol class for uvicorn's ``http=`` with these limits."""
    return type("LimitedHttpToolsProtocol", (LimitedHttpToolsProtocol,),
                {"max_header_bytes": int(max_header_bytes), "max_body_bytes": int(max_body_bytes)})

"""The 3D monitor's door: only the experimenter's browser, from the monitor's own page, gets in.

viser serves its page and its WebSocket on one port with no authentication, and a browser
lets any web page open a WebSocket to a loopback port. :class:`MonitorDoor` checks every
request to that port in the opening handshake, before viser sees it:

- ``GET /login?t=<link token>``: a link from ``GET /api/monitor`` (experimenter token), signed
  and valid for ``link_ttl`` seconds. It is answered with a session cookie (HttpOnly,
  SameSite=Strict, signed, ``session_ttl``) and a redirect to ``/``; the link is out of the
  address bar at once.
- Everything else needs that cookie: the page (else 401, saying where to get a link) and the
  WebSocket (else 403).
- A WebSocket from a browser page must come from the monitor's own origin (``Origin``), and
  every request must name the monitor's own host (``Host``: no DNS rebinding). A client that
  sends no Origin is not a browser page; it still needs the cookie.

The signing key is made per process: a server restart ends every link and cookie.
:func:`install` wraps the ``process_request`` of viser's ``websockets`` server (viser has no
hook of its own: it is found on viser's event loop, so ``pyproject.toml`` bounds viser's
version and ``tests/monitor/test_door.py`` checks the door on a real server).
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import hmac
import http
import secrets
import time
from urllib.parse import parse_qs

import websockets.asyncio.server as ws_server
from websockets.datastructures import MultipleValuesError
from websockets.http11 import Request, Response

from ..http.headers import FRAME_ONLY_HEADERS

SESSION_TTL = 12 * 3600.0


class MonitorDoor:
    def __init__(self, hosts: set[str], link_ttl: float = 600.0, session_ttl: float = SESSION_TTL,
                 key: bytes | None = None) -> None:
        self.hosts = {h.lower() for h in hosts}  # names the monitor may be reached by (no port)
        self.link_ttl, self.session_ttl = link_ttl, session_ttl
        self._key = key or secrets.token_bytes(32)
        self.port: int | None = None  # set by install()

    # -- tokens --------------------------------------------------------------------------------
    def _sign(self, purpose: str, expires: int, nonce: str) -> str:
        mac = hmac.new(self._key, f"{purpose}|{expires}|{nonce}".encode(), hashlib.sha256).digest()
        return base64.urlsafe_b64encode(mac[:24]).decode()

    def _mint(self, purpose: str, ttl: float, now: float | None = None) -> str:
        expires = int((time.time() if now is None else now) + ttl)
        nonce = secrets.token_urlsafe(9)
        return f"{expires}.{nonce}.{self._sign(purpose, expires, nonce)}"

    def _valid(self, purpose: str, token: str | None, now: float | None = None) -> bool:
        if not token or len(token) > 200:
            return False
        expires, _, rest = token.partition(".")
        nonce, _, sig = rest.partition(".")
        if not expires.isdigit() or not hmac.compare_digest(sig, self._sign(purpose, int(expires), nonce)):
            return False
        return int(expires) > (time.time() if now is None else now)

    def link_token(self, now: float | None = None) -> str:
        return self._mint("link", self.link_ttl, now)

    def session_token(self, now: float | None = None) -> str:
        """A session cookie's value (what a non-browser client sends as ``cookie_name``)."""
        return self._mint("session", self.session_ttl, now)

    @property
    def cookie_name(self) -> str:  # per port: cookies are per host, not per port
        return f"hsc_monitor_{self.port}"

    def allowed_origins(self) -> set[str]:
        return {f"http://{h}:{self.port}" for h in self.hosts}

    # -- the handshake ---------------------------------------------------------------------------
    def check(self, connection, request: Request, inner) -> Response | None:
        """``process_request``: a refusal, the login redirect, or viser's own answer."""
        try:
            return self._check(connection, request, inner)
        except MultipleValuesError:  # e.g. two Upgrade headers
            return _text(connection, http.HTTPStatus.BAD_REQUEST, "a header the monitor reads appears twice")

    def _check(self, connection, request: Request, inner) -> Response | None:
        named = request.headers.get_all("Host")
        host = named[0].lower() if len(named) == 1 else ""
        if host.rsplit(":", 1)[0].strip("[]") not in self.hosts or host.rsplit(":", 1)[-1] != str(self.port):
            return _text(connection, http.HTTPStatus.FORBIDDEN, "this monitor answers only by its own address")
        path, _, query = request.path.partition("?")
        if path == "/login":
            if not self._valid("link", (parse_qs(query).get("t") or [None])[0]):
                return _text(connection, http.HTTPStatus.UNAUTHORIZED, "this monitor link is invalid or has expired: "
                             "open the 3D monitor again from the dashboard (or GET /api/monitor)")
            resp = _text(connection, http.HTTPStatus.SEE_OTHER, "to the monitor")
            resp.headers["Location"] = "/"
            resp.headers["Set-Cookie"] = (f"{self.cookie_name}={self.session_token()}; Max-Age={int(self.session_ttl)};"
                                          " Path=/; HttpOnly; SameSite=Strict")
            return resp
        signed_in = self._valid("session", _cookie(request, self.cookie_name))
        if request.headers.get("Upgrade", "").lower() == "websocket":
            origins = request.headers.get_all("Origin")
            if origins and (len(origins) > 1 or origins[0].lower() not in self.allowed_origins()):
                return _text(connection, http.HTTPStatus.FORBIDDEN, "the monitor's socket is open only to its own page")
            if not signed_in:
                return _text(connection, http.HTTPStatus.FORBIDDEN, "the monitor needs the experimenter's link")
            return inner(connection, request) if inner is not None else None
        if not signed_in:
            return _text(connection, http.HTTPStatus.UNAUTHORIZED, "the 3D monitor opens with the experimenter's link: "
                         "use the dashboard's \"3D monitor\" link, or GET /api/monitor with the experimenter token")
        resp = inner(connection, request) if inner is not None else None
        if resp is not None:
            for k, v in FRAME_ONLY_HEADERS.items():
                resp.headers[k] = v
        return resp


def _text(connection, status: http.HTTPStatus, text: str) -> Response:
    resp = connection.respond(status, text + "\n")
    for k, v in FRAME_ONLY_HEADERS.items():
        resp.headers[k] = v
    return resp


def _cookie(request: Request, name: str) -> str | None:
    for header in request.headers.get_all("Cookie"):
        for part in header.split(";"):
            k, _, v = part.strip().partition("=")
            if k == name:
                return v
    return None


def install(viser_server, door: MonitorDoor, timeout: float = 5.0) -> None:
    """Put ``door`` in front of a started ``viser.ViserServer``; then drop any client that got
    in before it (they reconnect through the door). Raises RuntimeError if viser's server
    cannot be found (another viser version): the monitor must not run open."""
    infra = getattr(viser_server, "_websock_server", None)
    loop = getattr(infra, "_background_event_loop", None)
    if loop is None:
        raise RuntimeError("cannot put the monitor behind its door: this viser version is not the one hsc "
                           "was tested with (see pyproject.toml); run with --no-monitor")

    async def find() -> ws_server.Server | None:
        for task in asyncio.all_tasks():
            frame = getattr(task.get_coro(), "cr_frame", None)
            for value in (frame.f_locals.values() if frame is not None else ()):
                if isinstance(value, ws_server.Server):
                    return value
        return None

    server = asyncio.run_coroutine_threadsafe(find(), loop).result(timeout)
    if server is None:
        raise RuntimeError("cannot put the monitor behind its door: viser's websockets server was not found "
                           "(another viser version?); run with --no-monitor")
    door.port = viser_server.get_port()
    inner = server.process_request
    server.process_request = lambda connection, request: door.check(connection, request, inner)
    infra.disconnect_all_clients()

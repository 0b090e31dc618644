"""Request heads and bodies above the limits are refused as they arrive (server.http.limits),
with the one error body; wrong experimenter tokens are rate-limited per address, and the right
token is never refused."""

from __future__ import annotations

import json
import socket

import httpx
import pytest

from server.settings import Settings
from tests.server.conftest import ADMIN
from server.devtools.loopback import free_port, running_app
from tests.support import BACKENDS, database_url

LIMIT = 32 * 1024  # Settings.max_header_bytes (the live fixture's default)


def exchange(url: str, head: bytes, body: bytes = b"") -> tuple[int, bytes]:
    """Send a raw request; the status code and what came back (0: closed without an answer)."""
    host, port = url.split("//")[1].split(":")
    with socket.create_connection((host, int(port)), timeout=10) as s:
        try:
            s.sendall(head + body)
        except OSError:  # reset while sending: read what was answered before
            pass
        data = b""
        try:
            while chunk := s.recv(65536):
                data += chunk
        except OSError:
            pass
    status = int(data.split(b" ", 2)[1]) if data.startswith(b"HTTP/1.1 ") else 0
    return status, data


def get(path: str, extra: bytes = b"") -> bytes:
    return (f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n".encode() + extra + b"Connection: close\r\n\r\n")


def test_a_head_over_the_limit_is_431(live):
    status, data = exchange(live.url, get("/api/health", b"X-Big: " + b"a" * (LIMIT + 10) + b"\r\n"))
    assert status == 431 and b"exceed" in data
    status, _ = exchange(live.url, get("/api/health", b"X-Fine: " + b"a" * (LIMIT // 2) + b"\r\n"))
    assert status == 200
    many = b"".join(b"X-H%d: v\r\n" % i for i in range(LIMIT // 8))  # many small headers count too
    assert exchange(live.url, get("/api/health", many))[0] == 431
    ws = get("/ws/participant/x", b"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
                                   b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nX-Big: " + b"a" * LIMIT + b"\r\n")
    assert exchange(live.url, ws)[0] == 431


def test_a_body_over_the_limit_is_413(live):
    auth = f"Authorization: Bearer {ADMIN}\r\n".encode()
    head = (b"POST /api/studies HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n" + auth
            + b"Content-Length: %d\r\n\r\n" % (2 * 2**20))
    status, data = exchange(live.url, head)  # answered on the headers, before any body byte is sent
    assert status == 413 and b"exceeds" in data
    assert b"content-type: application/json" in data and json.loads(data.split(b"\r\n\r\n", 1)[1])["detail"]
    chunk = b"%x\r\n%s\r\n" % (2**16, b" " * 2**16)
    head = (b"POST /api/studies HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n" + auth
            + b"Transfer-Encoding: chunked\r\n\r\n")
    status, _ = exchange(live.url, head, chunk * 40 + b"0\r\n\r\n")
    assert status == 413
    with live.api() as c:  # ordinary requests on the same server still work
        r = c.post("/api/studies", json={"name": "after-413", "overrides": {"trials_per_condition": 1},
                                         "overrides": {"countdown": 1.0}})
        assert r.status_code == 201
        assert c.get("/api/studies").status_code == 200
    assert httpx.get(live.url + "/api/health").json()["status"] == "ok"


@pytest.fixture(params=BACKENDS)
def limited(request, tmp_path):
    """A server of its own with a small budget of wrong tokens (5 at once, then one each 5 s)."""
    s = Settings.build(environ={}, data_dir=tmp_path, port=free_port(), admin_token=ADMIN, expert_demos=3,
                       auth_failures_burst=5, auth_failures_per_s=0.2, database_url=database_url(request))
    with running_app(s) as rt:
        yield f"http://127.0.0.1:{s.port}", rt


def test_wrong_tokens_are_limited_per_address_and_never_lock_out_the_right_one(limited):
    """Acceptance 5 of issue 23: 100 wrong tokens from 127.0.0.1, then the right one from 127.0.0.1."""
    base, rt = limited
    url = base + "/api/studies"
    with httpx.Client() as c:
        wrong = [c.get(url, headers={"Authorization": f"Bearer wrong-token-{i:04d}"}) for i in range(100)]
        codes = [r.status_code for r in wrong]
        assert codes[:5] == [401] * 5 and codes.count(401) <= 5 + 2, codes  # 0.2 a second refill meanwhile
        refused = [r for r in wrong if r.status_code == 429]
        assert len(refused) >= 90 and all(int(r.headers["retry-after"]) >= 1 for r in refused)
        assert "right token works meanwhile" in refused[-1].json()["detail"]
        right = c.get(url, headers={"Authorization": f"Bearer {ADMIN}"})
        assert right.status_code == 200 and isinstance(right.json(), list)
        assert c.post(url, headers={"Authorization": f"Bearer {ADMIN}"},
                      json={"name": "after-100-wrong", "overrides": {"trials_per_condition": 1}}).status_code == 201
        assert c.get(url, headers={"Authorization": "Bearer wrong-again-0000"}).status_code == 429  # still counted
        assert c.get(url).status_code == 401  # no token at all: asked for one, never counted as a guess
        assert c.get(base + "/api/health").status_code == 200  # public routes are not limited
    if rt.store.shared:  # counted in the store, where every worker counts (tests/reliability/test_shared_limits.py)
        (key,) = rt.store.conn().execute("SELECT key FROM rate_buckets WHERE kind = 'auth'").fetchone()
        assert key == "127.0.0.1"

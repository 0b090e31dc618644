"""``hsc serve --workers 2 --database postgresql://…``: the rate limits count across workers.

One client address (127.0.0.1) sends its requests over keep-alive connections held by both
workers (which worker holds a connection is read from /proc), alternating: the wrong-token
budget (10 at once, then 1 a second) and the public link's (40 at once, then 2 a second) let
through what one server would, not twice that; the right token still opens every worker.
"""

from __future__ import annotations

import socket
import time

import httpx
import pytest

from reliability_helpers import AUTH
from tests.support import launch_ready
from test_workers import Workers

pytestmark = [pytest.mark.reliability, pytest.mark.slow]


class Conn:
    """One raw HTTP/1.1 keep-alive connection (so its worker stays the same)."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.buf = b""

    def get(self, path: str, headers: dict | None = None) -> tuple[int, dict, bytes]:
        head = f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{self.port}\r\n" + "".join(
            f"{k}: {v}\r\n" for k, v in (headers or {}).items()) + "\r\n"
        self.sock.sendall(head.encode())
        while b"\r\n\r\n" not in self.buf:
            self.buf += self.sock.recv(65536)
        raw, self.buf = self.buf.split(b"\r\n\r\n", 1)
        lines = raw.decode("latin-1").split("\r\n")
        fields = {k.lower(): v.strip() for k, v in (line.split(":", 1) for line in lines[1:])}
        n = int(fields.get("content-length", 0))
        while len(self.buf) < n:
            self.buf += self.sock.recv(65536)
        body, self.buf = self.buf[:n], self.buf[n:]
        return int(lines[0].split()[1]), fields, body

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def workers(pg_cluster, tmp_path_factory):
    url = pg_cluster.database()
    w = Workers(url, tmp_path_factory.mktemp("limits"))
    yield w
    w.stop()
    pg_cluster.drop(url)


def on_each_worker(workers: Workers, n: int = 2) -> dict[int, list[Conn]]:
    """``n`` open connections held by each worker (the kernel picks the listener of each)."""
    held: dict[int, list[Conn]] = {pid: [] for pid in workers.pids}
    for _ in range(400):
        if all(len(v) >= n for v in held.values()):
            return held
        c = Conn(workers.port)
        assert c.get("/api/health")[0] == 200  # accepted and answered: a worker holds it now
        pid = workers.owner(c.sock.getsockname()[1])
        (held[pid].append(c) if len(held[pid]) < n else c.close())
    raise AssertionError(f"could not get {n} connections on each worker: {({p: len(v) for p, v in held.items()})}")


def alternate(held: dict[int, list[Conn]], count: int, path: str, headers=None):
    """``count`` requests, round robin over every held connection; (pid, status, headers) each, and the time taken."""
    order = [(pid, c) for i in range(max(map(len, held.values()))) for pid, conns in held.items() for c in conns[i:i+1]]
    t0 = time.monotonic()
    out = []
    for i in range(count):
        pid, c = order[i % len(order)]
        status, fields, _ = c.get(path, headers(i) if callable(headers) else headers)
        out.append((pid, status, fields))
    return out, time.monotonic() - t0


def test_wrong_tokens_are_counted_once_across_workers(workers):
    held = on_each_worker(workers)
    try:
        out, took = alternate(held, 60, "/api/studies", lambda i: {"Authorization": f"Bearer wrong-{i:05d}-xxxxxxxx"})
        by_worker = {pid: [s for p, s, _ in out if p == pid] for pid in held}
        assert all(len(v) == 30 for v in by_worker.values())  # the premise: both workers answered half
        let_in = sum(s == 401 for _, s, _ in out)
        print(f"60 wrong tokens over 2 workers in {took:.2f} s: {let_in} answered 401, the rest 429; "
              f"by worker {({p: v.count(401) for p, v in by_worker.items()})}")
        assert 10 <= let_in <= 10 + int(took * 1.0) + 1  # one budget (per worker it would be >= 20)
        assert all(int(f["retry-after"]) >= 1 for _, s, f in out if s == 429)
        for conns in held.values():  # the right token, from the same address, on every worker
            assert conns[0].get("/api/studies", AUTH)[0] == 200
    finally:
        for conns in held.values():
            for c in conns:
                c.close()


def test_the_public_link_budget_is_one_across_workers(workers):
    with httpx.Client(base_url=workers.http, headers=AUTH, timeout=30) as api:
        study = api.post("/api/studies", json={"name": "limits-online", "protocol": "online", "seed": 3,
                                                      "overrides": launch_ready()}).json()
        slug = api.post(f"/api/studies/{study['id']}/link", json={"open": True}).json()["slug"]
    held = on_each_worker(workers)
    try:
        out, took = alternate(held, 120, f"/s/{slug}/info")
        assert all(sum(p == pid for p, _, _ in out) == 60 for pid in held)  # both workers, half each
        ok = sum(s == 200 for _, s, _ in out)
        print(f"120 visits over 2 workers in {took:.2f} s: {ok} answered 200, the rest 429")
        assert set(s for _, s, _ in out) == {200, 429}
        assert 40 <= ok <= 40 + int(took * 2.0) + 1  # one budget (per worker it would be >= 80)
    finally:
        for conns in held.values():
            for c in conns:
                c.close()

"""The test helper tests/delayproxy.py delays each direction by its set time (the premise of the
latency tests in tests/web/test_latency_page.py), measured on this process's clock."""

from __future__ import annotations

import socket
import threading
import time

from tests.delayproxy import DelayProxy


def echo_server() -> tuple[socket.socket, int]:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()

    def serve() -> None:
        conn, _ = srv.accept()
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    threading.Thread(target=serve, daemon=True).start()
    return srv, srv.getsockname()[1]


def test_a_round_trip_through_the_proxy_takes_both_delays_and_keeps_the_bytes_in_order():
    srv, port = echo_server()
    with DelayProxy(port, 0.04) as proxy, socket.create_connection(("127.0.0.1", proxy.port)) as c:
        rtts, got = [], b""
        for i in range(10):
            t0 = time.monotonic()
            c.sendall(b"%03d" % i)
            while len(got) < 3 * (i + 1):
                got += c.recv(65536)
            rtts.append(time.monotonic() - t0)
    srv.close()
    assert got == b"".join(b"%03d" % i for i in range(10))
    assert min(rtts) >= 0.08, "never sooner than the two delays"
    assert sorted(rtts)[5] < 0.08 + 0.03, f"the median round trip {sorted(rtts)[5]:.3f} s is the path's, give or take"

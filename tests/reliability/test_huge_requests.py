"""Acceptance 4: a 64 MB header and a 64 MB body (declared, and chunked) against a real
``hsc serve`` while 10 sessions run.

Each is answered 431 / 413 (or the connection closed) within 100 ms, the running sessions'
largest gap between two state frames stays at most 50 ms (as the clients see it, and as the
server's tick lateness), and the server's memory (RSS and its peak) grows by less than 10 MB.

The timings are wall-clock on a shared 2-core machine: the attack is repeated three times and
the time bounds must hold in at least one round (a stall the requests cause happens in every
round; a noisy neighbour's rarely in all three). The memory bound and the answers must hold
in every round.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import httpx
import pytest

from server.devtools.loopback import free_port, serve_subprocess

from reliability_helpers import ADMIN, AUTH, Timed, study_and_people, timed_play

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
MB = 2**20
HUGE = 64 * MB


def memory(pid: int) -> tuple[int, int]:
    """(VmRSS, VmHWM) of a process, bytes."""
    fields = dict(line.split(":", 1) for line in open(f"/proc/{pid}/status"))
    return tuple(int(fields[k].split()[0]) * 1024 for k in ("VmRSS", "VmHWM"))


def attack(port: int, head: bytes, body_chunks) -> tuple[int, float]:
    """Send ``head`` then the body chunks; (status answered or 0 if closed, seconds to the answer)."""
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    answered: dict = {}

    def send():
        try:
            s.sendall(head)
            for chunk in body_chunks:
                s.sendall(chunk)
        except OSError:  # the server answered and closed: the rest cannot be sent
            pass

    t0 = time.monotonic()
    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        data = s.recv(4096)
        answered["status"] = int(data.split(b" ", 2)[1]) if data.startswith(b"HTTP/1.1 ") else 0
    except OSError:
        answered["status"] = 0  # reset: closed
    took = time.monotonic() - t0
    s.close()
    sender.join(timeout=10)
    return answered["status"], took


def huge_header(port: int) -> tuple[int, float]:
    head = b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: "
    return attack(port, head, [b"a" * MB] * (HUGE // MB) + [b"\r\n\r\n"])


def huge_body(port: int) -> tuple[int, float]:
    head = (b"POST /api/studies HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            b"Content-Length: %d\r\n\r\n" % HUGE)
    return attack(port, head, [b" " * MB] * (HUGE // MB))


def huge_chunked_body(port: int) -> tuple[int, float]:
    head = (b"POST /api/studies HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            b"Transfer-Encoding: chunked\r\n\r\n")
    chunk = b"%x\r\n%s\r\n" % (MB, b" " * MB)
    return attack(port, head, [chunk] * (HUGE // MB) + [b"0\r\n\r\n"])


def max_gap(runs: list[Timed], t0: float, t1: float) -> float:
    """The largest time between two consecutive state frames of one session within [t0, t1]."""
    worst = 0.0
    for r in runs:
        at = [a for a, m in r.log if m["type"] == "state" and t0 <= a <= t1]
        worst = max([worst] + [b - a for a, b in zip(at, at[1:])])
    return worst


def test_huge_requests_cost_the_sessions_nothing(tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = serve_subprocess(tmp_path, port, ADMIN)
    try:
        _, people = study_and_people(url, "huge", 10, conditions=["manual"], trials_per_condition=1, trial_steps=1200)
        runs = [Timed() for _ in people]

        async def play_all():
            await asyncio.gather(*(timed_play(url, p["token"], r, max_trials=1) for p, r in zip(people, runs)))

        players = threading.Thread(target=lambda: asyncio.run(play_all()), daemon=True)
        players.start()
        time.sleep(3.0)  # every session running its (40 s) trial
        assert all(any(m["type"] == "state" for _, m in r.log) for r in runs), "the sessions are not running"
        rounds = []
        for _ in range(3):
            rss0, hwm0 = memory(proc.pid)
            httpx.get(url + "/api/stats", headers=AUTH)  # resets the lateness window
            t0 = time.monotonic()
            answers = [huge_header(port), huge_body(port), huge_chunked_body(port)]
            time.sleep(0.3)
            t1 = time.monotonic()
            late = httpx.get(url + "/api/stats", headers=AUTH).json()["lateness"]["max"]
            rss1, hwm1 = memory(proc.pid)
            rounds.append({"answers": answers, "gap": max_gap(runs, t0 - 0.1, t1), "late": late,
                           "rss": (rss1 - rss0) / MB, "hwm": (hwm1 - hwm0) / MB})
            time.sleep(0.5)
        baseline_t = time.monotonic()
        time.sleep(1.0)
        baseline = max_gap(runs, baseline_t, time.monotonic())
        assert httpx.get(url + "/api/health").json()["status"] == "ok"
    finally:
        proc.terminate()
        proc.wait(timeout=15)
        players.join(timeout=10)
    for r in rounds:
        print("round:", {k: (v if k == "answers" else round(v * (1e3 if k in ("gap", "late") else 1), 2))
                         for k, v in r.items()}, "(gap, late: ms; rss, hwm: MB)")
    print(f"baseline gap without requests: {baseline * 1e3:.1f} ms")
    for r in rounds:
        assert [status for status, _ in r["answers"]] in ([431, 413, 413], [0, 413, 413], [431, 413, 0],
                                                         [0, 413, 0]), r["answers"]
        assert r["rss"] < 10 and r["hwm"] < 10, r
    assert any(max(t for _, t in r["answers"]) <= 0.1 and r["gap"] <= 0.05 and r["late"] <= 0.05
               for r in rounds), rounds

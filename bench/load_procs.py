"""What the load bench (bench/load.py) reads of its processes: CPU from /proc, the workers of
``hsc serve --workers N``, and each worker's ``/api/stats`` (on a connection that worker holds)."""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

from server.devtools.loopback import socket_owner


def machine_cpu() -> float:
    """CPU-seconds the machine has been busy, all CPUs (/proc/stat, minus idle and iowait)."""
    f = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(f[:8]) - f[3] - f[4]) / os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def worker_pids(parent: int, n: int, timeout: float = 120.0) -> list[int]:
    """The pids of ``hsc serve --workers n``'s children (``parent``'s), once n are listening."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = [int(p) for p in Path(f"/proc/{parent}/task/{parent}/children").read_text().split()]
        if len(kids) == n:
            return kids
        time.sleep(0.1)
    raise RuntimeError(f"{n} workers did not start")


def stats_of_each(port: int, pids: list[int], admin: str) -> dict[int, dict]:
    """GET /api/stats from every worker once (new connections until each has answered), with the
    admin token ``admin``."""
    out: dict[int, dict] = {}
    for _ in range(400):
        if len(out) == len(pids):
            return out
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            owner = None
            for _ in range(100):
                owner = socket_owner(port, s.getsockname()[1], pids)
                if owner is not None:
                    break
                time.sleep(0.005)
            if owner in out or owner is None:
                continue
            s.sendall(f"GET /api/stats HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {admin}\r\n"
                      "Connection: close\r\n\r\n".encode())
            data = b""
            while chunk := s.recv(65536):
                data += chunk
        out[owner] = json.loads(data.partition(b"\r\n\r\n")[2])
    raise RuntimeError("could not reach every worker's /api/stats")

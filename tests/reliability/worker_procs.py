"""``hsc serve --workers N --database postgresql://…`` as a real process tree, for the tests that
need several workers (tests/reliability/test_workers.py, test_pg_faults.py)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import httpx
import psycopg

from server.devtools.loopback import free_port, socket_owner
from tests.support import ROOT

from reliability_helpers import ADMIN


class Workers:
    """``hsc serve --workers 2`` as a real process tree; the workers' pids from its output."""

    def __init__(self, url: str, data, n: int = 2, monitor: bool = False) -> None:
        self.port = free_port()
        self.http = f"http://127.0.0.1:{self.port}"
        self.db = url
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "serve", "--workers", str(n), "--database", url, "--port",
             str(self.port), "--data", str(data), *(() if monitor else ("--no-monitor",))], cwd=ROOT, text=True,
            env={**os.environ, "HSC_ADMIN_TOKEN": ADMIN}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        threading.Thread(target=self._drain, daemon=True).start()
        deadline = time.monotonic() + 90
        while sum("worker" in line and "serving on" in line for line in self.lines) < n:
            assert self.proc.poll() is None and time.monotonic() < deadline, "\n".join(self.lines)
            time.sleep(0.1)
        self.pids = [int(p) for p in re.search(r"pids ([\d, ]+)\)", "\n".join(self.lines)).group(1).split(", ")]
        while True:  # every worker listening
            try:
                httpx.get(self.http + "/api/health", timeout=1).raise_for_status()
                break
            except httpx.HTTPError:
                assert time.monotonic() < deadline
                time.sleep(0.1)
        time.sleep(1.0)

    def _drain(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def owner(self, client_port: int, timeout: float = 10.0) -> int:
        """The worker pid whose socket is the server end of the connection from ``client_port`` (its
        inode appears once the worker has accepted it: on a loaded machine that can take seconds)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            pid = socket_owner(self.port, client_port, self.pids)
            if pid is not None:
                return pid
            time.sleep(0.01)
        raise AssertionError(f"no worker holds the connection from port {client_port}")

    def lease_holders(self) -> dict[int, int]:
        """participant id -> the worker pid holding its lease (pg_locks + application_name)."""
        with psycopg.connect(self.db) as c:
            rows = c.execute("SELECT (l.classid::bigint << 32) | l.objid::bigint, a.application_name FROM pg_locks l "
                             "JOIN pg_stat_activity a ON a.pid = l.pid WHERE l.locktype = 'advisory' "
                             "AND l.objsubid = 1 AND l.granted").fetchall()
        return {pid: int(name.split()[2]) for pid, name in rows if name.startswith("hsc pid ")}

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        for pid in self.pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def request_on(self, worker: int, method: str, path: str, body: dict | None = None,
                   headers: dict | None = None, tries: int = 200) -> tuple[int, dict | str, float]:
        """One HTTP request served by the worker ``worker`` (a pid): new connections until the kernel
        hands one to it. Returns (status, the JSON body or text, the monotonic time it was sent)."""
        import json
        import socket

        data = b"" if body is None else json.dumps(body).encode()
        head = {"Host": "127.0.0.1", "Connection": "close", "Content-Length": str(len(data)), **(headers or {}),
                **({"Content-Type": "application/json"} if body is not None else {})}
        for _ in range(tries):
            s = socket.create_connection(("127.0.0.1", self.port), timeout=30)
            try:
                if self.owner(s.getsockname()[1]) != worker:
                    continue
                sent = time.monotonic()
                s.sendall(f"{method} {path} HTTP/1.1\r\n".encode()
                          + "".join(f"{k}: {v}\r\n" for k, v in head.items()).encode() + b"\r\n" + data)
                raw = b""
                while chunk := s.recv(65536):
                    raw += chunk
            finally:
                s.close()
            status_line, _, rest = raw.partition(b"\r\n")
            payload = rest.partition(b"\r\n\r\n")[2].decode()
            try:
                return int(status_line.split()[1]), json.loads(payload), sent
            except ValueError:
                return int(status_line.split()[1]), payload, sent
        raise AssertionError(f"no connection reached worker {worker} in {tries} tries")

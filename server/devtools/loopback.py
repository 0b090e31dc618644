"""The real app on a loopback port, for the tests and the benches: a free port, the app served
in a thread (:func:`running_app`) or as ``hsc serve`` in a subprocess (:func:`serve_subprocess`),
and which process holds a connection (:func:`socket_owner`, for the multi-worker runs)."""

from __future__ import annotations

import os
import socket
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import httpx

#: The repository (the working folder of a served subprocess).
ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def socket_owner(port: int, client_port: int, pids: list[int]) -> int | None:
    """The pid among ``pids`` holding the server end (local ``port``) of the loopback TCP
    connection from ``client_port``, read from /proc (None: not accepted yet, or closed)."""
    inode = None
    with open("/proc/net/tcp") as f:
        for line in f.readlines()[1:]:
            fields = line.split()
            if int(fields[1].split(":")[1], 16) == port and int(fields[2].split(":")[1], 16) == client_port:
                inode = fields[9]
    if not inode or inode == "0":
        return None
    for pid in pids:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                if os.readlink(f"/proc/{pid}/fd/{fd}") == f"socket:[{inode}]":
                    return pid
        except OSError:
            continue
    return None


@contextmanager
def running_app(settings, runtime=None):
    """Serve ``create_app(settings)`` with the platform's uvicorn config; yield the Runtime."""
    import uvicorn

    from server.app import create_app
    from server.cli import uvicorn_config
    from server.runtime import Runtime

    rt = runtime or Runtime(settings)
    server = uvicorn.Server(uvicorn_config(create_app(settings, rt), settings))
    thread = threading.Thread(target=server.run, name="uvicorn-tests", daemon=True)
    thread.start()
    url = f"http://{settings.host}:{settings.port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the test server did not start; see the log above")
        time.sleep(0.05)
    try:
        yield rt
    finally:
        server.should_exit = True
        thread.join(timeout=15)


def serve_subprocess(data: Path, port: int, admin: str, *extra: str, env: dict | None = None,
                     wait: bool = True, monitor: bool = False):
    """``hsc serve`` as a real process (python -m server.cli), stdout and stderr piped together;
    returned once /api/health answers (``wait``)."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(data),
           *(() if monitor else ("--no-monitor",)), *extra]
    proc = subprocess.Popen(cmd, env={**os.environ, "HSC_ADMIN_TOKEN": admin, **(env or {})}, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if not wait:
        return proc
    for _ in range(600):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            if proc.poll() is not None:
                break
            time.sleep(0.05)
    proc.kill()
    raise RuntimeError("hsc serve did not start: " + (proc.stdout.read() if proc.stdout else ""))

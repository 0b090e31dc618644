"""What the test suites share: loopback ports, the real app under uvicorn in a thread, Chromium.

Imported as ``tests.support`` (the repository root is on the path, see pyproject's
``[tool.pytest.ini_options] pythonpath``).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

CHROMIUM = Path("/usr/bin/chromium")
#: Flags for Debian's Chromium as root on a machine with no network but loopback.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = ROOT / "artifacts"


#: The stores a server-level fixture runs on (tests/conftest.py: the PostgreSQL cluster).
BACKENDS = ("sqlite", "postgresql")


def database_url(request) -> str | None:
    """For a fixture parametrised over :data:`BACKENDS`: None (the data folder's SQLite file),
    or a fresh database in the session's throwaway PostgreSQL cluster."""
    return None if request.param == "sqlite" else request.getfixturevalue("pg_cluster").database()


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


def require_chromium(what: str) -> None:
    """Skip without Chromium on a developer machine; fail in CI (env ``CI`` set)."""
    if CHROMIUM.exists():
        return
    msg = (f"Chromium not found at {CHROMIUM}; install it with `apt-get install chromium` "
           f"(never `playwright install`) to run {what}")
    if os.environ.get("CI"):
        pytest.fail(msg + " -- CI is set, so this is a failure, not a skip")
    pytest.skip(msg)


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


class SmallDisk:
    """A real, small tmpfs mounted on ``path`` (root only), to fill and free: what a full disk is.

    ``SmallDisk.mount(path, mb)`` returns None where mounting is impossible (not root), or when
    ``HSC_TEST_NO_TMPFS`` is set (to run the fallbacks as root); the caller then provokes
    SQLite's SQLITE_FULL another way, and says so in a warning. As root a failed mount is an
    error in CI (``CI`` set): the real out-of-space path must not be skipped silently there.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.filler = self.path / "filler.bin"

    @classmethod
    def mount(cls, path: Path, mb: int) -> SmallDisk | None:
        import subprocess

        Path(path).mkdir(parents=True, exist_ok=True)
        import warnings

        if os.environ.get("HSC_TEST_NO_TMPFS"):
            return None
        if os.geteuid() != 0:
            warnings.warn("not root: no tmpfs; the disk-full tests fall back to SQLite's max_page_count", stacklevel=2)
            return None
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={mb}m", "tmpfs", str(path)],
                           capture_output=True, text=True)
        if r.returncode == 0:
            return cls(path)
        why = f"mount -t tmpfs failed ({r.returncode}): {(r.stderr or r.stdout).strip()}"
        if os.environ.get("CI"):
            raise RuntimeError(f"{why}; CI needs the real full disk (set HSC_TEST_NO_TMPFS=1 to test the fallback)")
        warnings.warn(f"{why}: the disk-full tests fall back to SQLite's max_page_count", stacklevel=2)
        return None

    def free_bytes(self) -> int:
        st = os.statvfs(self.path)
        return st.f_bavail * st.f_frsize

    def fill(self, leave: int = 0) -> None:
        """Fill the disk to the last byte, then give back ``leave`` bytes."""
        with open(self.filler, "ab", buffering=0) as f:
            for chunk in (b"\0" * 2**20, b"\0" * 4096):
                try:
                    while True:
                        f.write(chunk)
                except OSError:
                    pass
        if leave:
            size = self.filler.stat().st_size
            os.truncate(self.filler, max(0, size - leave))

    def free(self) -> None:
        self.filler.unlink(missing_ok=True)

    def umount(self) -> None:
        import subprocess

        self.free()
        subprocess.run(["umount", "-l", str(self.path)], capture_output=True)


def checkpoint_wal(db: Path) -> None:
    """Empty the database's WAL file (a full disk then fails the next commit, which must grow it)."""
    import sqlite3

    c = sqlite3.connect(db, timeout=30)
    try:
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
    finally:
        c.close()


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


def launch_ready(**overrides) -> dict:
    """Overrides that make the shipped ``online`` protocol pass its preflight (a contact in the
    consent text, a real completion code), so its public link can open; plus ``overrides``."""
    from studies.protocol import load

    consent = load("online").to_dict()["consent"]
    consent["text"] = consent["text"].replace("write to CHANGE-ME (your e-mail address)",
                                              "write to quadrotor-study@uni-lab.de")
    return {"consent": consent, "completion": {"code": "C7A1B2", "text": "Thank you."}, **overrides}

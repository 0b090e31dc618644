"""What the test suites share besides :mod:`server.devtools` (loopback ports, the app served,
a throwaway PostgreSQL cluster, Chromium, which the benches use too): the backends a fixture
runs on, Chromium required or skipped, a small real disk, the launch-ready protocol.

Imported as ``tests.support`` (the repository root is on the path, see pyproject's
``[tool.pytest.ini_options] pythonpath``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from server.devtools.chromium import CHROMIUM

ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = ROOT / "artifacts"


#: The stores a server-level fixture runs on (tests/conftest.py: the PostgreSQL cluster).
BACKENDS = ("sqlite", "postgresql")


def database_url(request) -> str | None:
    """For a fixture parametrised over :data:`BACKENDS`: None (the data folder's SQLite file),
    or a fresh database in the session's throwaway PostgreSQL cluster."""
    return None if request.param == "sqlite" else request.getfixturevalue("pg_cluster").database()


def require_chromium(what: str) -> None:
    """Skip without Chromium on a developer machine; fail in CI (env ``CI`` set)."""
    if CHROMIUM.exists():
        return
    msg = (f"Chromium not found at {CHROMIUM}; install it with `apt-get install chromium` "
           f"(never `playwright install`) to run {what}")
    if os.environ.get("CI"):
        pytest.fail(msg + " -- CI is set, so this is a failure, not a skip")
    pytest.skip(msg)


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


def launch_ready(**overrides) -> dict:
    """Overrides that make the shipped ``online`` protocol pass its preflight (a contact in the
    consent text, a real completion code), so its public link can open; plus ``overrides``."""
    from studies.protocol import load

    consent = load("online").to_dict()["consent"]
    consent["text"] = consent["text"].replace("write to CHANGE-ME (your e-mail address)",
                                              "write to quadrotor-study@uni-lab.de")
    return {"consent": consent, "completion": {"code": "C7A1B2", "text": "Thank you."}, **overrides}

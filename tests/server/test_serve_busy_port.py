"""Issue 16, acceptance 7: `hsc serve` on a port already in use exits non-zero within 2 s with one
line naming the port, before it touches the store: no new rows (and no database in a new folder)."""

from __future__ import annotations

import socket
import sqlite3
import subprocess
import sys
import time

from records.store import db_path
from server.runtime import Runtime
from server.settings import Settings
from tests.support import ROOT


def counts(folder) -> dict[str, int]:
    db = sqlite3.connect(db_path(folder))
    try:
        names = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        return {n: db.execute(f"SELECT COUNT(*) FROM {n}").fetchone()[0] for n in names}
    finally:
        db.close()


def serve(folder, port: int) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--data", str(folder), "--port", str(port),
                          "--no-monitor"], capture_output=True, text=True, timeout=30, cwd=ROOT)
    return res, time.monotonic() - t0


def test_a_busy_port_ends_serve_before_the_store(tmp_path):
    folder = tmp_path / "data"
    rt = Runtime(Settings.build(environ={}, data_dir=folder, expert_demos=3))  # a folder with a study in it
    rt.enroll(rt.default_study_id)
    rt.store.close()
    rt.lock.release()
    before = counts(folder)
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = busy.getsockname()[1]
    try:
        res, took = serve(folder, port)
        fresh, _ = serve(tmp_path / "new", port)
    finally:
        busy.close()
    assert res.returncode != 0 and took < 2.0, (res.returncode, took, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"port {port}" in lines[0], res.stderr
    assert res.stdout == ""  # no link, no "serving on"
    assert counts(folder) == before
    assert fresh.returncode != 0 and not db_path(tmp_path / "new").exists()

"""Acceptance 2: a second ``hsc serve --data D`` while one runs on D.

It exits non-zero within 2 s with one line naming the lock holder's PID, whether it would
have bound another port or the same one, and whatever its HSC_ADMIN_TOKEN; the store is not
changed by it (row counts and file mtimes); the first server's session goes on and completes.
"""

from __future__ import annotations

import asyncio
import json
import os
import sqlite3
import subprocess
import sys
import time

import httpx
import pytest
from websockets.asyncio.client import connect

from server.devtools.loopback import free_port, serve_subprocess
from tests.support import ROOT

from reliability_helpers import ADMIN, AUTH, study_and_people

pytestmark = [pytest.mark.reliability, pytest.mark.slow]


def snapshot(data) -> tuple[dict, dict]:
    """(mtime of the database and its WAL, row count of every table), read without writing."""
    times = {name: os.stat(data / name).st_mtime_ns for name in ("hsc.sqlite3", "hsc.sqlite3-wal")
             if (data / name).exists()}
    db = sqlite3.connect(f"file:{data / 'hsc.sqlite3'}?mode=ro", uri=True)
    try:
        tables = [t for (t,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        counts = {t: db.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in tables}
    finally:
        db.close()
    return times, counts


def second_server(data, port: int, token: str) -> tuple[int, list[str], float]:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--data", str(data), "--port", str(port)],
                       env={**os.environ, "HSC_ADMIN_TOKEN": token}, cwd=ROOT, capture_output=True, text=True,
                       timeout=30)
    lines = [line for line in (r.stdout + r.stderr).splitlines() if line.strip()]
    return r.returncode, lines, time.monotonic() - t0


def test_a_second_server_on_the_same_folder_changes_nothing(tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    first = serve_subprocess(tmp_path, port, ADMIN)
    try:
        study, (p,) = study_and_people(url, "two", 1, conditions=["manual"], trials_per_condition=1, trial_steps=60)

        async def session_across_the_second_start():
            async with connect(f"ws://127.0.0.1:{port}/ws/participant/{p['token']}", compression=None) as ws:
                assert json.loads(await ws.recv())["type"] == "hello"
                trial = json.loads(await ws.recv())
                assert trial["type"] == "trial"
                await asyncio.sleep(0.5)  # the first server is idle: nothing of its own changes the files
                before = snapshot(tmp_path)
                attempts = [await asyncio.to_thread(second_server, tmp_path, free_port(), ADMIN),
                            await asyncio.to_thread(second_server, tmp_path, port, "another-token-0123456789")]
                after = snapshot(tmp_path)
                await ws.send(json.dumps({"type": "ready"}))
                msgs = []
                async for raw in ws:
                    m = json.loads(raw)
                    msgs.append(m)
                    if m["type"] == "state":
                        await ws.send(json.dumps({"type": "input", "u": [0.0, 0.1]}))
                    if m["type"] == "done":
                        break
                return trial, attempts, before, after, msgs

        trial, attempts, before, after, msgs = asyncio.run(session_across_the_second_start())
        for rc, lines, took in attempts:
            print(f"second server: exit {rc} after {took:.2f} s: {lines}")
            assert rc != 0 and took <= 2.0, (rc, took)
            assert len(lines) == 1 and f"PID {first.pid}" in lines[0] and "in use" in lines[0], lines
        assert after == before  # not a row, not a byte: the second server never opened the store
        ks = [m["k"] for m in msgs if m["type"] == "state"]
        end = next(m for m in msgs if m["type"] == "trial_end")["trial"]
        assert ks == list(range(len(ks))) and end["id"] == trial["trial"]["id"]
        rows = httpx.get(url + f"/api/studies/{study['id']}/trials", headers=AUTH).json()
        assert [(r["id"], r["status"]) for r in rows] == [(end["id"], "completed")]  # the first's token still works
        assert httpx.get(url + "/api/health").json()["status"] == "ok"
    finally:
        first.terminate()
        first.wait(timeout=15)
    # Once the first has stopped, the folder is free again (serve_subprocess waits for /api/health).
    again = serve_subprocess(tmp_path, free_port(), ADMIN)
    again.terminate()
    again.wait(timeout=15)

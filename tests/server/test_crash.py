"""Acceptance 5: kill -9 of a real `hsc serve` mid-trial, restart on the same data folder."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess

import httpx
import numpy as np
import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosedError

from server.bot import play
from server.devtools.loopback import free_port, serve_subprocess

ADMIN = "crash-test-admin-token-42"


def serve(data, port) -> subprocess.Popen:
    return serve_subprocess(data, port, ADMIN, monitor=True)  # as `hsc serve` starts by default


@pytest.mark.slow
def test_kill_9_loses_no_completed_trial_and_at_most_a_second(tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    auth = {"Authorization": f"Bearer {ADMIN}"}
    proc = serve(tmp_path, port)
    try:
        study = httpx.post(url + "/api/studies", headers=auth, json={"name": "crash", "overrides": {
            "conditions": ["manual"], "trials_per_condition": 2, "trial_steps": 90, "countdown": 0,
            "practice_trials": 0}}).json()
        p = httpx.post(url + f"/api/studies/{study['id']}/participants", headers=auth).json()
        streamed: list[int] = []

        async def until_killed():
            async with connect(f"ws://127.0.0.1:{port}/ws/participant/{p['token']}", compression=None) as ws:
                async for raw in ws:
                    m = json.loads(raw)
                    if m["type"] == "trial":
                        streamed.clear()
                        await ws.send(json.dumps({"type": "ready"}))
                    elif m["type"] == "state":
                        streamed.append(m["k"])
                        await ws.send(json.dumps({"type": "input", "u": [0, 0]}))
                    elif m["type"] == "trial_end":
                        completed.append(m["trial"])
                    if len(completed) == 1 and len(streamed) == 60 and m["type"] == "state":
                        os.kill(proc.pid, signal.SIGKILL)  # mid-trial 2, ~2 s in
                        killed.append(m["k"])

        completed: list[dict] = []
        killed: list[int] = []
        with pytest.raises(ConnectionClosedError):  # the server died: no close frame (1006)
            asyncio.run(until_killed())
        assert killed, "the server was not killed mid-trial (the test's premise)"
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    proc = serve(tmp_path, port)
    try:
        rows = httpx.get(url + f"/api/studies/{study['id']}/trials", headers=auth).json()
        assert [(r["index"], r["status"]) for r in rows] == [(0, "completed"), (1, "interrupted")]
        assert rows[0]["j_ratio"] == completed[0]["j_ratio"]
        assert rows[1]["end_reason"] == "server restart"
        ticks0 = httpx.get(url + f"/api/trials/{rows[0]['id']}/ticks", headers=auth).text.splitlines()
        ticks1 = [json.loads(line)["k"] for line in
                  httpx.get(url + f"/api/trials/{rows[1]['id']}/ticks", headers=auth).text.splitlines()]
        assert len(ticks0) == 90
        assert ticks1 == list(range(len(ticks1)))
        assert len(streamed) - len(ticks1) <= 30, f"lost {len(streamed) - len(ticks1)} ticks (> 1 s)"
        res = asyncio.run(play(url, p["token"], policy=lambda x: np.zeros(2)))
        assert res.done and [(t.trial["index"], t.trial["attempt"]) for t in res.trials] == [(1, 2)]
    finally:
        proc.kill()
        proc.wait(timeout=10)

"""Acceptance 4: disconnect mid-trial and reconnect; a second connection is refused."""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from server.bot import play


def hover(x):
    return np.zeros(2)


async def play_some(url: str, token: str, n_states: int) -> tuple[dict, dict, list[int]]:
    """Connect, start the trial, read n states, then drop the connection."""
    ks = []
    async with connect(f"{url}/ws/participant/{token}", compression=None) as ws:
        hello = json.loads(await ws.recv())
        trial = json.loads(await ws.recv())
        await ws.send(json.dumps({"type": "ready"}))
        while len(ks) < n_states:
            m = json.loads(await ws.recv())
            if m["type"] == "state":
                ks.append(m["k"])
                await ws.send(json.dumps({"type": "input", "u": [0, 0]}))
    return hello, trial["trial"], ks


def test_disconnect_then_reconnect_resumes_same_participant(live):
    study = live.study("resume", conditions=["manual", "mda"], trials_per_condition=1, trial_steps=60, countdown=0)
    p = live.enroll(study["id"])
    hello, first, ks = asyncio.run(play_some(live.ws, p["token"], 20))
    assert hello["participant"] == p["id"] and first["index"] == 0 and first["attempt"] == 1
    for _ in range(50):  # until the server has noticed the drop (documented: retry on 4409)
        res = asyncio.run(play(live.ws, p["token"], policy=hover))
        if res.close_code != 4409:
            break
        time.sleep(0.1)
    assert res.hello["participant"] == p["id"] and res.hello["progress"] == {"done": 0, "total": 2}
    assert [(t.trial["index"], t.trial["attempt"]) for t in res.trials] == [(0, 2), (1, 1)]
    assert res.trials[0].trial["x0"] == first["x0"], "a re-run repeats the same x0"
    assert res.done
    with live.api() as c:
        rows = c.get(f"/api/studies/{study['id']}/trials").json()
        assert len({r["participant_id"] for r in rows}) == 1
        assert [(r["index"], r["attempt"], r["status"]) for r in rows] == [
            (0, 1, "interrupted"), (0, 2, "completed"), (1, 1, "completed")]
        stored = [json.loads(line)["k"] for line in c.get(f"/api/trials/{rows[0]['id']}/ticks").text.splitlines()]
    assert stored[:len(ks)] == ks and stored == list(range(len(stored))), "every tick before the drop kept"
    for _ in range(40):  # the last disconnect event commits with the next writer batch
        kinds = [e["kind"] for e in live.rt.store.list_events(p["id"])]
        if kinds.count("disconnect") == 2:
            break
        time.sleep(0.05)
    assert kinds.count("connect") == 2 and kinds.count("disconnect") == 2


def test_second_connection_is_refused_and_first_unaffected(live):
    study = live.study("twice", conditions=["manual"], trials_per_condition=1, trial_steps=60, countdown=0)
    p = live.enroll(study["id"])

    async def scenario():
        first = asyncio.create_task(play(live.ws, p["token"], policy=hover))
        await asyncio.sleep(0.5)
        async with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None) as ws:
            msg = json.loads(await ws.recv())
            try:
                await ws.recv()
            except ConnectionClosed:
                pass
            code = ws.close_code
        return msg, code, await first

    msg, code, first = asyncio.run(scenario())
    assert msg["type"] == "error" and msg["code"] == "already_connected" and code == 4409
    assert first.done and first.trials[0].ks == list(range(60))


def test_unknown_token_is_refused(live):
    async def scenario():
        async with connect(f"{live.ws}/ws/participant/nobody-has-this-token", compression=None) as ws:
            msg = json.loads(await ws.recv())
            try:
                await ws.recv()
            except ConnectionClosed:
                pass
            return msg, ws.close_code

    msg, code = asyncio.run(scenario())
    assert msg["code"] == "unknown_participant" and code == 4404

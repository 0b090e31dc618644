"""Acceptance 2: every bad-input class gets its error, the trial completes, a neighbour keeps 30 Hz."""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from server.bot import play

BAD = [  # (frame, expected error code)
    ("{not json", "invalid_json"),
    ('{"type": "input", "u": [NaN, 0]}', "non_finite"),
    ('{"type": "input", "u": [Infinity, 0]}', "non_finite"),
    ('{"type": "input", "u": [0, -Infinity]}', "non_finite"),
    ('{"type": "input", "u": [1e999, 0]}', "non_finite"),
    ('{"type": "input", "u": [3, 0]}', "out_of_range"),
    ('{"type": "input", "u": [0, -1.5]}', "out_of_range"),
    ('{"type": "input", "u": [0.1]}', "bad_message"),
    ('{"type": "input", "u": "up"}', "bad_message"),
    ('{"type": "input", "u": [true, 0]}', "bad_message"),
    ('{"type": "input", "u": [[0], 0]}', "bad_message"),
    ('{"type": "input"}', "bad_message"),
    ('[1, 2]', "bad_message"),
    ('{"u": [0, 0]}', "bad_message"),
    ('{"type": "jump"}', "unknown_type"),
    ('{"type": "visibility", "hidden": "yes"}', "bad_message"),
    ('{"type": "meta", "x": NaN}', "non_finite"),
    ('{"type": "ready"}', "unexpected_ready"),
    (b"\x00\x01", "binary_frame"),
]


def hover(x):
    return np.zeros(2)


async def abusive_session(url: str, token: str) -> tuple[list[dict], list[dict]]:
    """Hovers through one trial while sending every bad frame, then a flood."""
    states, errors = [], []
    async with connect(f"{url}/ws/participant/{token}", compression=None) as ws:
        async for raw in ws:
            m = json.loads(raw)
            if m["type"] == "trial":
                await ws.send(json.dumps({"type": "ready"}))
            elif m["type"] == "state":
                states.append(m)
                await ws.send(json.dumps({"type": "input", "u": [0.0, 0.0]}))
                if m["k"] == 10:
                    for frame, _ in BAD:
                        await ws.send(frame)
                if m["k"] == 30:
                    for _ in range(600):  # flood: far above 200 messages/s
                        await ws.send('{"type": "input", "u": [0, 0]}')
            elif m["type"] == "error":
                errors.append(m)
            elif m["type"] == "done":
                return states, errors
    raise AssertionError("connection closed before done")


@pytest.mark.slow
def test_bad_input_classes_get_errors_and_neighbour_keeps_rate(live):
    study = live.study("abuse", conditions=["manual"], trials_per_condition=1, trial_steps=150, countdown=0)
    victim, neighbour = live.enroll(study["id"]), live.enroll(study["id"])

    async def both():
        return await asyncio.gather(abusive_session(live.ws, victim["token"]),
                                    play(live.ws, neighbour["token"], policy=hover))

    (states, errors), calm = asyncio.run(both())
    codes = [e["code"] for e in errors]
    assert codes[:len(BAD)] == [code for _, code in BAD]
    assert "rate_limited" in codes
    assert all(e["message"] for e in errors)
    assert [s["k"] for s in states] == list(range(150)), "the abused session kept ticking"
    (calm_trial,) = calm.trials
    assert calm.done and calm_trial.ks == list(range(150))
    assert 29.5 <= calm_trial.rate_hz <= 30.5, f"neighbour rate {calm_trial.rate_hz:.3f} Hz"
    with live.api() as c:
        rows = {r["participant_id"]: r for r in c.get(f"/api/studies/{study['id']}/trials").json()}
        assert rows[victim["id"]]["status"] == "completed"
        ticks = [json.loads(line) for line in c.get(f"/api/trials/{rows[victim['id']]['id']}/ticks").text.splitlines()]
    assert len(ticks) == 150
    assert all(math.isfinite(v) and abs(v) <= 1 for t in ticks for v in t["u_h"] + t["u"])


def test_oversized_frame_closes_1009_and_resumes(live):
    study = live.study("big", conditions=["manual"], trials_per_condition=1, trial_steps=20, countdown=0)
    p = live.enroll(study["id"])

    async def oversize():
        async with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None, max_size=None) as ws:
            await ws.recv()  # hello
            await ws.recv()  # trial
            await ws.send(json.dumps({"type": "meta", "blob": "x" * 70_000}))
            try:
                while True:
                    await ws.recv()
            except ConnectionClosed:
                return ws.close_code

    assert asyncio.run(oversize()) == 1009
    res = asyncio.run(play(live.ws, p["token"], policy=hover))
    assert res.done and len(res.trials) == 1

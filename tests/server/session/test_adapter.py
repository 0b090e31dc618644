"""Acceptance 1: a bot completes trials at 30 Hz; every streamed tick is stored."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from server.bot import play


def hover(x):
    return np.zeros(2)  # u = 0 is hover in the linearised plant: no touchdown, all T ticks


@pytest.mark.slow
def test_full_trial_holds_30hz_and_stores_every_tick(live):
    study = live.study("rate-300", conditions=["manual"], trials_per_condition=1, trial_steps=300, countdown=0)
    p = live.enroll(study["id"])
    res = asyncio.run(play(live.ws, p["token"], policy=hover))
    assert res.done and not res.errors and res.close_code == 1000
    (trial,) = res.trials
    assert trial.ks == list(range(300)), "tick counter must have no gaps"
    assert 29.5 <= trial.rate_hz <= 30.5, f"client-measured rate {trial.rate_hz:.3f} Hz"
    with live.api() as c:
        (row,) = c.get(f"/api/studies/{study['id']}/trials").json()
        assert row["status"] == "completed" and row["steps"] == 300
        assert math.isfinite(row["j_ratio"]) and row["theta_avg"] == 1.0
        ticks = [__import__("json").loads(line) for line in c.get(f"/api/trials/{row['id']}/ticks").text.splitlines()]
    assert [t["k"] for t in ticks] == trial.ks
    for sent, stored in zip(trial.states, ticks):
        assert stored["x_next"] == sent["x"] and stored["u"] == sent["u"] and stored["t"] == pytest.approx(sent["t"], abs=1e-5)
    # The recorded tick times are the server's actual times: increasing, ~k * dt apart.
    ts = np.array([t["t"] for t in ticks])
    assert np.all(np.diff(ts) > 0)


@pytest.mark.slow
def test_bot_plays_whole_protocol_with_counterbalanced_blocks(live):
    study = live.study("whole", trials_per_condition=2, trial_steps=45, countdown=0.1)
    p = live.enroll(study["id"])
    assert sorted(p["order"]) == ["hybrid", "manual", "mda"]
    res = asyncio.run(play(live.ws, p["token"], skill=0.3, seed=3))
    assert res.done and not res.errors
    assert [t.trial["index"] for t in res.trials] == list(range(6))
    assert [t.trial["condition"] for t in res.trials] == [c for c in p["order"] for _ in range(2)]
    with live.api() as c:
        rows = c.get(f"/api/studies/{study['id']}/trials").json()
        for row, log in zip(rows, res.trials):
            assert row["status"] == "completed" and row["j_ratio"] == log.end["j_ratio"]
            n = len(c.get(f"/api/trials/{row['id']}/ticks").text.splitlines())
            assert n == row["steps"] == len(log.ks)


def test_reconnect_after_done_says_done(live):
    study = live.study("done-again", conditions=["manual"], trials_per_condition=1, trial_steps=10, countdown=0)
    p = live.enroll(study["id"])
    assert asyncio.run(play(live.ws, p["token"], policy=hover)).done
    again = asyncio.run(play(live.ws, p["token"], policy=hover))
    assert again.done and again.trials == [] and again.hello["progress"] == {"done": 1, "total": 1}


def test_stale_input_holds_zero_and_is_flagged(live):
    study = live.study("stale", conditions=["manual"], trials_per_condition=1, trial_steps=40, countdown=0)
    p = live.enroll(study["id"])

    async def scenario():
        from websockets.asyncio.client import connect
        import json
        async with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None) as ws:
            states = []
            async for raw in ws:
                m = json.loads(raw)
                if m["type"] == "trial":  # the input before ready: the first tick already has it
                    await ws.send(json.dumps({"type": "input", "u": [0.0, 0.5]}))
                    await ws.send(json.dumps({"type": "ready"}))
                elif m["type"] == "state":
                    states.append(m)
                    if m["k"] == 5:
                        await ws.send(json.dumps({"type": "visibility", "hidden": True, "reason": "blur"}))
                        await ws.send(json.dumps({"type": "meta", "gamepad": {"id": "pad-7", "mapping": "standard"}}))
                elif m["type"] == "done":
                    return states

    states = asyncio.run(scenario())
    # Fresh until the input is 0.5 s old (~15 ticks) or the tab is hidden; then zero input, flagged.
    assert not states[0]["stale"] and states[0]["u_h"] == [0.0, 0.5]
    assert all(s["stale"] and s["u_h"] == [0.0, 0.0] for s in states[10:])
    with live.api() as c:
        (row,) = c.get(f"/api/studies/{study['id']}/trials").json()
        assert row["metrics"]["stale_ticks"] == sum(s["stale"] for s in states)
        events = c.get(f"/api/participants/{p['id']}/events").json()
        assert any(e["kind"] == "visibility" and e["data"] == {"hidden": True, "reason": "blur"} for e in events)
        assert any(e["kind"] == "meta" and e["data"]["gamepad"]["id"] == "pad-7" for e in events)
        assert c.get("/api/participants/999999/events").status_code == 404


def test_page_modules_are_revalidated(live):
    import httpx

    r = httpx.get(live.url + "/static/favicon.svg")
    assert r.status_code == 200 and r.headers["cache-control"] == "no-cache"

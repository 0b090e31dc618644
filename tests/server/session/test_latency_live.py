"""Issue 24 over the real socket (bot, real uvicorn, both stores): every input carries its
sequence and send time, every state says which input it applied and how long the server held
it, the ticks store the page's round trip and the input's age, the trial row keeps the page's
summary; the device check stores its attempts and screens out after the last one."""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
import pytest

from server.bot import play

DT = 0.033


def hover(x):
    return np.zeros(2)


def trial_with_summary(live, study_id: int, timeout: float = 10.0) -> dict:
    """The study's one trial once the writer has stored the page's summary in it."""
    deadline = time.monotonic() + timeout
    with live.api() as c:
        while True:
            (row,) = c.get(f"/api/studies/{study_id}/trials").json()
            if row["latency"] is not None or time.monotonic() > deadline:
                return row
            time.sleep(0.05)


def ticks_of(c, trial_id: int) -> list[dict]:
    return [json.loads(line) for line in c.get(f"/api/trials/{trial_id}/ticks").text.splitlines()]


def test_states_acknowledge_inputs_and_the_ticks_store_round_trip_and_input_age(live):
    study = live.study("latency-bot", conditions=["manual"], trials_per_condition=1, trial_steps=60, countdown=0)
    p = live.enroll(study["id"])
    res = asyncio.run(play(live.ws, p["token"], policy=hover))
    assert res.done and not res.errors, res.errors
    states = res.trials[0].states
    acked = [s["seq"] for s in states if s["seq"] is not None]
    assert all(s["echo"] == res.path.sent[s["seq"]] for s in states if s["seq"] is not None), \
        "a state echoes the send time of the input it applied, as the bot sent it"
    assert len(acked) >= 55 and acked == sorted(acked), "each tick applies the newest input received"
    assert all(0 <= s["held"] <= 1e3 * 0.5 for s in states if s["held"] is not None)
    row = trial_with_summary(live, study["id"])
    with live.api() as c:
        ticks = ticks_of(c, row["id"])
    age = np.array([t["input_age_ms"] for t in ticks if t["input_age_ms"] is not None])
    rtt = np.array([t["rtt_ms"] for t in ticks if t["rtt_ms"] is not None])
    assert len(age) >= 55 and len(rtt) >= 50
    # The bot answers each state at once, so its input waits at most one tick for the next.
    assert 0 <= age.min() and np.median(age) <= 1e3 * DT and age.max() <= 2e3 * DT
    # Loopback, same machine: the round trip without the server's hold is a few ms at most.
    assert 0 <= np.median(rtt) < 15
    # The trial row keeps the bot's summary; the ticks carry the same figures, one tick late.
    lat = row["latency"]
    assert lat is not None and lat["samples"] >= 55 and lat["display_ms_median"] is None
    assert lat["rtt_ms_median"] == pytest.approx(np.median(rtt), abs=3.0)


def test_a_latency_summary_for_another_trial_or_twice_is_refused(live):
    study = live.study("latency-twice", conditions=["manual"], trials_per_condition=1, trial_steps=10, countdown=0)
    p = live.enroll(study["id"])

    async def scenario():
        from websockets.asyncio.client import connect
        codes = []
        async with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None) as ws:
            async for raw in ws:
                m = json.loads(raw)
                if m["type"] == "trial":
                    tid = m["trial"]["id"]
                    await ws.send(json.dumps({"type": "latency", "trial": tid, "rtt_ms_median": 5}))  # not yet
                    await ws.send(json.dumps({"type": "ready"}))
                elif m["type"] == "state" and m["last"]:  # the summary follows the last tick
                    summary = {"type": "latency", "trial": tid, "rtt_ms_median": 12.5,
                               "rtt_ms_p95": 20.0, "fps_median": 60.0, "frames_dropped": 1}
                    await ws.send(json.dumps({**summary, "rtt_ms_p95": -1}))
                    await ws.send(json.dumps(summary))
                    await ws.send(json.dumps(summary))
                elif m["type"] == "error":
                    codes.append(m["code"])
                elif m["type"] == "done" and len(codes) == 3:
                    return codes  # the answers to the summaries may come after done (the writer was quick)
        return codes

    codes = asyncio.run(asyncio.wait_for(scenario(), 60))
    assert codes == ["unexpected_latency", "out_of_range", "unexpected_latency"]
    row = trial_with_summary(live, study["id"])  # written by the writer after the trial's end
    assert row["latency"]["rtt_ms_median"] == 12.5 and row["latency"]["frames_dropped"] == 1


def test_the_device_check_passes_a_bot_and_screens_out_a_setup_that_fails_three_times(live):
    ok = live.study("check-ok", conditions=["manual"], trials_per_condition=1, trial_steps=10, countdown=0,
                    requirements={"input": "gamepad", "max_rtt_ms": 150})
    p = live.enroll(ok["id"])
    res = asyncio.run(play(live.ws, p["token"], policy=hover))
    assert res.done and [c["passed"] for c in res.checks] == [True] and len(res.trials) == 1
    # Reconnecting after the pass: no second check.
    again = asyncio.run(play(live.ws, p["token"], policy=hover))
    assert again.done and again.checks == []

    bad = live.study("check-bad", conditions=["manual"], trials_per_condition=1, trial_steps=10, countdown=0,
                     requirements={"min_width": 5000, "retries": 2},
                     screened_out={"code": "SCREEN-1", "text": "Thank you: your setup cannot run this study."})
    q = live.enroll(bad["id"])
    res = asyncio.run(play(live.ws, q["token"], policy=hover))
    assert [(c["passed"], c["retries_left"]) for c in res.checks] == [(False, 2), (False, 1)]
    assert res.trials == [] and res.close_code == 1000 and not res.done
    assert res.screened_out["completion"]["code"] == "SCREEN-1"
    assert [r["code"] for r in res.screened_out["reasons"]] == ["window_small"]
    with live.api() as c:
        (person,) = [x for x in c.get(f"/api/studies/{bad['id']}/participants").json() if x["id"] == q["id"]]
        assert person["status"] == "screened_out" and person["screened_out_reason"] == "window_small"
        assert c.get(f"/api/studies/{bad['id']}/trials").json() == []
        assert c.get(f"/api/participants/{q['id']}/events").json() == [], "nothing but the check is kept"
    store = live.rt.store
    checks = store.screenings(q["id"])
    assert [(s["attempt"], s["passed"]) for s in checks] == [(1, 0), (2, 0), (3, 0)]
    assert checks[0]["figures"]["width"] == 1280 and checks[0]["reasons"][0]["limit"] == [5000, 600]
    # Coming back: the same end screen, no trial, still nothing stored but the checks.
    back = asyncio.run(play(live.ws, q["token"], policy=hover))
    assert back.screened_out["completion"]["code"] == "SCREEN-1" and back.trials == [] and back.checks == []
    with live.api() as c:
        assert c.get(f"/api/participants/{q['id']}/events").json() == []

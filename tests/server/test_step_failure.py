"""A session whose step raises (a bug) ends alone: 1011, its trial interrupted with its ticks."""

from __future__ import annotations

import asyncio
import json

import numpy as np
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosedError

from core.arbiter import Manual
from studies import plan
from server.bot import play


class FailsAfter(Manual):
    """Manual control that raises from its 10th tick on, batched or alone."""

    def __init__(self, plant) -> None:
        super().__init__(plant)
        self.ticks = 0

    @property
    def batch_key(self):
        return ("fails-after", id(self))

    @staticmethod
    def decide_many(arbiters, X, U_h):
        (a,) = arbiters
        a.ticks += 1
        if a.ticks >= 10:
            raise FloatingPointError("injected failure")
        return Manual.decide_many(arbiters, X, U_h)


async def until_closed(url: str, token: str, announced: asyncio.Event) -> tuple[list[dict], int | None]:
    msgs = []
    async with connect(f"{url}/ws/participant/{token}", compression=None) as ws:
        try:
            async for raw in ws:
                m = json.loads(raw)
                msgs.append(m)
                if m["type"] == "trial":
                    announced.set()  # its arbiter is made before the trial is announced
                    await ws.send('{"type": "ready"}')
                elif m["type"] == "state":
                    await ws.send('{"type": "input", "u": [0, 0]}')
        except ConnectionClosedError:
            pass
        return msgs, ws.close_code


def test_a_failing_step_ends_only_its_session(live, monkeypatch):
    study = live.study("step-failure", conditions=["manual"], trials_per_condition=1, trial_steps=90, countdown=0)
    broken, healthy = live.enroll(study["id"]), live.enroll(study["id"])
    make = plan.make_arbiter
    monkeypatch.setattr(plan, "make_arbiter", lambda condition, plant, expert, protocol:
                        FailsAfter(plant) if condition == "manual" and broken_flag[0] else
                        make(condition, plant, expert, protocol))
    broken_flag = [True]

    async def both():
        announced = asyncio.Event()
        first = asyncio.create_task(until_closed(live.ws, broken["token"], announced))
        await asyncio.wait_for(announced.wait(), 30)  # the broken session's arbiter is made first
        broken_flag[0] = False
        other = asyncio.create_task(play(live.ws, healthy["token"], policy=lambda x: np.zeros(2)))
        return await first, await other

    (msgs, code), res = asyncio.run(both())
    assert code == 1011
    errors = [m for m in msgs if m["type"] == "error"]
    assert [e["code"] for e in errors] == ["internal_error"] and "reconnect" in errors[0]["message"]
    ks = [m["k"] for m in msgs if m["type"] == "state"]
    assert ks == list(range(9))
    assert res.done and len(res.trials) == 1, "the other session is unaffected"
    rate = res.trials[0].rate_hz
    assert 29.5 <= rate <= 30.5, rate
    with live.api() as c:
        rows = {r["participant_id"]: r for r in c.get(f"/api/studies/{study['id']}/trials").json()}
        assert rows[broken["id"]]["status"] == "interrupted"
        assert rows[healthy["id"]]["status"] == "completed"
        stored = [json.loads(line)["k"] for line in c.get(f"/api/trials/{rows[broken['id']]['id']}/ticks").text.splitlines()]
    assert stored == ks, "every tick streamed before the failure is stored"

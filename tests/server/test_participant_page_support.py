"""What the server tells the participant page (issue 13): the task in hello, and a withdrawn
participant refused with the reason (close 4403), over a real WebSocket."""

from __future__ import annotations

import asyncio
import json

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from core.plant import PlantParams


async def first_messages(ws_url: str, token: str, n: int = 2) -> tuple[list[dict], int | None]:
    out = []
    async with connect(f"{ws_url}/ws/participant/{token}", compression=None) as ws:
        try:
            while len(out) < n:
                out.append(json.loads(await ws.recv()))
            if out[-1]["type"] == "error":
                await ws.recv()
        except ConnectionClosed:
            pass
        return out, ws.close_code


def test_hello_describes_the_task_in_the_plants_terms(live):
    study = live.study("task-hello", conditions=["manual"], trials_per_condition=2, trial_steps=90, practice_trials=2,
                       invert_x=True)
    part = live.enroll(study["id"])
    (hello, trial), _ = asyncio.run(first_messages(live.ws, part["token"]))
    p = PlantParams()
    assert hello["type"] == "hello" and trial["type"] == "trial"
    assert hello["task"] == {"px_per_m": 50.0, "pad_half_width": p.pad_half_width, "x_bounds": list(p.x_bounds),
                             "y_bounds": list(p.y_bounds),
                             "soft_landing_speed": p.soft_landing_speed, "max_landing_speed": p.max_landing_speed,
                             "max_landing_tilt": p.max_landing_tilt, "g": p.g, "a_y": p.a_y, "b_psi": p.b_psi, "dt": p.dt,
                             "trial_seconds": 90 * p.dt, "practice_trials": 2, "invert_x": True,
                             "keyboard_levelling": True}
    assert hello["progress"] == {"done": 0, "total": 4}
    assert trial["trial"]["condition"] == "practice" and trial["trial"]["block"] == -1


def test_withdrawn_participant_is_refused_with_the_reason(live):
    study = live.study("withdrawn", conditions=["manual"], trials_per_condition=1, trial_steps=30)
    part = live.enroll(study["id"])
    with live.api() as c:
        assert c.post(f"/api/participants/{part['id']}/withdraw", json={"reason": "asked to stop"}).status_code == 200
    (msg,), code = asyncio.run(first_messages(live.ws, part["token"], n=1))
    assert msg["type"] == "error" and msg["code"] == "withdrawn" and code == 4403
    assert "withdrawn" in msg["message"] and "contact the experimenter" in msg["message"].lower()
    # Nothing was started for them.
    with live.api() as c:
        trials = c.get(f"/api/studies/{study['id']}/trials").json()
    assert [t for t in trials if t["participant_id"] == part["id"]] == []

"""Acceptance 3: 10 s of maximal ``meta`` frames from one connection grow the database by at
most 1 MB; deeply nested meta gets an error frame; ``/events`` answers 200 for every
participant afterwards, also for one whose deep meta an earlier release stored."""

from __future__ import annotations

import asyncio
import json
import sqlite3
import time

import httpx
import pytest
from websockets.asyncio.client import connect

from server.session.messages import META_MAX_BYTES
from server.settings import Settings
from server.devtools.loopback import free_port, running_app
from tests.support import checkpoint_wal

from reliability_helpers import ADMIN, AUTH, on_server_loop

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
MB = 2**20


def db_bytes(db) -> int:
    """The database's size once its WAL is checkpointed into it."""
    checkpoint_wal(db)
    return db.stat().st_size


async def flood(url: str, seconds: float) -> tuple[int, list[dict]]:
    """The most meta bytes one connection gets accepted: frames of the maximal size, sent a
    little faster than the rate limit lets through (the rest are dropped)."""
    filler = "x" * (META_MAX_BYTES - len('{"type":"meta","note":""}'))
    frame = json.dumps({"type": "meta", "note": filler}, separators=(",", ":"))
    assert len(frame) == META_MAX_BYTES
    errors, sent = [], 0
    async with connect(url, compression=None, max_size=2**22) as ws:

        async def read():
            async for raw in ws:
                m = json.loads(raw)
                if m["type"] == "error":
                    errors.append(m)

        reader = asyncio.ensure_future(read())
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            await ws.send(frame)
            sent += 1
            await asyncio.sleep(1 / 250)
        await asyncio.sleep(1.0)  # the rate limit's bucket refills
        for depth in (300, 990, 1000, 5000):  # the nesting that made json.dumps recurse
            await ws.send('{"type": "meta", "v": ' + "[" * depth + "]" * depth + "}")
        await asyncio.sleep(0.5)
        reader.cancel()
    return sent, errors


def test_a_meta_flood_is_bounded_and_events_stay_readable(tmp_path):
    s = Settings.build(environ={}, data_dir=tmp_path, port=free_port(), admin_token=ADMIN, expert_demos=3)
    with running_app(s) as rt:
        url = f"http://127.0.0.1:{s.port}"
        flooder, legacy = rt.enroll(rt.default_study_id), rt.enroll(rt.default_study_id)
        # What an earlier release stored verbatim: a meta nested 900 deep (its /events then answered 500).
        deep = json.dumps({"v": json.loads("[" * 900 + "]" * 900)})
        db = sqlite3.connect(s.db_path)
        db.execute("INSERT INTO events (participant_id, trial_id, t_wall, kind, data) VALUES (?, NULL, 0, 'meta', ?)",
                   (legacy["id"], deep))
        db.commit()
        db.close()
        before = db_bytes(s.db_path)
        sent, errors = asyncio.run(flood(f"ws://127.0.0.1:{s.port}/ws/participant/{flooder['token']}", 10.0))
        on_server_loop(rt, rt.writer.flush)
        grown = db_bytes(s.db_path) - before
        codes = [e["code"] for e in errors]
        print(f"{sent} meta frames of {META_MAX_BYTES} B in 10 s: database +{grown / MB:.3f} MB, "
              f"errors {dict((c, codes.count(c)) for c in set(codes))}")
        assert sent >= 2000 and grown <= 1 * MB
        assert codes[-4:] == ["too_deep"] * 4  # every deep frame answered, after the flood
        assert codes.count("quota_exceeded") == 1 and "rate_limited" in codes
        with httpx.Client(base_url=url, headers=AUTH, timeout=30) as c:
            people = [p["id"] for p in c.get(f"/api/studies/{rt.default_study_id}/participants").json()]
            assert {flooder["id"], legacy["id"]} <= set(people)
            for pid in people:
                r = c.get(f"/api/participants/{pid}/events")
                assert r.status_code == 200, (pid, r.status_code)
            kinds = [e["kind"] for e in c.get(f"/api/participants/{flooder['id']}/events").json()]
            assert 0 < kinds.count("meta") <= s.event_quota_bytes // META_MAX_BYTES
            text = c.get(f"/api/participants/{legacy['id']}/events").text
            assert text.count("[") >= 900  # the old event, passed through as stored

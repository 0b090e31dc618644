"""The experimenter routes of server/api/experimenter.py against a real server: what each
returns, and a clear 4xx for every bad request (nothing half-created)."""

from __future__ import annotations

import orjson

from server.api.participants import events_json


def test_a_study_is_created_enrolled_and_listed(live):
    study = live.study("api-created", trials_per_condition=2, ordering="balanced")
    assert study["protocol"]["trials_per_condition"] == 2 and study["seed"] == 7 and not study["is_default"]
    with live.api() as c:
        got = c.get(f"/api/studies/{study['id']}").json()
        assert got["id"] == study["id"] and got["protocol"]["ordering"] == "balanced"
        p = c.post(f"/api/studies/{study['id']}/participants", json={"role": "novice"}).json()
        assert p["url"].endswith(f"/p/{p['token']}") and sorted(p["order"]) == ["hybrid", "manual", "mda"]
        listed = c.get(f"/api/studies/{study['id']}/participants").json()
        assert [q["id"] for q in listed] == [p["id"]]
        assert c.get(f"/api/studies/{study['id']}/trials").json() == []  # nothing played yet
        assert study["id"] in [s["id"] for s in c.get("/api/studies").json()]


def test_bad_requests_are_refused_with_reasons(live):
    with live.api() as c:
        before = len(c.get("/api/studies").json())
        r = c.post("/api/studies", json={"name": "x", "overrides": {"no_such_key": 1}})
        assert r.status_code == 422 and "no_such_key" in r.text
        r = c.post("/api/studies", json={"name": "x", "protocol": "no-such-protocol"})
        assert r.status_code == 422 and "no-such-protocol" in r.text
        r = c.post("/api/studies", json={"name": "x", "protocol": {"trials_per_condition": 1}})  # keys, not a name
        assert r.status_code == 422 and "overrides" in r.text
        r = c.post("/api/studies", json={"name": "x", "overrides": {"T": 60}})  # an earlier release's spelling
        assert r.status_code == 422 and "'T' is 'trial_steps' now" in r.text
        r = c.post("/api/studies", json={"name": "x", "expert": {"K": [[0]]}})
        assert r.status_code == 422 and "'w'" in r.text
        r = c.post("/api/studies", json={"name": "x", "surplus": 1})
        assert r.status_code == 422
        assert len(c.get("/api/studies").json()) == before
        assert c.post("/api/studies/999999/participants", json={}).status_code == 404
        r = c.post(f"/api/studies/{live.rt.default_study_id}/participants", json={"role": "captain"})
        assert r.status_code == 422
        assert c.get("/api/trials/999999").status_code == 404
        assert c.get("/api/participants/999999/events").status_code == 404


def test_live_views_answer(live):
    with live.api() as c:
        assert isinstance(c.get("/api/sessions").json(), list)
        stats = c.get("/api/stats").json()
        assert stats["sessions"] == len(live.rt.sessions) and stats["failed_batches"] == 0
        assert {"lateness", "rows_written", "commits", "dropped_ticks", "gc"} <= set(stats)


def test_events_are_sent_as_stored():
    rows = [(1, 2, None, 10.5, "meta", '{"a":[1,2]}'), (2, 2, 3, 11.0, "connect", None)]
    assert orjson.loads(events_json(rows)) == [
        {"id": 1, "participant_id": 2, "trial_id": None, "t_wall": 10.5, "kind": "meta", "data": {"a": [1, 2]}},
        {"id": 2, "participant_id": 2, "trial_id": 3, "t_wall": 11.0, "kind": "connect", "data": None}]
    assert events_json([]) == b"[]"

"""balanced ordering over real HTTP: 12 active enrollments -> each of the 6 orders twice, also with
concurrent requests, withdrawn and never-connected (abandoned) participants and pilots in between."""

from __future__ import annotations

import json
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from itertools import permutations

from websockets.sync.client import connect

ORDERS = set(permutations(("manual", "mda", "hybrid")))


def make_study(live, name, **overrides):
    with live.api() as c:
        r = c.post("/api/studies", json={"name": name, "protocol": "paper", "ordering": "balanced",
                                         "overrides": overrides, "seed": 11})
        assert r.status_code == 201, r.text
        assert r.json()["protocol"]["ordering"] == "balanced"
        return r.json()["id"]


def enroll_many(live, sid, n, role="novice", threads=16):
    def one(_):
        with live.api() as c:
            r = c.post(f"/api/studies/{sid}/participants", json={"role": role})
            assert r.status_code == 201, r.text
            return r.json()
    with ThreadPoolExecutor(threads) as ex:
        return list(ex.map(one, range(n)))


def active_orders(live, sid):
    with live.api() as c:
        ps = c.get(f"/api/studies/{sid}/participants").json()
    return ps


def test_twelve_concurrent_enrollments_cover_each_order_twice(live):
    sid = make_study(live, "balanced-concurrent")
    got = enroll_many(live, sid, 12, threads=12)
    assert sorted(p["enrollment_index"] for p in got) == list(range(12))  # no shared index
    counts = Counter(tuple(p["order"]) for p in got)
    assert set(counts) == ORDERS and set(counts.values()) == {2}


def test_withdrawn_and_pilots_do_not_count(live):
    sid = make_study(live, "balanced-withdrawn")
    first = enroll_many(live, sid, 5, threads=5)
    enroll_many(live, sid, 4, role="pilot", threads=4)  # pilots never count
    with live.api() as c:
        for p in first[:3]:
            r = c.post(f"/api/participants/{p['id']}/withdraw", json={"reason": "left the lab"})
            assert r.status_code == 200 and r.json()["withdrawn_at"] is not None
    later = enroll_many(live, sid, 10, threads=16)  # 2 still active + 10 = 12 active
    active = [p for p in first[3:]] + later
    counts = Counter(tuple(p["order"]) for p in active)
    assert set(counts) == ORDERS and set(counts.values()) == {2}
    listed = {p["id"]: p for p in active_orders(live, sid)}
    assert all(listed[p["id"]]["withdrawn_at"] for p in first[:3])


def test_never_connected_is_abandoned_but_started_counts(live):
    """abandon_after = 1 s: after it, enrolled-but-never-connected participants stop counting;
    one who connected (a trial row exists) keeps counting."""
    sid = make_study(live, "balanced-abandoned", abandon_after=1.0)
    first = enroll_many(live, sid, 6, threads=6)
    assert {tuple(p["order"]) for p in first} == ORDERS
    ws_url = live.url.replace("http", "ws") + f"/ws/participant/{first[0]['token']}"
    with connect(ws_url) as ws:  # connects: hello + trial announced (a trial row is created)
        kinds = [json.loads(ws.recv())["type"] for _ in range(2)]
    assert kinds == ["hello", "trial"]
    time.sleep(1.3)
    later = enroll_many(live, sid, 11, threads=16)
    counts = Counter(tuple(p["order"]) for p in [first[0], *later])
    assert set(counts) == ORDERS and set(counts.values()) == {2}


def test_enrollment_in_a_store_counts_the_active(store):
    """studies.enrollment.enroll on a store (SQLite and PostgreSQL): indices per role, the balanced
    orders, and the abandoned (enrolled longer ago than abandon_after, never started) left out of the counts."""
    import pytest

    from studies.plan import default_protocol
    from studies.enrollment import enroll

    sid = store.create_study("balanced", default_protocol(ordering="balanced", abandon_after=60.0), seed=3)["id"]
    first = [enroll(store, sid, f"a{i}") for i in range(6)]
    assert [p["enrollment_index"] for p in first] == list(range(6))
    assert {tuple(p["condition_order"]) for p in first} == ORDERS
    assert enroll(store, sid, "pilot", role="pilot")["enrollment_index"] == 0
    # An hour later: the first six never started (abandoned), except one who has a trial.
    with store.tx():
        store.conn().execute("UPDATE participants SET created_at = created_at - 3600")
    store.create_trial(first[0]["id"], 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)
    later = [enroll(store, sid, f"b{i}") for i in range(5)]
    assert [p["enrollment_index"] for p in later] == list(range(6, 11))
    assert {tuple(p["condition_order"]) for p in [first[0], *later]} == ORDERS
    with pytest.raises(ValueError, match="role must be one of"):
        enroll(store, sid, "x", role="observer")


def test_concurrent_enrollments_from_two_stores_stay_balanced(store_url):
    """50 enrollments at once, from 10 threads over two stores (on PostgreSQL two stores are two
    workers' connections; a SQLite file has one server, so there both are one process's): the
    indices are 0..49 and the six orders' counts differ by at most 1."""
    from records.backends import open_store
    from studies.enrollment import enroll
    from studies.plan import default_protocol

    stores = [open_store(store_url) for _ in range(2)]
    sid = stores[0].create_study("balanced", default_protocol(ordering="balanced"), seed=3)["id"]

    def one(i):
        return enroll(stores[i % 2], sid, f"c{i}")

    with ThreadPoolExecutor(10) as ex:
        got = list(ex.map(one, range(50)))
    assert sorted(p["enrollment_index"] for p in got) == list(range(50))
    counts = Counter(tuple(p["condition_order"]) for p in got)
    assert set(counts) == ORDERS and max(counts.values()) - min(counts.values()) <= 1, counts
    for s in stores:
        s.close()

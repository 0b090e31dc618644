"""Notices between workers (records/notices.py): a checked JSON payload, delivered by PostgreSQL's
NOTIFY to every connection that LISTENs on the channel, only once the sending transaction commits."""

from __future__ import annotations

import psycopg
import pytest

from records import notices
from records.backends import open_store


def test_a_notice_is_checked_both_ways():
    text = notices.encode("end_session", participant_id=7, reason="withdrawn")
    assert notices.decode(text) == {"kind": "end_session", "participant_id": 7, "reason": "withdrawn"}
    with pytest.raises(ValueError, match="unknown notice kind 'end'"):
        notices.encode("end", participant_id=7)
    with pytest.raises(ValueError, match=r"participant_id \(int\), reason \(str\)"):
        notices.encode("end_session", participant_id="7", reason="withdrawn")
    # What this version cannot read is ignored (a newer worker's kind), never an error.
    for payload in ("", "[1]", '{"kind": "later", "x": 1}', '{"kind": "end_session", "participant_id": "7"}'):
        assert notices.decode(payload) is None


def test_notify_reaches_every_listener(pg_url):
    store = open_store(pg_url)
    listeners = [psycopg.connect(pg_url, autocommit=True) for _ in range(2)]
    try:
        for c in listeners:
            c.execute(f"LISTEN {notices.CHANNEL}")
        store.notify("end_session", participant_id=3, reason="deleted")
        for c in listeners:
            got = [n.payload for n in c.notifies(timeout=2.0, stop_after=1)]
            assert [notices.decode(p) for p in got] == [{"kind": "end_session", "participant_id": 3,
                                                         "reason": "deleted"}]
        with pytest.raises(RuntimeError):  # inside a transaction that rolls back: never sent
            with store.tx() as c:
                c.execute("SELECT pg_notify(?, ?)", (notices.CHANNEL, notices.encode("end_session", participant_id=4,
                                                                                    reason="deleted")))
                raise RuntimeError("rolled back")
        assert [n.payload for n in listeners[0].notifies(timeout=0.5)] == []
    finally:
        for c in listeners:
            c.close()
        store.close()


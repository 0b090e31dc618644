"""A live process that loses its lease connection (records/leases.py): it takes every lease again
on a new one, and says which another process took meanwhile; recovery leaves alone a participant
whose session was published recently (records/live.py's heartbeat), even with the lease free."""

from __future__ import annotations

import time

import psycopg
import pytest

from records.backends import open_store
from records.live import LIVE_S
from records.status import TrialStatus


def holders(url: str) -> dict[int, str]:
    """participant id -> the application_name of the connection holding its lease (pg_locks)."""
    with psycopg.connect(url) as c:
        rows = c.execute("SELECT (l.classid::bigint << 32) | l.objid::bigint, a.application_name FROM pg_locks l "
                         "JOIN pg_stat_activity a ON a.pid = l.pid WHERE l.locktype = 'advisory' "
                         "AND l.objsubid = 1 AND l.granted").fetchall()
    return dict(rows)


@pytest.fixture
def two(pg_url):
    one, other = open_store(pg_url), open_store(pg_url)
    one.application_name += " one"  # told apart in pg_stat_activity (the same test process)
    yield one, other
    one.close()
    other.close()


def running(store, n: int) -> list[tuple[int, int]]:
    sid = store.create_study("s", {}, seed=1)["id"]
    out = []
    for i in range(n):
        pid = store.add_participant(sid, f"t{i}", "novice", i, ["manual"], 0)
        tid = store.create_trial(pid, 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)["id"]
        store.transition_trial(tid, TrialStatus.RUNNING)
        out.append((pid, tid))
    return out


def test_leases_are_taken_again_after_the_server_closed_their_connection(two, pg_url):
    one, other = two
    (a, _), (b, _) = running(one, 2)
    assert one.leases.take(a) and one.leases.take(b)
    assert one.leases.refresh() == set()  # nothing lost while the connection lives
    with psycopg.connect(pg_url, autocommit=True) as c:
        assert c.execute("SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE application_name = %s",
                         (one.application_name + " leases",)).fetchone()[0] == 1
    time.sleep(0.05)
    assert other.leases.take(b)  # the server freed one's leases: the participant connected elsewhere
    assert one.leases.refresh() == {b}  # a new connection: a is one's again, b is reported lost
    assert one.leases.held() == {a}
    now = holders(pg_url)
    assert now[a] == one.application_name + " leases" and now[b] == other.application_name + " leases"
    assert not other.leases.take(a)


def test_recovery_reads_the_heartbeat_before_it_interrupts(two):
    """A participant's lease is free (its worker still reconnecting after an outage) but its
    session was published less than LIVE_S ago: its trial is left running; once the heartbeat
    is older than that, recovery interrupts it."""
    one, other = two
    (a, ta), (b, tb) = running(one, 2)
    one.publish_live("w1", [{"participant_id": a}], now=time.time() - LIVE_S + 2)  # fresh enough
    one.publish_live("w2", [{"participant_id": b}], now=time.time() - LIVE_S - 2)  # stale
    assert other.recover() == [tb]
    assert other.get_trial(ta)["status"] == "running"
    one.publish_live("w1", [{"participant_id": a}], now=time.time() - LIVE_S - 1)
    assert other.recover() == [ta]

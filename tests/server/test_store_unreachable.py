"""The server when its PostgreSQL connections go away (the live server, both stores).

- PostgreSQL closed every connection of the server's pool (a restart, a failover): the next REST
  calls (the ticks of a trial, everything behind the experimenter token) answer 200 on new
  connections (before the pool: ``AdminShutdown`` surfaced as a 500);
- no connection to be had in time: REST answers 503 with Retry-After and says why; a participant
  connecting is refused with ``storage_unavailable`` and close 1013 (the page reconnects by itself).
- the server's lease connection closed and one participant's lease taken by another connection
  meanwhile: that session ends with ``session_moved`` and close 1012 (the page reconnects),
  the others go on; reconnecting resumes as after any drop.
- SQLite: none of this applies, and the same calls answer as always.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time

import psycopg
import pytest
from websockets.sync.client import connect

from server.bot import run as run_bot


def terminate_pool(live) -> int:
    store = live.rt.store
    with psycopg.connect(store.url, autocommit=True) as c:
        return c.execute("SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE application_name = %s "
                         "AND datname = current_database()", (store.application_name,)).fetchone()[0]


@contextlib.contextmanager
def pool_taken(live, timeout: float = 0.5):
    """Every pooled connection held by another thread, and a short wait for one."""
    pool = live.rt.store.pool
    size, old = pool.size, pool.pool.timeout
    held, release = threading.Barrier(size + 1), threading.Event()

    def hold():
        with pool.hold(timeout=10):
            held.wait()
            release.wait(20)

    threads = [threading.Thread(target=hold) for _ in range(size)]
    for t in threads:
        t.start()
    held.wait(20)
    pool.pool.timeout = timeout
    try:
        yield
    finally:
        pool.pool.timeout = old
        release.set()
        for t in threads:
            t.join()


@pytest.fixture
def played(live):
    study = live.study(f"unreachable-{time.monotonic_ns()}", conditions=["manual"], trials_per_condition=1, trial_steps=20, countdown=0)
    p = live.enroll(study["id"])
    res = run_bot(live.ws, p["token"], max_trials=1)
    return study, p, res.trials[0].end["id"]


def test_rest_after_postgresql_closed_the_pools_connections(live, played):
    study, p, trial = played

    def close_them():  # SQLite: nothing to close, and the same calls answer as always
        if live.rt.store.shared:
            assert terminate_pool(live) >= 1  # the premise: the server had pooled connections to lose

    with live.api() as c:
        close_them()
        ticks = c.get(f"/api/trials/{trial}/ticks")
        assert ticks.status_code == 200 and len(ticks.text.splitlines()) == 20
        close_them()
        assert c.get(f"/api/studies/{study['id']}/participants").status_code == 200
        close_them()
        assert c.get(f"/api/studies/{study['id']}/export", params={"table": "ticks"}).text.count("\n") == 21


def test_no_connection_in_time_is_a_503_and_a_participant_is_told_to_wait(live, played):
    study, p, trial = played
    if not live.rt.store.shared:
        with live.api() as c:  # SQLite: the same calls, answered as always
            assert c.get(f"/api/trials/{trial}").status_code == 200
        return
    with pool_taken(live), live.api() as c:
        for path in (f"/api/trials/{trial}", f"/api/trials/{trial}/ticks", "/api/studies"):
            r = c.get(path)
            assert r.status_code == 503 and r.headers["retry-after"] == "5", (path, r.status_code, r.text)
            assert "database cannot be reached" in r.json()["detail"]
        with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None) as ws:
            first = json.loads(ws.recv())
            with contextlib.suppress(Exception):
                ws.recv()
        assert first["code"] == "storage_unavailable" and ws.close_code == 1013, (first, ws.close_code)
        assert c.get("/api/health").status_code == 200  # health never waits for the store
    with live.api() as c:
        assert c.get(f"/api/trials/{trial}").status_code == 200


def test_a_lease_taken_elsewhere_after_a_reconnect_ends_the_session_with_1012(live):
    if not live.rt.store.shared:
        pytest.skip("SQLite: one server holds every lease of its file")
    import asyncio
    import time as clock

    from server.bot import play

    study = live.study(f"moved-{time.monotonic_ns()}", conditions=["manual"], trials_per_condition=3, trial_steps=600, countdown=0)
    p = live.enroll(study["id"])
    log: list[dict] = []
    result = {}
    bot = threading.Thread(target=lambda: result.update(r=asyncio.run(play(live.ws, p["token"], on_message=log.append,
                                                                         keep_states=False))))
    bot.start()
    deadline = clock.monotonic() + 30
    while not any(m["type"] == "state" for m in log):
        assert clock.monotonic() < deadline, "the session did not start"
        clock.sleep(0.02)
    store = live.rt.store
    other = psycopg.connect(store.url, autocommit=True)
    try:
        for _ in range(5):  # the server's own once-a-second refresh may take it back first: try again
            other.execute("SELECT pg_terminate_backend(pid, 2000) FROM pg_stat_activity WHERE application_name = %s "
                          "AND datname = current_database()", (store.application_name + " leases",))
            if other.execute("SELECT pg_try_advisory_lock(%s)", (p["id"],)).fetchone()[0]:
                break
        else:
            pytest.fail("never took the lease between the server's refreshes")
        bot.join(10)
        assert not bot.is_alive(), "the session was not ended"
        res = result["r"]
        assert res.close_code == 1012 and res.errors[-1]["code"] == "session_moved", (res.close_code, res.errors)
        assert not live.rt.store.leases.take(p["id"])  # it is the other connection's
    finally:
        other.close()  # its lease goes with it
    with connect(f"{live.ws}/ws/participant/{p['token']}", compression=None) as ws:  # resumes as after a drop
        hello, trial = json.loads(ws.recv()), json.loads(ws.recv())
    assert hello["type"] == "hello" and trial["type"] == "trial", (hello, trial)
    assert (trial["trial"]["index"], trial["trial"]["attempt"]) == (0, 2)

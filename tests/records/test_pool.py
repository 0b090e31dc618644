"""A PostgreSQL store's connections (records/pool.py): bounded, replaced when the server closed
them, a read whose connection broke under it run once more, a write never; no connection to be
had is one of the store's ``unreachable_errors`` (what the server answers with 503)."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import psycopg
import pytest

from records.pgstore import PgStore
from records.status import TrialStatus

SIZE = 4


@pytest.fixture
def pg(pg_url):
    s = PgStore(pg_url, application_name=f"hsc pool test {time.monotonic_ns()}", pool_size=SIZE, pool_timeout=1.0)
    yield s
    s.close()


def backends(url: str, name: str) -> int:
    with psycopg.connect(url) as c:
        return c.execute("SELECT count(*) FROM pg_stat_activity WHERE application_name = %s", (name,)).fetchone()[0]


def terminate(url: str, name: str) -> int:
    with psycopg.connect(url, autocommit=True) as c:
        return c.execute("SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE application_name = %s",
                         (name,)).fetchone()[0]


def test_connections_the_server_closed_are_replaced(pg, pg_url):
    sid = pg.create_study("s", {}, seed=1)["id"]
    pid = pg.add_participant(sid, "tok", "novice", 0, ["manual"], 0)
    assert terminate(pg_url, pg.application_name) >= 1  # the premise: the pool had connections to lose
    # Every way the store uses a connection works on, each on a fresh one.
    assert pg.get_study(sid)["name"] == "s"  # a read
    tid = pg.create_trial(pid, 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)["id"]  # a transaction
    with pg.holding() as c:  # the writer's batch
        pg.begin_write(c)
        pg.transition_trial(tid, TrialStatus.RUNNING, conn=c)
        c.execute("COMMIT")
    assert terminate(pg_url, pg.application_name) >= 1
    with pg.stream() as c:  # an export's stream
        assert c.execute("SELECT status FROM trials WHERE id = ?", (tid,)).fetchone()[0] == "running"


def test_a_read_whose_connection_breaks_under_it_runs_once_more(pg, pg_url):
    with psycopg.connect(pg_url, autocommit=True) as c:
        c.execute("CREATE SEQUENCE runs")
        # The first run terminates its own backend: the connection breaks under the statement.
        got = pg.conn().execute("SELECT CASE WHEN nextval('runs') = 1 THEN pg_terminate_backend(pg_backend_pid()) "
                                "ELSE true END").fetchone()[0]
        assert got is True
        assert c.execute("SELECT last_value FROM runs").fetchone()[0] == 2  # run twice


def test_a_write_whose_connection_breaks_is_not_run_again(pg, pg_url):
    with psycopg.connect(pg_url, autocommit=True) as c:
        c.execute("CREATE SEQUENCE runs")
        c.execute("CREATE TABLE written (n int)")
        with pytest.raises(pg.unreachable_errors):
            pg.conn().execute("INSERT INTO written SELECT nextval('runs') WHERE pg_terminate_backend(pg_backend_pid())")
        assert c.execute("SELECT last_value FROM runs").fetchone()[0] == 1  # run once
        assert c.execute("SELECT count(*) FROM written").fetchone()[0] == 0


def test_many_threads_share_the_pool_within_its_size(pg, pg_url):
    peak, stop = [0], threading.Event()

    def watch():
        while not stop.is_set():
            peak[0] = max(peak[0], backends(pg_url, pg.application_name))
            time.sleep(0.005)

    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        with ThreadPoolExecutor(32) as ex:
            got = list(ex.map(lambda i: pg.conn().execute("SELECT ?::int FROM pg_sleep(0.01)", (i,)).fetchone()[0],
                              range(300)))
    finally:
        stop.set()
        watcher.join()
    assert got == list(range(300))
    assert 2 <= peak[0] <= SIZE, f"{peak[0]} connections for a pool of {SIZE}"


def test_no_free_connection_is_an_unreachable_store_error(pg):
    """Every connection held (a burst of long requests): the next query waits its timeout (1 s
    here), then fails with an error the server answers with 503, not a hang or a 500."""
    held, release = threading.Barrier(SIZE + 1), threading.Event()

    def hold():
        with pg.pool.hold():
            held.wait()
            release.wait(10)

    threads = [threading.Thread(target=hold) for _ in range(SIZE)]
    for t in threads:
        t.start()
    held.wait()
    t0 = time.monotonic()
    try:
        with pytest.raises(pg.unreachable_errors, match="couldn't get a connection"):
            pg.get_config("anything")
        waited = time.monotonic() - t0
    finally:
        release.set()
        for t in threads:
            t.join()
    assert 0.9 <= waited <= 5.0, waited  # the pool's timeout, not forever
    assert pg.get_config("anything") is None  # free again


def test_a_tick_export_reads_on_one_connection(pg):
    """studies.results' tick export holds one pooled connection for all its trials (it opened a
    connection a trial before the pool): exporting 6 trials takes as many connections from the
    pool as exporting 1, and opens none once the pool is warm."""
    import numpy as np

    from records import ticks
    from studies import results

    def study(name: str, n: int) -> int:
        sid = pg.create_study(name, {}, seed=1)["id"]
        pid = pg.add_participant(sid, f"tok-{name}", "novice", 0, ["manual"], 0)
        for i in range(n):
            tid = pg.create_trial(pid, i, 0, "manual", [0.0] * 6, i, 300, 0.033)["id"]
            pg.transition_trial(tid, TrialStatus.RUNNING)
            rows = np.zeros((4, ticks.WIDTH))
            rows[:, 0] = np.arange(4)
            pg.insert_tick_bytes([(tid, pid, 0, 4, rows.astype(ticks.DTYPE).tobytes())])
        return sid

    def export(sid: int) -> tuple[int, int, int]:
        before = pg.pool.stats()
        lines = "".join(results.export(pg, sid, "csv", table="ticks")).splitlines()
        after = pg.pool.stats()
        return (len(lines) - 1, after.get("requests_num", 0) - before.get("requests_num", 0),
                after.get("connections_num", 0) - before.get("connections_num", 0))

    one, six = study("one", 1), study("six", 6)
    export(six)  # warm: the pool holds what an export needs
    (n1, taken1, _), (n6, taken6, opened) = export(one), export(six)
    assert (n1, n6) == (4, 24)
    assert taken6 == taken1 and opened == 0, (taken1, taken6, opened)


def test_streams_leave_half_the_pool_to_everything_else(pg):
    """Long exports cannot starve the writer: with max_streams streams open, another waits the
    pool's timeout and fails (a 503), while statements and the writer's hold still get theirs."""
    streams = [pg.stream() for _ in range(pg.pool.max_streams)]
    try:
        assert pg.pool.max_streams == SIZE // 2
        with pytest.raises(pg.unreachable_errors, match="exports are being streamed already"):
            pg.stream()
        assert pg.get_config("anything") is None
        with pg.holding() as c:
            assert c.execute("SELECT 1").fetchone()[0] == 1
    finally:
        for st in streams:
            st.close()
    with pg.stream() as c:  # one finished: the next may stream
        assert c.execute("SELECT 2").fetchone()[0] == 2

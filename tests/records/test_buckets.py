"""records.buckets: a read-change-write of one counter row is atomic across connections (the
workers of a shared store), on both databases: no count is lost, not even on the first one."""

from __future__ import annotations

import threading
import time

from records import buckets
from records.backends import open_store


def add_one(state):
    n = 0.0 if state is None else state[0]
    return (n + 1.0, time.time()), n


def test_concurrent_counts_from_many_connections_are_all_kept(store_url):
    stores = [open_store(store_url) for _ in range(4)]  # as many processes' stores, each its own connections
    seen: list[float] = []
    lock = threading.Lock()
    start = threading.Barrier(8)

    def count(s):
        start.wait()  # all at once: the first takes race to insert the row
        for _ in range(25):
            before = buckets.take(s, "test", "10.0.0.9", add_one)
            with lock:
                seen.append(before)

    threads = [threading.Thread(target=count, args=(stores[i % 4],)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        (n,) = stores[0].conn().execute("SELECT tokens FROM rate_buckets WHERE kind = 'test'").fetchone()
        assert n == 200  # 8 threads x 25: none lost
        assert sorted(seen) == [float(i) for i in range(200)]  # each saw a value no other saw
    finally:
        for s in stores:
            s.close()


def test_prune_deletes_only_old_buckets_of_its_kind(store):
    buckets.take(store, "visit", "a", lambda s: ((1.0, 100.0), None))
    buckets.take(store, "visit", "b", lambda s: ((1.0, 900.0), None))
    buckets.take(store, "auth", "a", lambda s: ((1.0, 100.0), None))
    assert buckets.prune(store, "visit", before=500.0) == 1
    rows = store.conn().execute("SELECT kind, key FROM rate_buckets ORDER BY kind, key").fetchall()
    assert [tuple(r) for r in rows] == [("auth", "a"), ("visit", "b")]

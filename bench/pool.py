"""Pool bench: what a statement costs through the PostgreSQL store's pool (records/pool.py),
against the baseline it replaced, a connection of each thread's own, in the same run.

    .venv/bin/python bench/pool.py                       # a throwaway cluster
    .venv/bin/python bench/pool.py --database postgresql://user@host/db --threads 1 8 32

For each thread count it runs ``--statements`` short reads (the experimenter-token check's
``SELECT value FROM config WHERE key = ?``) spread over the threads, first on the store's pool
(``--pool`` connections, each checked before use: one more round trip), then on one psycopg
connection per thread, and prints µs a statement (wall time / statements) and the connections
each way opened (pg_stat_activity at the end). The pool's price is that check and its lock;
what it buys is a bound on connections and connections that come back after a restart.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SQL = "SELECT value FROM config WHERE key = ?"


def run(threads: int, n: int, execute) -> float:
    """µs a statement, ``n`` statements over ``threads`` threads, each through ``execute()``."""
    per = n // threads
    start = threading.Barrier(threads + 1)

    def work(_):
        start.wait()
        for _ in range(per):
            execute(SQL, ("x",)).fetchone()

    with ThreadPoolExecutor(threads) as ex:
        futures = [ex.submit(work, i) for i in range(threads)]
        start.wait()
        t0 = time.perf_counter()
        for f in futures:
            f.result()
        return (time.perf_counter() - t0) / (per * threads) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--database", default=None, help="a PostgreSQL URL (default: a throwaway cluster)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--statements", type=int, default=4000)
    ap.add_argument("--pool", type=int, default=10)
    args = ap.parse_args()
    cluster = None
    if args.database is None:
        from server.devtools.pgcluster import Cluster

        cluster = Cluster.temporary(durable=False).start()
    try:
        import psycopg

        from records.db import PgConnection
        from records.pgstore import PgStore

        url = args.database or cluster.database("bench_pool")
        store = PgStore(url, application_name="bench pool", pool_size=args.pool)
        watch = psycopg.connect(url, autocommit=True)
        count = lambda name: watch.execute("SELECT count(*) FROM pg_stat_activity WHERE application_name = %s",  # noqa: E731
                                           (name,)).fetchone()[0]
        print(f"{'threads':>7} | {'pool, us/stmt':>13} | {'own, us/stmt':>12} | pool conns | own conns")
        for threads in args.threads:
            run(threads, 400, store.conn().execute)  # warm
            pooled = run(threads, args.statements, store.conn().execute)
            pool_conns = count("bench pool")
            local = threading.local()
            own_conns: list = []

            def own(sql, params):
                c = getattr(local, "c", None)
                if c is None:
                    c = local.c = PgConnection(url, "bench own")
                    own_conns.append(c)
                return c.execute(sql, params)

            mine = run(threads, args.statements, own)
            n_own = count("bench own")
            for c in own_conns:
                c.close()
            print(f"{threads:>7} | {pooled:>13.0f} | {mine:>12.0f} | {pool_conns:>10} | {n_own:>9}")
        watch.close()
        store.close()
    finally:
        if cluster is not None:
            cluster.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Ingest bench: how many ticks a second one store takes, sustained, through the server's writer.

    .venv/bin/python bench/ingest.py                         # SQLite, then PostgreSQL (a throwaway cluster)
    .venv/bin/python bench/ingest.py --database postgresql://user@host/db --writers 4 --rate 90000

Each *writer* is a process like one server worker: the server's own ``TickWriter`` (one
thread, a commit every 0.25 s, 5-tick blocks; on PostgreSQL binary COPY) fed by a producer
thread that plays ``sessions`` 30 Hz sessions, each with a running trial, each block under its
own trial and participant (the ownership trigger checks every one). ``--rate R`` offers R
ticks/s in total (split over the writers) for ``--seconds`` (default 60); ``--rate 0`` offers
as fast as the writers take (at most 100,000 ticks queued a writer): the store's ceiling, at
the cost of a backlog of up to that many ticks (the sustained rates say what holds ≤ 0.5 s).

It prints, per store: ticks/s offered over the window and committed (everything offered, by
the time the last commit returned), the worst backlog (how far the commits fell behind the
offered ticks, in seconds: the kill -9 loss bound is ~0.5 s), the writer processes' CPU
(producers included) and the rest of the machine's busy CPU (the database server, on
PostgreSQL; 100 % = one core). A rate is *sustained* when the committed rate is within 2 %
of the offered one and the backlog stays under 0.5 s. The PostgreSQL cluster it starts itself
is durable (fsync and synchronous_commit on), like a production one.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BLOCK = 5
HZ = 30.0
CEILING_QUEUE = 100_000  # ticks queued at most a writer while measuring the ceiling (~20 MB)


def setup(url: str, sessions: int, base: int) -> list[tuple[int, int]]:
    """``sessions`` running trials, each of its own participant: (trial_id, participant_id)."""
    from records.status import TrialStatus
    from records.backends import open_store

    store = open_store(url)
    sid = store.create_study(f"ingest-{base}-{time.time_ns()}", {}, seed=1)["id"]
    out = []
    with store.tx() as c:
        for i in range(sessions):
            pid = store.add_participant(sid, f"ingest-{base}-{i}-{time.time_ns()}", "novice", base + i, ["manual"], i)
            tid = store.create_trial(pid, 0, 0, "manual", [0.0] * 6, i, 10**6, 1 / HZ, conn=c)["id"]
            store.transition_trial(tid, TrialStatus.RUNNING, conn=c)
            out.append((tid, pid))
    store.close()
    return out


def writer_process(url: str, trials: list[tuple[int, int]], rate: float, seconds: float, out) -> None:
    """One worker's writer fed at ``rate`` ticks/s (0: as fast as it takes); reports to ``out``."""
    import numpy as np

    from records.backends import open_store
    from server.writer import TickWriter

    store = open_store(url)
    writer = TickWriter(store, interval=0.25)
    from records.ticks import WIDTH

    rows = np.zeros((BLOCK, WIDTH))
    blocks = []
    for j in range(64):  # distinct payloads, k in column 0 as the clock writes it
        rows[:, 1:] = np.random.default_rng(j).normal(size=(BLOCK, WIDTH - 1))
        blocks.append(rows.copy())
    writer.start()
    offered = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    worst_lag = 0.0
    k = 0
    next_report = t0 + 1.0
    while True:
        now = time.perf_counter()
        if now - t0 >= seconds:
            break
        if rate > 0:
            due = int(rate * (now - t0)) - offered  # ticks owed by now
        else:
            due = max(0, CEILING_QUEUE - (offered - writer.rows_written))  # a bounded queue, never empty
        n_blocks = due // BLOCK
        if n_blocks <= 0:
            time.sleep(0.002)
            continue
        for _ in range(n_blocks):
            tid, pid = trials[(offered // BLOCK) % len(trials)]
            b = blocks[k % 64]
            b[:, 0] = np.arange(k * BLOCK, k * BLOCK + BLOCK)  # k ascending per trial
            writer.ticks(tid, pid, k * BLOCK, BLOCK, b.tobytes())
            offered += BLOCK
            if (offered // BLOCK) % len(trials) == 0:
                k += 1
        if now >= next_report:
            lag = (offered - writer.rows_written) / (rate if rate > 0 else max(1.0, writer.rows_written / (now - t0)))
            worst_lag = max(worst_lag, lag)
            next_report = now + 1.0
    t_end = time.perf_counter()
    writer.stop()  # commits what is queued
    t_flushed = time.perf_counter()
    committed = writer.rows_written
    writer_cpu = time.process_time() - c0
    out.put({"offered": offered, "committed": committed, "seconds": t_end - t0, "flushed": t_flushed - t0,
             "cpu": writer_cpu,
             "worst_lag": worst_lag, "refused": writer.refused_blocks, "commits": writer.commits,
             "failed": writer.failed_batches})
    store.close()


def machine_cpu() -> float:
    """CPU-seconds the whole machine has been busy (all cores, /proc/stat)."""
    f = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(f[:8]) - f[3] - f[4]) / os.sysconf("SC_CLK_TCK")  # minus idle and iowait


def run(url: str, writers: int, sessions: int, rate: float, seconds: float, cpus: list[int] | None) -> dict:
    per = [setup(url, sessions, i * sessions) for i in range(writers)]
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    cpu0 = machine_cpu()
    procs = [ctx.Process(target=writer_process, args=(url, per[i], rate / writers, seconds, q)) for i in range(writers)]
    for i, p in enumerate(procs):
        p.start()
        if cpus:
            os.sched_setaffinity(p.pid, {cpus[i % len(cpus)]})
    results = [q.get(timeout=seconds + 120) for _ in procs]
    for p in procs:
        p.join()
    busy = machine_cpu() - cpu0
    wall, flushed = max(r["seconds"] for r in results), max(r["flushed"] for r in results)
    offered, committed = sum(r["offered"] for r in results), sum(r["committed"] for r in results)
    writer_cpu = sum(r["cpu"] for r in results)
    return {"offered_per_s": offered / wall, "committed_per_s": committed / flushed,
            "worst_lag_s": max(r["worst_lag"] for r in results),
            "writer_cpu": writer_cpu / flushed, "db_cpu": max(0.0, busy - writer_cpu) / flushed,
            "refused": sum(r["refused"] for r in results), "failed": sum(r["failed"] for r in results),
            "commits": sum(r["commits"] for r in results)}


def report(name: str, rate: float, r: dict) -> None:
    sustained = r["committed_per_s"] >= 0.98 * r["offered_per_s"] and r["worst_lag_s"] < 0.5
    what = f"offered {rate:,.0f}/s" if rate else "as fast as taken"
    print(f"{name:<11} {what:<22} committed {r['committed_per_s']:>9,.0f} ticks/s (offered {r['offered_per_s']:,.0f})"
          f"  worst backlog {r['worst_lag_s']:.2f} s  writers' CPU {100 * r['writer_cpu']:.0f} %"
          f"  the rest {100 * r['db_cpu']:.0f} %  commits {r['commits']}  refused {r['refused']}  failed {r['failed']}"
          + ("  SUSTAINED" if rate and sustained else ""), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database", action="append", help="store URL(s); default: a SQLite file and a throwaway "
                    "durable PostgreSQL cluster")
    ap.add_argument("--writers", type=int, default=2, help="writer processes (server workers), default 2")
    ap.add_argument("--sessions", type=int, default=0, help="sessions (running trials) per writer; default: "
                    "the offered rate's at 30 Hz (1500 for the ceiling)")
    ap.add_argument("--rate", type=float, action="append", help="ticks/s offered in total (0: the ceiling); "
                    "repeatable; default: 0 and 90000")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--cpus", default="", help="pin the writers round-robin to these CPUs, e.g. 1 (default: none)")
    args = ap.parse_args()
    rates = args.rate or [0.0, 90_000.0]
    cpus = [int(c) for c in args.cpus.split(",") if c] or None
    cluster = None
    urls = args.database
    with tempfile.TemporaryDirectory(prefix="hsc-ingest-", dir=ROOT) as tmp:
        if not urls:
            from server.devtools.pgcluster import Cluster

            cluster = Cluster.temporary(durable=True).start()
            urls = [f"sqlite:///{Path(tmp) / 'ingest.sqlite3'}", cluster.database("ingest")]
        print(f"{args.writers} writer process(es) on PostgreSQL (1 on SQLite), {args.seconds:.0f} s a run, "
              f"{os.cpu_count()} CPUs", flush=True)
        try:
            for url in urls:
                name = "PostgreSQL" if url.startswith("postgres") else "SQLite"
                writers = args.writers if name == "PostgreSQL" else 1  # a SQLite file has one server
                for rate in rates:
                    sessions = args.sessions or max(1, int((rate or 45_000 * writers) / HZ / writers))
                    report(f"{name} x{writers}", rate, run(url, writers, sessions, rate, args.seconds, cpus))
        finally:
            if cluster is not None:
                cluster.stop()


if __name__ == "__main__":
    main()

"""Tick storage: database pages per raw tick byte, after a load run, against the earlier layout.

    .venv/bin/python bench/storage.py --sessions 100 --duration 120
    .venv/bin/python bench/storage.py --db DATA/hsc.sqlite3     # an existing database

Runs the platform under ``bench/load.py``'s bots (K sessions for the duration, the paper's
conditions, trials staggered over T = 300), then counts with SQLite's ``dbstat`` table the
pages the ticks take: ``tick_blocks`` and its index, against the raw tick bytes (``records.ticks.WIDTH`` float64 a
tick). For comparison it writes the very same ticks, in the order they arrived (the table's
rowid order), into the layout of the releases before (blocks of 8 ticks in a WITHOUT ROWID
table keyed by (trial_id, k0)) in a scratch database and counts that too.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from records import ticks as tick_layout  # noqa: E402

TICK_BYTES = tick_layout.BYTES
V1_TABLE = ("CREATE TABLE tick_blocks (trial_id INTEGER NOT NULL, k0 INTEGER NOT NULL, k1 INTEGER NOT NULL, "
            "n INTEGER NOT NULL, data BLOB NOT NULL, PRIMARY KEY (trial_id, k0)) WITHOUT ROWID")


def pages(db: sqlite3.Connection, *names: str) -> int:
    q = f"SELECT COALESCE(SUM(pgsize), 0) FROM dbstat WHERE name IN ({', '.join('?' * len(names))})"
    return db.execute(q, names).fetchone()[0]


def measure(path: Path) -> dict:
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    ticks = db.execute("SELECT COALESCE(SUM(n), 0) FROM tick_blocks").fetchone()[0]
    raw = ticks * TICK_BYTES
    table, index = pages(db, "tick_blocks"), pages(db, "tick_blocks_by_trial")
    total = db.execute("SELECT page_count * page_size FROM pragma_page_count, pragma_page_size").fetchone()[0]
    # The earlier layout, fed the same ticks in arrival order, 8 to a block per trial.
    with tempfile.TemporaryDirectory() as tmp:
        old = sqlite3.connect(Path(tmp) / "v1.sqlite3")
        old.execute(V1_TABLE)
        pending: dict[int, list[np.ndarray]] = {}
        for tid, n, data in db.execute("SELECT trial_id, n, data FROM tick_blocks ORDER BY id"):
            rows = pending.setdefault(tid, [])
            rows.extend(tick_layout.decode_block(n, data))
            while len(rows) >= 8:
                block, pending[tid] = rows[:8], rows[8:]
                rows = pending[tid]
                old.execute("INSERT OR REPLACE INTO tick_blocks VALUES (?, ?, ?, 8, ?)",
                            (tid, int(block[0][0]), int(block[-1][0]), np.array(block).tobytes()))
        for tid, rows in pending.items():
            if rows:
                old.execute("INSERT OR REPLACE INTO tick_blocks VALUES (?, ?, ?, ?, ?)",
                            (tid, int(rows[0][0]), int(rows[-1][0]), len(rows), np.array(rows).tobytes()))
        old.commit()
        v1 = pages(old, "tick_blocks")
        old.close()
    db.close()
    return {"ticks": ticks, "raw_mb": raw / 1e6, "table_mb": table / 1e6, "index_mb": index / 1e6,
            "ratio": (table + index) / raw if raw else float("nan"), "file_mb": total / 1e6,
            "v1_mb": v1 / 1e6, "v1_ratio": v1 / raw if raw else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=100)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--db", type=Path, help="measure this database instead of running the load bench")
    args = ap.parse_args()
    if args.db is None:
        sys.path.insert(0, str(ROOT / "bench"))
        import load

        r = load.run_one("platform", args.sessions, args.duration, args.warmup, "shared")
        print(f"load run: {r['held']}/{args.sessions} held at 30 Hz, p99 lateness {r['p99_ms']} ms, "
              f"{r['dropped']} dropped, server CPU {r['cpu']:.0%}; data in {r['data']}")
        args.db = Path(r["data"]) / "hsc.sqlite3"
    m = measure(args.db)
    print(f"{m['ticks']} ticks = {m['raw_mb']:.1f} MB raw")
    print(f"this layout:    {m['table_mb']:.1f} MB table + {m['index_mb']:.2f} MB index = {m['ratio']:.3f}x raw "
          f"(database file {m['file_mb']:.1f} MB)")
    print(f"earlier layout: {m['v1_mb']:.1f} MB = {m['v1_ratio']:.3f}x raw "
          "(the same ticks, 8-tick WITHOUT ROWID blocks)")


if __name__ == "__main__":
    main()

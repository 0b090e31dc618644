"""Tick blocks in the SQLite store: round trip, the first release's per-tick table migrated."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from server.store import TICK_COLUMNS, Store

OLD_TICKS_TABLE = """
CREATE TABLE ticks (
    trial_id INTEGER NOT NULL, k INTEGER NOT NULL, t REAL NOT NULL, lateness REAL NOT NULL,
    x0 REAL, x1 REAL, x2 REAL, x3 REAL, x4 REAL, x5 REAL,
    xn0 REAL, xn1 REAL, xn2 REAL, xn3 REAL, xn4 REAL, xn5 REAL,
    uh0 REAL, uh1 REAL, ua0 REAL, ua1 REAL, u0 REAL, u1 REAL,
    theta REAL NOT NULL, mode INTEGER NOT NULL, stale INTEGER NOT NULL,
    PRIMARY KEY (trial_id, k)) WITHOUT ROWID;
"""


def make_trials(store: Store, n: int) -> list[int]:
    study = store.create_study("s", {}, seed=1)
    pid = store.conn().execute(
        "INSERT INTO participants (study_id, token, role, enrollment_index, condition_order, seed, created_at) "
        "VALUES (?, 'tok', 'novice', 0, '[]', 0, 0)", (study["id"],)).lastrowid
    return [store.create_trial(pid, i, 0, "manual", [0.0] * 6, i, 300, 0.033)["id"] for i in range(n)]


def tick_rows(trial_id: int, ks, rng) -> list[tuple]:
    return [(trial_id, k, k * 0.033, float(rng.uniform(0, 1e-3)), *rng.normal(0, 100, 12).tolist(),
             *rng.uniform(-1, 1, 6).tolist(), float(rng.choice([0.0, 0.5, 1.0])), int(rng.integers(0, 3)),
             int(rng.integers(0, 2))) for k in ks]


def expected(row: tuple) -> dict:
    return {"k": row[1], "t": row[2], "lateness": row[3], "x": list(row[4:10]), "x_next": list(row[10:16]),
            "u_h": list(row[16:18]), "u_a": list(row[18:20]), "u": list(row[20:22]), "theta": row[22],
            "mode": row[23], "stale": bool(row[24])}


def test_ticks_round_trip_through_blocks(tmp_path):
    store = Store(tmp_path / "db.sqlite3")
    a, b = make_trials(store, 2)
    rng = np.random.default_rng(0)
    ra, rb = tick_rows(a, range(50), rng), tick_rows(b, range(20), rng)
    # Interleaved batches, as the writer receives blocks from several sessions.
    store.insert_ticks(ra[:8] + rb[:8] + ra[8:30])
    store.insert_ticks(rb[8:] + ra[30:])
    assert store.get_ticks(a) == [expected(r) for r in ra]
    assert store.get_ticks(b) == [expected(r) for r in rb]
    assert store.count_ticks(a) == 50 and store.count_ticks(b) == 20
    blocks = store.conn().execute("SELECT trial_id, k0, k1, n FROM tick_blocks ORDER BY trial_id, k0").fetchall()
    assert [tuple(r) for r in blocks] == [(a, 0, 7, 8), (a, 8, 29, 22), (a, 30, 49, 20), (b, 0, 7, 8), (b, 8, 19, 12)]


def test_a_row_of_the_wrong_width_is_refused(tmp_path):
    store = Store(tmp_path / "db.sqlite3")
    (a,) = make_trials(store, 1)
    with pytest.raises(ValueError, match="25 values"):
        store.insert_ticks([(a, 0, 0.0, 0.0, 1.0)])


def test_the_first_releases_tick_table_is_migrated(tmp_path):
    path = tmp_path / "db.sqlite3"
    store = Store(path)
    a, b = make_trials(store, 2)
    store.close()
    rng = np.random.default_rng(1)
    old = tick_rows(a, range(300), rng) + tick_rows(b, [0, 1, 2, 5, 6], rng)  # a gap is kept as a gap
    db = sqlite3.connect(path)
    db.executescript(OLD_TICKS_TABLE)
    db.executemany(f"INSERT INTO ticks ({', '.join(TICK_COLUMNS)}) VALUES ({', '.join('?' * len(TICK_COLUMNS))})",
                   old)
    db.commit()
    db.close()
    store = Store(path)
    assert store.get_ticks(a) == [expected(r) for r in old[:300]]
    assert [t["k"] for t in store.get_ticks(b)] == [0, 1, 2, 5, 6]
    assert store.conn().execute("SELECT name FROM sqlite_master WHERE name = 'ticks'").fetchone() is None


def test_a_batched_ticks_table_reads_back_as_its_rows(tmp_path):
    """What the clock stores (tick_table bytes) is what Store.iter_ticks gives back."""
    from core.arbiter import HybridSharedController, Manual
    from core.batch import step_many
    from core.expert import ExpertModel
    from core.plant import PlanarQuadrotor
    from core.trial import TrialRun
    from server.store import tick_table

    store = Store(tmp_path / "db.sqlite3")
    a, b = make_trials(store, 2)
    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    runs = [TrialRun(plant, HybridSharedController(plant, expert), np.array([100.0, 600, 0, 0, 0, 0])),
            TrialRun(plant, Manual(plant), np.array([-50.0, 580, 0, 0, 0, 0]))]
    rng = np.random.default_rng(2)
    stored = {a: [], b: []}
    expect = {a: [], b: []}
    for k in range(12):
        batch = step_many(runs, rng.uniform(-1, 1, (2, 2)))
        t, late, stale = [k * 0.033, k * 0.033 + 1e-4], [1e-3, 2e-3], [0, k % 2]
        rows = tick_table(batch, t, late, stale).tobytes()
        for i, tid in enumerate((a, b)):
            stored[tid].append(rows[i * len(rows) // 2:(i + 1) * len(rows) // 2])
            r = batch.record(i)
            expect[tid].append({"k": k, "t": t[i], "lateness": late[i], "x": r.x.tolist(), "x_next": r.x_next.tolist(),
                                "u_h": r.u_h.tolist(), "u_a": r.u_a.tolist(), "u": r.u.tolist(), "theta": r.theta,
                                "mode": r.mode, "stale": bool(stale[i])})
    store.insert_tick_bytes([(tid, 0, 12, b"".join(stored[tid])) for tid in (a, b)])
    assert store.get_ticks(a) == expect[a] and store.get_ticks(b) == expect[b]
    with pytest.raises(ValueError, match="bytes"):
        store.insert_tick_bytes([(a, 12, 2, b"\0" * 8)])

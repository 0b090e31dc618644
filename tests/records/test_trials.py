"""Tick blocks in the SQLite store: round trip, pages used against the raw bytes (dbstat), a
block stored only under its own running trial, the earlier layouts migrated on open."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from records.status import TrialStatus
from records.store import TICK_BLOCK, TICK_COLUMNS, Store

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
    blocks = store.conn().execute("SELECT trial_id, k0, n FROM tick_blocks ORDER BY trial_id, k0").fetchall()
    assert [tuple(r) for r in blocks] == [(a, 0, 8), (a, 8, 22), (a, 30, 20), (b, 0, 8), (b, 8, 12)]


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
    from records.store import tick_table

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
    pid = store.get_trial(a)["participant_id"]
    assert store.insert_tick_bytes([(tid, pid, 0, 12, b"".join(stored[tid])) for tid in (a, b)]) == 0
    assert store.get_ticks(a) == expect[a] and store.get_ticks(b) == expect[b]
    with pytest.raises(ValueError, match="bytes"):
        store.insert_tick_bytes([(a, pid, 12, 2, b"\0" * 8)])


# The tick table of the releases before the compact layout (server/store.py at 5479c95):
# blocks of 8 ticks (1.5 KB) in a WITHOUT ROWID table keyed by (trial_id, k0).
V1_BLOCKS_TABLE = """
CREATE TABLE tick_blocks (
    trial_id INTEGER NOT NULL, k0 INTEGER NOT NULL, k1 INTEGER NOT NULL, n INTEGER NOT NULL,
    data BLOB NOT NULL, PRIMARY KEY (trial_id, k0)) WITHOUT ROWID;
"""
RAW_TICK_BYTES = 8 * 24  # 24 float64 per tick (TICK_COLUMNS without trial_id), as documented


def encode(rows: list[tuple]) -> bytes:
    return np.array([r[1:] for r in rows], dtype="<f8").tobytes()


def interleaved_blocks(trials: list[int], pid: int, ticks: int, block: int, rng) -> list[tuple]:
    """What the writer receives from sessions running side by side: each trial's next block in
    turn, ``(trial_id, participant_id, k0, rows)``."""
    rows = {t: tick_rows(t, range(ticks), rng) for t in trials}
    return [(t, pid, k0, rows[t][k0:k0 + block]) for k0 in range(0, ticks, block) for t in trials]


def pages_of(db: sqlite3.Connection, *names: str) -> int:
    """Bytes of the pages (b-tree and overflow) the named tables and indexes use, from dbstat."""
    q = f"SELECT COALESCE(SUM(pgsize), 0) FROM dbstat WHERE name IN ({', '.join('?' * len(names))})"
    return db.execute(q, names).fetchone()[0]


def test_interleaved_blocks_take_at_most_1_3x_their_bytes_in_pages(tmp_path):
    """The writer's pattern (40 trials side by side, one block each in turn) in the store's layout,
    against the earlier layout fed the same blocks: pages counted by SQLite's dbstat."""
    store = Store(tmp_path / "db.sqlite3")
    trials = make_trials(store, 40)
    pid = store.get_trial(trials[0])["participant_id"]
    for t in trials:
        store.transition_trial(t, TrialStatus.RUNNING)
    blocks = interleaved_blocks(trials, pid, 300, TICK_BLOCK, np.random.default_rng(3))
    for i in range(0, len(blocks), 60):  # a writer batch: ~0.25 s of 40 sessions
        with store.tx() as c:
            assert store.insert_tick_bytes([(t, p, k0, len(r), encode(r)) for t, p, k0, r in blocks[i:i + 60]],
                                           conn=c) == 0
    raw = 40 * 300 * RAW_TICK_BYTES
    used = pages_of(store.conn(), "tick_blocks", "tick_blocks_by_trial")
    assert used <= 1.3 * raw, f"{used / raw:.2f}x the raw tick bytes in pages"

    old = sqlite3.connect(tmp_path / "v1.sqlite3")  # the same blocks, 8 ticks each, in the old table
    old.executescript(V1_BLOCKS_TABLE)
    for t, _, k0, r in interleaved_blocks(trials, pid, 300, 8, np.random.default_rng(3)):
        old.execute("INSERT INTO tick_blocks VALUES (?, ?, ?, ?, ?)", (t, k0, k0 + len(r) - 1, len(r), encode(r)))
    old.commit()
    assert pages_of(old, "tick_blocks") > 2 * raw  # what the measure saw before (issue 12: ~3x)


def test_a_block_is_stored_only_under_its_own_running_trial(tmp_path):
    store = Store(tmp_path / "db.sqlite3")
    a, b = make_trials(store, 2)
    mine = store.get_trial(a)["participant_id"]
    other = store.conn().execute(
        "INSERT INTO participants (study_id, token, role, enrollment_index, condition_order, seed, created_at) "
        "VALUES (?, 'tok2', 'novice', 1, '[]', 0, 0)", (store.get_trial(a)["study_id"],)).lastrowid
    rows = tick_rows(a, range(5), np.random.default_rng(4))
    store.transition_trial(a, TrialStatus.RUNNING)
    assert store.insert_tick_bytes([(a, other, 0, 5, encode(rows))]) == 1  # someone else's trial
    assert store.insert_tick_bytes([(999, mine, 0, 5, encode(rows))]) == 1  # a trial that does not exist
    assert store.insert_tick_bytes([(a, mine, 0, 5, encode(rows))]) == 0
    store.transition_trial(a, TrialStatus.COMPLETED, reason="time")
    assert store.insert_tick_bytes([(a, mine, 5, 5, encode(rows))]) == 1  # an ended trial takes no more
    assert [t["k"] for t in store.get_ticks(a)] == [0, 1, 2, 3, 4] and store.count_ticks(b) == 0
    with pytest.raises(ValueError, match="refused"):
        store.insert_ticks(tick_rows(a, range(5, 10), np.random.default_rng(5)))


def test_a_database_of_the_8_tick_layout_opens_migrated(tmp_path):
    path = tmp_path / "db.sqlite3"
    store = Store(path)
    a, b, c = make_trials(store, 3)
    for t in (a, b):
        store.transition_trial(t, TrialStatus.RUNNING)
    store.transition_trial(a, TrialStatus.COMPLETED, reason="time")  # a finished trial's ticks are kept too
    store.close()
    rng = np.random.default_rng(6)
    ra, rb = tick_rows(a, range(300), rng), tick_rows(b, [0, 1, 2, 3, 7, 8, 9], rng)  # b has a gap
    db = sqlite3.connect(path)
    db.executescript("DROP TRIGGER tick_blocks_own_trial; DROP TABLE tick_blocks; PRAGMA user_version = 0;"
                     + V1_BLOCKS_TABLE)
    for rows in ([ra[i:i + 8] for i in range(0, 300, 8)] + [rb[:4], rb[4:]]):
        db.execute("INSERT INTO tick_blocks VALUES (?, ?, ?, ?, ?)",
                   (rows[0][0], rows[0][1], rows[-1][1], len(rows), encode(rows)))
    db.commit()
    db.close()

    store = Store(path)
    assert store.get_ticks(a) == [expected(r) for r in ra]
    assert store.get_ticks(b) == [expected(r) for r in rb] and store.count_ticks(c) == 0
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA user_version").fetchone()[0] == 2
    assert db.execute("SELECT name FROM sqlite_master WHERE name = 'tick_blocks_v1'").fetchone() is None
    sizes = [n for (n,) in db.execute("SELECT n FROM tick_blocks WHERE trial_id = ? ORDER BY k0", (a,))]
    assert sizes == [TICK_BLOCK] * (300 // TICK_BLOCK)
    assert [tuple(r) for r in db.execute("SELECT k0, n FROM tick_blocks WHERE trial_id = ? ORDER BY k0", (b,))] \
        == [(0, 4), (7, 3)]
    owners = set(db.execute("SELECT DISTINCT participant_id FROM tick_blocks"))
    assert owners == {(store.get_trial(a)["participant_id"],)}
    # the trigger is back: the migrated completed trial takes no more ticks
    assert store.insert_tick_bytes([(a, store.get_trial(a)["participant_id"], 300, 1, encode(ra[:1]))]) == 1

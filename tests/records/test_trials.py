"""Tick blocks in the store (SQLite and PostgreSQL): round trip, pages used against the raw bytes (dbstat), a
block stored only under its own running trial."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from records.status import TrialStatus
from records.store import Store
from records.store import Store
from records.ticks import BLOCK as TICK_BLOCK
from records_helpers import V1_BLOCKS_TABLE, assert_ticks, encode, expected, make_trials, tick_rows

def test_ticks_round_trip_through_blocks(store):
    a, b = make_trials(store, 2)
    rng = np.random.default_rng(0)
    ra, rb = tick_rows(a, range(50), rng), tick_rows(b, range(20), rng)
    # Interleaved batches, as the writer receives blocks from several sessions.
    store.insert_ticks(ra[:8] + rb[:8] + ra[8:30])
    store.insert_ticks(rb[8:] + ra[30:])
    assert_ticks(store.get_ticks(a), [expected(r) for r in ra])
    assert_ticks(store.get_ticks(b), [expected(r) for r in rb])
    assert store.count_ticks(a) == 50 and store.count_ticks(b) == 20
    blocks = store.conn().execute("SELECT trial_id, k0, n FROM tick_blocks ORDER BY trial_id, k0").fetchall()
    assert [tuple(r) for r in blocks] == [(a, 0, 8), (a, 8, 22), (a, 30, 20), (b, 0, 8), (b, 8, 12)]


def test_a_row_of_the_wrong_width_is_refused(store):
    (a,) = make_trials(store, 1)
    with pytest.raises(ValueError, match="32 values"):
        store.insert_ticks([(a, 0, 0.0, 0.0, 1.0)])


def test_a_batched_ticks_table_reads_back_as_its_rows(store):
    """What the clock stores (encode_batch bytes) is what Store.iter_ticks gives back."""
    from core.arbiter import HybridSharedController, Manual
    from core.batch import step_many
    from core.expert import ExpertModel
    from core.plant import PlanarQuadrotor
    from core.trial import TrialRun
    from records.ticks import encode_batch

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
        rows = encode_batch(batch, t, late, stale).tobytes()
        for i, tid in enumerate((a, b)):
            stored[tid].append(rows[i * len(rows) // 2:(i + 1) * len(rows) // 2])
            r = batch.record(i)
            expect[tid].append({"k": k, "t": t[i], "lateness": late[i], "x": r.x.tolist(), "x_next": r.x_next.tolist(),
                                "u_h": r.u_h.tolist(), "u_a": r.u_a.tolist(), "u": r.u.tolist(), "theta": r.theta,
                                "mode": r.mode, "stale": bool(stale[i]), "losses": batch.losses[i].tolist(),
                                "recoverable": float(batch.recoverable[i]), "rtt_ms": np.nan,
                                "input_age_ms": np.nan, "levelled": np.nan})
    pid = store.get_trial(a)["participant_id"]
    assert store.insert_tick_bytes([(tid, pid, 0, 12, b"".join(stored[tid])) for tid in (a, b)]) == 0
    assert_ticks(store.get_ticks(a), expect[a])
    assert_ticks(store.get_ticks(b), expect[b])
    with pytest.raises(ValueError, match="bytes"):
        store.insert_tick_bytes([(a, pid, 12, 2, b"\0" * 8)])


RAW_TICK_BYTES = 8 * 31  # 31 float64 per tick (TICK_COLUMNS without trial_id), as documented


def interleaved_blocks(trials: list[int], pid: int, ticks: int, block: int, rng,
                       first_layout: bool = False) -> list[tuple]:
    """What the writer receives from sessions running side by side: each trial's next block in
    turn, ``(trial_id, participant_id, k0, rows)``."""
    rows = {t: tick_rows(t, range(ticks), rng, first_layout) for t in trials}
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
    for t, _, k0, r in interleaved_blocks(trials, pid, 300, 8, np.random.default_rng(3), first_layout=True):
        old.execute("INSERT INTO tick_blocks VALUES (?, ?, ?, ?, ?)", (t, k0, k0 + len(r) - 1, len(r), encode(r)))
    old.commit()
    raw_first = 40 * 300 * 8 * 24  # that layout's 24 values a tick
    assert pages_of(old, "tick_blocks") > 2 * raw_first  # what the measure saw before (issue 12: ~3x)


def test_a_block_is_stored_only_under_its_own_running_trial(store):
    a, b = make_trials(store, 2)
    mine = store.get_trial(a)["participant_id"]
    other = store.conn().execute(
        "INSERT INTO participants (study_id, token, role, enrollment_index, condition_order, seed, created_at) "
        "VALUES (?, 'tok2', 'novice', 1, '[]', 0, 0) RETURNING id", (store.get_trial(a)["study_id"],)).fetchone()[0]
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

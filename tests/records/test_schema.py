"""Databases of earlier layouts open migrated (records/schema.py): the first release's one row per
tick, the 8-tick WITHOUT ROWID blocks; the trigger is back afterwards."""

from __future__ import annotations

import sqlite3

import numpy as np

from records.status import TrialStatus
from records.store import Store
from records.ticks import BLOCK as TICK_BLOCK
from records.ticks import COLUMNS as TICK_COLUMNS
from records_helpers import OLD_TICKS_TABLE, V1_BLOCKS_TABLE, encode, expected, make_trials, tick_rows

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

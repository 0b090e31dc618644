"""Databases of earlier layouts open migrated (records/schema.py): the first release's one row per
tick, the 8-tick WITHOUT ROWID blocks; the trigger is back afterwards."""

from __future__ import annotations

import sqlite3

import numpy as np

from records.migrations import LATEST
from records.status import TrialStatus
from records.store import Store
from records.ticks import BLOCK as TICK_BLOCK
from records.ticks import COLUMNS, LAYOUT_WIDTHS
from records_helpers import (OLD_TICKS_TABLE, V1_BLOCKS_TABLE, assert_ticks, encode, encode_today, expected,
                             make_trials, tick_rows)

TICK_COLUMNS = COLUMNS[:1 + LAYOUT_WIDTHS[0]]  # the first release's table: the first layout

#: The releases before the migrations table had none (the layouts are made from today's file).
FIRST_RELEASE = "DROP TABLE schema_migrations; DROP TRIGGER IF EXISTS tick_blocks_own_trial; PRAGMA user_version = 0;"


def test_the_first_releases_tick_table_is_migrated(tmp_path):
    path = tmp_path / "db.sqlite3"
    store = Store(path)
    a, b = make_trials(store, 2)
    store.close()
    rng = np.random.default_rng(1)
    old = tick_rows(a, range(300), rng, True) + tick_rows(b, [0, 1, 2, 5, 6], rng, True)  # a gap is kept as a gap
    db = sqlite3.connect(path)
    db.executescript(OLD_TICKS_TABLE + FIRST_RELEASE)
    db.executemany(f"INSERT INTO ticks ({', '.join(TICK_COLUMNS)}) VALUES ({', '.join('?' * len(TICK_COLUMNS))})",
                   old)
    db.commit()
    db.close()
    store = Store(path)
    assert_ticks(store.get_ticks(a), [expected(r) for r in old[:300]])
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
    ra, rb = tick_rows(a, range(300), rng, True), tick_rows(b, [0, 1, 2, 3, 7, 8, 9], rng, True)  # b has a gap
    db = sqlite3.connect(path)
    db.executescript("DROP TRIGGER tick_blocks_own_trial; DROP TABLE tick_blocks; PRAGMA user_version = 0;"
                     + FIRST_RELEASE
                     + V1_BLOCKS_TABLE)
    for rows in ([ra[i:i + 8] for i in range(0, 300, 8)] + [rb[:4], rb[4:]]):
        db.execute("INSERT INTO tick_blocks VALUES (?, ?, ?, ?, ?)",
                   (rows[0][0], rows[0][1], rows[-1][1], len(rows), encode(rows)))
    db.commit()
    db.close()

    store = Store(path)
    assert_ticks(store.get_ticks(a), [expected(r) for r in ra])
    assert_ticks(store.get_ticks(b), [expected(r) for r in rb])
    assert store.count_ticks(c) == 0
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA user_version").fetchone()[0] == LATEST
    assert db.execute("SELECT name FROM sqlite_master WHERE name = 'tick_blocks_v1'").fetchone() is None
    sizes = [n for (n,) in db.execute("SELECT n FROM tick_blocks WHERE trial_id = ? ORDER BY k0", (a,))]
    assert sizes == [TICK_BLOCK] * (300 // TICK_BLOCK)
    assert [tuple(r) for r in db.execute("SELECT k0, n FROM tick_blocks WHERE trial_id = ? ORDER BY k0", (b,))] \
        == [(0, 4), (7, 3)]
    owners = set(db.execute("SELECT DISTINCT participant_id FROM tick_blocks"))
    assert owners == {(store.get_trial(a)["participant_id"],)}
    # the trigger is back: the migrated completed trial takes no more ticks
    assert store.insert_tick_bytes([(a, store.get_trial(a)["participant_id"], 300, 1, encode_today(ra[:1]))]) == 1


def test_a_version_2_database_gains_the_online_study_columns_and_tables(tmp_path):
    """Step 3: a database of schema version 2 (no public link, panel, consent or answers)
    opens with the columns added and the new tables, its rows kept."""
    path = tmp_path / "v2.sqlite3"
    db = sqlite3.connect(path)
    db.executescript("""
        CREATE TABLE studies (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE, protocol TEXT NOT NULL,
            expert TEXT, seed INTEGER NOT NULL, is_default INTEGER NOT NULL DEFAULT 0, created_at REAL NOT NULL);
        CREATE TABLE participants (id INTEGER PRIMARY KEY, study_id INTEGER NOT NULL REFERENCES studies(id),
            token TEXT NOT NULL UNIQUE, role TEXT NOT NULL, enrollment_index INTEGER NOT NULL,
            condition_order TEXT NOT NULL, seed INTEGER NOT NULL, created_at REAL NOT NULL,
            withdrawn_at REAL, withdrawn_reason TEXT, UNIQUE (study_id, role, enrollment_index));
        INSERT INTO studies VALUES (1, 's', '{}', NULL, 1, 0, 0.0);
        INSERT INTO participants VALUES (1, 1, 'tok', 'novice', 0, '["manual"]', 1, 0.0, NULL, NULL);
        PRAGMA user_version = 2;""")
    db.close()
    store = Store(path)
    p = store.get_participant(1)
    assert p["token"] == "tok" and p["external_id"] is None and p["consented_at"] is None
    assert store.get_study(1)["link_open"] == 0 and store.get_study(1)["slug"] is None
    assert store.list_answers(1) == [] and store.count_declines(1) == 0 and store.list_audit() == []
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA user_version").fetchone()[0] == LATEST
    indexes = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
    assert {"studies_by_slug", "participants_by_external", "answers_by_participant"} <= indexes
    db.close()
    store.close()

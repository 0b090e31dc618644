"""Schema versions (records/migrations.py) on both databases: applied once, recorded, a later
migration appended to the list runs on an existing store; N processes opening one PostgreSQL
store at once apply each migration once."""

from __future__ import annotations

import sqlite3
import threading

import psycopg
import pytest

from records import migrations, protocol_spellings, ticks
from records.migrations import LATEST, MIGRATIONS, Migration
from records.backends import open_store

LATER = Migration(LATEST + 1, "a later column", ddl="ALTER TABLE participants ADD COLUMN later_at {real};\n"
                                                   "CREATE INDEX later_by_time ON participants (later_at);")


def versions(store) -> list[int]:
    return [r[0] for r in store.conn().execute("SELECT version FROM schema_migrations ORDER BY version").fetchall()]


def test_a_new_store_has_every_version_and_a_second_open_applies_none(store_url):
    store = open_store(store_url)
    assert versions(store) == [m.version for m in MIGRATIONS]
    store.close()
    again = open_store(store_url)
    assert migrations.apply(again) == [] and versions(again) == [m.version for m in MIGRATIONS]
    again.close()


def test_a_migration_appended_later_runs_once_on_an_existing_store(store):
    sid = store.create_study("s", {}, seed=1)["id"]
    pid = store.add_participant(sid, "tok", "novice", 0, ["manual"], 0)
    assert migrations.apply(store, MIGRATIONS + (LATER,)) == [LATER.version]
    assert migrations.apply(store, MIGRATIONS + (LATER,)) == []
    store.conn().execute("UPDATE participants SET later_at = ? WHERE id = ?", (1.5, pid))
    assert store.get_participant(pid)["later_at"] == 1.5 and versions(store)[-1] == LATER.version


def test_a_failed_migration_leaves_nothing_half_applied(store):
    broken = Migration(LATEST + 1, "broken", ddl="ALTER TABLE participants ADD COLUMN half_at {real};\n"
                                                 "ALTER TABLE no_such_table ADD COLUMN x {int};")
    with pytest.raises((sqlite3.OperationalError, psycopg.errors.UndefinedTable), match="no_such_table|no such table"):
        migrations.apply(store, MIGRATIONS + (broken,))
    assert "half_at" not in store.get_participant(store.add_participant(
        store.create_study("s", {}, seed=1)["id"], "tok", "novice", 0, ["manual"], 0))
    assert versions(store)[-1] == LATEST


def test_concurrent_opens_of_one_postgresql_store_migrate_once(pg_url):
    stores, errors = [], []

    def open_one():
        try:
            stores.append(open_store(pg_url))
        except Exception as exc:  # pragma: no cover - the failure is the assertion below
            errors.append(exc)

    threads = [threading.Thread(target=open_one) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(stores) == 6
    assert versions(stores[0]) == [m.version for m in MIGRATIONS]
    for s in stores:
        s.close()


def test_a_re_stored_block_replaces_the_first_on_both(store):
    import numpy as np

    from records.status import TrialStatus

    sid = store.create_study("s", {}, seed=1)["id"]
    pid = store.add_participant(sid, "tok", "novice", 0, ["manual"], 0)
    tid = store.create_trial(pid, 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)["id"]
    store.transition_trial(tid, TrialStatus.RUNNING)
    rows = np.zeros((5, ticks.WIDTH))
    rows[:, 0] = range(5)
    store.insert_tick_bytes([(tid, pid, 0, 5, rows.tobytes())])
    rows[:, 1] = 7.0
    assert store.insert_tick_bytes([(tid, pid, 0, 5, rows.tobytes())]) == 0
    assert store.count_ticks(tid) == 5 and {t["t"] for t in store.get_ticks(tid)} == {7.0}


#: A protocol as releases before issue 25 stored it (their own spellings), and the same study
#: written today.
OLD_PROTOCOL = {"conditions": ["manual", "mda", "hybrid"], "trials_per_block": 2, "T": 60, "order": "random-blocks",
                "mda_rule": "per-axis", "hybrid_preset": "paper", "countdown": 0.5}
TODAY = {"conditions": ["manual", "mda", "hybrid"], "trials_per_condition": 2, "trial_steps": 60,
         "ordering": "blocked-random", "countdown": 0.5,
         "condition_params": {"mda": {"rule": "per-axis"}, "hybrid": {"preset": "paper"}}}


def test_stored_protocols_in_earlier_spellings_are_rewritten_once(store):
    """Version 9 on both databases: the old keys become today's (what the earlier parser made of
    them), a protocol in today's spelling is left byte for byte, and the study then loads."""
    from studies.protocol import coerce

    old = store.create_study("old", OLD_PROTOCOL, seed=1)["id"]
    new = store.create_study("new", TODAY, seed=1)["id"]
    c = store.conn()
    before_new = c.execute("SELECT protocol FROM studies WHERE id = ?", (new,)).fetchone()[0]
    with store.tx() as tx:  # the store as an earlier release left it: version 9 not yet applied
        tx.execute("DELETE FROM schema_migrations WHERE version = 9")
    assert migrations.apply(store) == [9]
    assert store.get_study(old)["protocol"] == TODAY
    assert c.execute("SELECT protocol FROM studies WHERE id = ?", (new,)).fetchone()[0] == before_new
    loaded = coerce(store.get_study(old)["protocol"])
    assert (loaded.trials_per_condition, loaded.trial_steps, loaded.ordering) == (2, 60, "blocked-random")
    assert dict(loaded.conditions[1].params)["rule"] == "per-axis"
    assert migrations.apply(store) == []


def test_respelling_keeps_todays_value_and_drops_a_parameter_of_a_condition_not_run():
    both = protocol_spellings.respell({"T": 10, "trial_steps": 20, "conditions": ["manual"], "mda_rule": "paper"})
    assert both == {"trial_steps": 20, "conditions": ["manual"]}

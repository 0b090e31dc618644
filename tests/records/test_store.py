"""The store's study and participant queries: what enrollment builds on (the balancing rule itself
is studies/ordering.py's), ids out of SQLite's range, the data folder's file."""

from __future__ import annotations

from pathlib import Path

import pytest

from records.rows import MAX_ID, NotFound
from records.status import TrialStatus
from records.store import DB_NAME, db_path
from records.trials import CONNECT_EVENT


def test_participants_and_what_the_balancing_looks_at(store):
    sid = store.create_study("s", {}, seed=1)["id"]
    assert store.count_participants(sid, "novice") == 0
    ids = [store.add_participant(sid, f"t{i}", "novice", i, ["manual", "mda"], 10 + i) for i in range(4)]
    store.add_participant(sid, "pilot", "pilot", 0, ["mda", "manual"], 3)
    assert store.count_participants(sid, "novice") == 4 and store.count_participants(sid, "pilot") == 1
    store.create_trial(ids[1], 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)  # started: a trial row
    store.insert_events([(ids[2], None, 0.0, CONNECT_EVENT, None)])  # started: it connected
    store.insert_events([(ids[3], None, 0.0, "meta", "{}")])  # not a connect
    store.withdraw_participant(ids[3], "left")
    starts = store.participant_starts(sid)
    assert [p["started"] for p in starts] == [False, True, True, False, False]
    assert [p["role"] for p in starts] == ["novice"] * 4 + ["pilot"]
    assert starts[0]["condition_order"] == ["manual", "mda"] and starts[3]["withdrawn_at"] is not None
    assert store.get_participant(ids[0])["seed"] == 10 and store.participant_by_token("t0")["id"] == ids[0]
    assert store.first_unstarted_participant(sid)["id"] == ids[0]


def test_the_latest_study_with_completed_trials(store):
    assert store.latest_study_with(TrialStatus.COMPLETED) is None
    first, second = (store.create_study(n, {}, seed=1)["id"] for n in ("a", "b"))
    pid = store.add_participant(first, "tok", "novice", 0, ["manual"], 0)
    tid = store.create_trial(pid, 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)["id"]
    store.transition_trial(tid, TrialStatus.RUNNING)
    assert store.latest_study_with(TrialStatus.COMPLETED) is None and store.latest_study_with(TrialStatus.RUNNING) == first
    store.transition_trial(tid, TrialStatus.COMPLETED, reason="time")
    assert store.latest_study_with(TrialStatus.COMPLETED) == first != second


def test_ids_outside_sqlites_range_name_nothing(store):
    for get in (store.get_study, store.get_participant, store.get_trial):
        with pytest.raises(NotFound):
            get(MAX_ID + 1)
        with pytest.raises(NotFound):
            get(1)


def test_the_data_folder_holds_one_database_file(tmp_path):
    assert db_path(tmp_path) == tmp_path / DB_NAME and db_path(str(tmp_path)) == Path(tmp_path) / "hsc.sqlite3"


def test_each_worker_sees_the_others_live_sessions(store):
    """records/live.py: a worker's published views replace its earlier ones; another worker sees
    them while fresh, and never its own."""
    store.publish_live("a", [{"participant_id": 1, "k": 5}, {"participant_id": 2, "k": 7}], now=100.0)
    store.publish_live("b", [{"participant_id": 3, "k": 1}], now=100.0)
    assert store.live_elsewhere("b", now=101.0) == [{"participant_id": 1, "k": 5, "worker": "a"},
                                                    {"participant_id": 2, "k": 7, "worker": "a"}]
    store.publish_live("a", [{"participant_id": 2, "k": 9}], now=101.0)
    assert store.live_elsewhere("b", now=101.5) == [{"participant_id": 2, "k": 9, "worker": "a"}]
    assert store.live_elsewhere("a", now=101.5) == [{"participant_id": 3, "k": 1, "worker": "b"}]
    assert store.live_elsewhere("b", now=110.0) == []  # a's worker stopped publishing: stale
    store.publish_live("b", [{"participant_id": 2, "k": 0}], now=200.0)  # the participant moved to b
    assert store.live_elsewhere("a", now=200.5) == [{"participant_id": 2, "k": 0, "worker": "b"}]

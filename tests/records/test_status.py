"""A trial's stored state machine: the table, and the store's guarded transitions that follow it."""

from __future__ import annotations

import time

import pytest

from records.status import TRIAL_TRANSITIONS, IllegalTransition, TrialStatus, sources_of
from records_helpers import make_trials


def test_sources_are_the_table_read_backwards():
    for target in TrialStatus:
        assert set(sources_of(target)) == {s.value for s, ok in TRIAL_TRANSITIONS.items() if target in ok}
    assert sources_of(TrialStatus.COMPLETED) == ("running",)
    assert TRIAL_TRANSITIONS[TrialStatus.COMPLETED] == TRIAL_TRANSITIONS[TrialStatus.ABORTED] == frozenset()


def test_the_store_moves_a_trial_only_along_the_table(store):
    (a,) = make_trials(store, 1)
    with pytest.raises(IllegalTransition, match="cannot become completed: status created"):
        store.transition_trial(a, TrialStatus.COMPLETED, reason="time")
    store.transition_trial(a, TrialStatus.RUNNING)
    store.transition_trial(a, TrialStatus.INTERRUPTED, reason="disconnected")
    assert store.get_trial(a)["status"] == "interrupted" and store.get_trial(a)["end_reason"] == "disconnected"
    with pytest.raises(IllegalTransition, match="no such trial"):
        store.transition_trial(a + 1, TrialStatus.RUNNING)


def test_recover_marks_running_trials_interrupted(store):
    a, b = make_trials(store, 2)
    store.transition_trial(a, TrialStatus.RUNNING)
    assert store.recover() == [a]
    assert [store.get_trial(t)["status"] for t in (a, b)] == ["interrupted", "created"]


def test_recover_leaves_the_trials_of_live_sessions_alone(store):
    """A running trial whose participant's lease is held (a live session, here or in another
    process) is not interrupted; the others are, and their leases are free again afterwards."""
    sid = store.create_study("s", {}, seed=1)["id"]
    live, gone = (store.add_participant(sid, f"t{i}", "novice", i, ["manual"], 0) for i in range(2))
    a, b = (store.create_trial(p, 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)["id"] for p in (live, gone))
    for t in (a, b):
        store.transition_trial(t, TrialStatus.RUNNING)
    assert store.leases.take(live) and not store.leases.take(live)
    assert store.recover() == [b]
    assert [store.get_trial(t)["status"] for t in (a, b)] == ["running", "interrupted"]
    assert store.leases.take(gone) and store.leases.held() == {live, gone}
    assert store.recover(participant_id=live, reason="resumed") == [a]


def test_a_lease_is_one_processs_until_it_dies(pg_url):
    """PostgreSQL: another process (another store) cannot take a held lease; it can once the
    holder's connection is gone (as when its process is killed), and the orphan trial is its to recover."""
    from records.backends import open_store

    one, two = open_store(pg_url), open_store(pg_url)
    sid = one.create_study("s", {}, seed=1)["id"]
    pid = one.add_participant(sid, "tok", "novice", 0, ["manual"], 0)
    tid = one.create_trial(pid, 0, 0, "manual", [0.0] * 6, 1, 300, 0.033)["id"]
    one.transition_trial(tid, TrialStatus.RUNNING)
    assert one.leases.take(pid)
    assert not two.leases.take(pid) and two.recover() == []
    one.leases._conn.raw.close()  # the process holding it is gone: so is its connection
    deadline = time.monotonic() + 10  # the server frees the lock once it has seen the connection go
    while not (taken := two.leases.take(pid)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert taken
    two.leases.release(pid)
    assert two.recover() == [tid] and two.get_trial(tid)["status"] == "interrupted"
    one.close()
    two.close()


def test_roles_and_participant_statuses_are_stored_and_shown_as_their_strings(store):
    """The enums name the strings the store, the API and the exports already use: a member's value
    is what is written (a plain string read back on either backend), never its name."""
    from records.status import ParticipantStatus, Role

    assert [r.value for r in Role] == ["novice", "expert", "pilot"]
    assert tuple(s.value for s in ParticipantStatus) == ("enrolled", "consented", "in progress", "completed", "withdrawn", "abandoned",
                                    "declined", "screened_out")
    assert ParticipantStatus.IN_PROGRESS == "in progress" and f"{ParticipantStatus.IN_PROGRESS}" == "in progress"
    sid = store.create_study("s", {}, seed=1)["id"]
    pid = store.add_participant(sid, "tok-pilot", Role.PILOT, 0, ["manual"], 0)
    role = store.get_participant(pid)["role"]
    assert type(role) is str and role == "pilot"

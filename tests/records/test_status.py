"""A trial's stored state machine: the table, and the store's guarded transitions that follow it."""

from __future__ import annotations

import pytest

from records.status import TRIAL_TRANSITIONS, IllegalTransition, TrialStatus, sources_of
from records.store import Store
from records_helpers import make_trials


def test_sources_are_the_table_read_backwards():
    for target in TrialStatus:
        assert set(sources_of(target)) == {s.value for s, ok in TRIAL_TRANSITIONS.items() if target in ok}
    assert sources_of(TrialStatus.COMPLETED) == ("running",)
    assert TRIAL_TRANSITIONS[TrialStatus.COMPLETED] == TRIAL_TRANSITIONS[TrialStatus.ABORTED] == frozenset()


def test_the_store_moves_a_trial_only_along_the_table(tmp_path):
    store = Store(tmp_path / "db.sqlite3")
    (a,) = make_trials(store, 1)
    with pytest.raises(IllegalTransition, match="cannot become completed: status created"):
        store.transition_trial(a, TrialStatus.COMPLETED, reason="time")
    store.transition_trial(a, TrialStatus.RUNNING)
    store.transition_trial(a, TrialStatus.INTERRUPTED, reason="disconnected")
    assert store.get_trial(a)["status"] == "interrupted" and store.get_trial(a)["end_reason"] == "disconnected"
    with pytest.raises(IllegalTransition, match="no such trial"):
        store.transition_trial(a + 1, TrialStatus.RUNNING)


def test_recover_marks_running_trials_interrupted(tmp_path):
    store = Store(tmp_path / "db.sqlite3")
    a, b = make_trials(store, 2)
    store.transition_trial(a, TrialStatus.RUNNING)
    assert store.recover() == [a]
    assert [store.get_trial(t)["status"] for t in (a, b)] == ["interrupted", "created"]

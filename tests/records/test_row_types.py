"""The row types (records/row_types.py) name exactly the columns a stored row has, on both
databases: a column added to the schema without its type (or a type key with no column) fails."""

from __future__ import annotations

from typing import get_type_hints

from records.row_types import ParticipantRow, StudyRow, TrialRow


def test_each_row_type_has_the_columns_of_its_table(store):
    study = store.create_study("typed", {"conditions": ["manual"]}, seed=1)
    pid = store.add_participant(study["id"], "tok-typed", "novice", 0, ["manual"], 0)
    trial = store.create_trial(pid, 0, 0, "manual", [0.0] * 6, 3, 30, 1 / 30)
    for row, kind in ((store.get_study(study["id"]), StudyRow), (store.get_participant(pid), ParticipantRow),
                      (store.get_trial(trial["id"]), TrialRow)):
        assert set(row) == set(get_type_hints(kind)), (kind.__name__, set(row) ^ set(get_type_hints(kind)))
    # the decoded JSON columns are what the types say
    p, t = store.get_participant(pid), store.get_trial(trial["id"])
    assert p["condition_order"] == ["manual"] and t["x0"] == [0.0] * 6 and isinstance(study["protocol"], dict)

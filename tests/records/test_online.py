"""records/online.py: the public link, panel participants, declines, answers, deletion with audit."""

from __future__ import annotations

import pytest

from records.rows import NotFound
from records.status import TrialStatus
from records.store import Store

ANSWER = (1, "tlx", 0, "manual", "mental", 40.0, None)


def populated(tmp_path) -> tuple[Store, int, int, int]:
    store = Store(tmp_path / "db.sqlite3")
    sid = store.create_study("s", {"conditions": ["manual"]}, seed=1)["id"]
    other = store.create_study("t", {"conditions": ["manual"]}, seed=2)["id"]
    pids = [store.add_participant(study, f"tok{study}{i}", "novice", i, ["manual"], 1)
            for study in (sid, other) for i in range(2)]
    for pid in pids:
        t = store.create_trial(pid, 0, 0, "manual", [0.0] * 6, 1, 10, 0.03)
        store.transition_trial(t["id"], TrialStatus.RUNNING)
        store.insert_events([(pid, t["id"], 1.0, "connect", None)])
        store.save_answers([(pid, store.get_participant(pid)["study_id"], *ANSWER[1:])])
        store.save_screening(pid, 1, [], {"fps": 60.0})  # a device check passed (issue 24)
    store.add_expert_model(sid, {"K": [[0.0]]})
    store.add_decline(sid, "d" * 64)
    return store, sid, other, pids


def counts(store: Store) -> dict[str, int]:
    c = store.conn()
    return {t: c.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
            for t in ("studies", "participants", "trials", "events", "answers", "declines", "expert_models", "audit",
                      "screenings")}


def test_delete_a_participant_and_a_study_leave_only_audit_rows(tmp_path):
    store, sid, other, pids = populated(tmp_path)
    store.set_panel(pids[0], "abc", {"PROLIFIC_PID": "abc"}, 5.0, "e" * 64)
    assert store.participant_by_external(sid, "abc")["id"] == pids[0]
    audit = store.delete_participant(pids[0], "asked to")
    assert audit["action"] == "delete_participant" and audit["participant_id"] == pids[0]
    assert audit["detail"] == {"tick_blocks": 0, "events": 1, "answers": 1, "screenings": 1, "trials": 1,
                               "participants": 1, "reason": "asked to"}
    assert "abc" not in str(audit) and "tok" not in str(audit)
    assert store.participant_by_external(sid, "abc") is None
    with pytest.raises(NotFound):
        store.delete_participant(pids[0])
    before = counts(store)
    audit = store.delete_study(sid)
    after = counts(store)
    assert audit["detail"]["participants"] == 1 and audit["detail"]["declines"] == 1
    assert {k: before[k] - after[k] for k in before} == {"studies": 1, "participants": 1, "trials": 1, "events": 1,
                                                         "answers": 1, "declines": 1, "expert_models": 1, "audit": -1,
                                                         "screenings": 1}
    assert [p["id"] for p in store.list_participants(other)] == pids[2:]  # the other study untouched
    assert [a["action"] for a in store.list_audit()] == ["delete_participant", "delete_study"]


def test_the_link_the_answers_and_the_first_completion(tmp_path):
    store, sid, _, pids = populated(tmp_path)
    s = store.set_link(sid, "slug1", True)
    assert (s["slug"], s["link_open"]) == ("slug1", 1)
    assert store.set_link(sid, "other", False)["slug"] == "slug1"  # the slug is kept
    assert store.study_by_slug("slug1")["id"] == sid and store.study_by_slug("nope") is None
    assert store.save_answers([(pids[0], sid, *ANSWER[1:])]) == 0  # the same item again: kept as first stored
    assert store.answered(pids[0]) == {("tlx", 0)}
    store.mark_completion_shown(pids[0])
    first = store.get_participant(pids[0])["completion_shown_at"]
    store.mark_completion_shown(pids[0])
    assert store.get_participant(pids[0])["completion_shown_at"] == first is not None
    assert store.count_declines(sid) == 1

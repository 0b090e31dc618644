"""records.screening on both databases: migration 6 on an older store, the device check's
attempts, screening out (nothing kept but the check), the page's latency summary of a trial."""

from __future__ import annotations

from records import migrations
from records.migrations import MIGRATIONS
from records.status import TrialStatus


def columns(store, table: str) -> set[str]:
    return {d[0] for d in store.conn().execute(f"SELECT * FROM {table} LIMIT 0").description}


LATENCY = next(m.version for m in MIGRATIONS if m.name.startswith("latency"))


def test_the_latency_version_adds_the_checks_and_the_latency_columns_to_a_store_before_it(store):
    c = store.conn()
    c.execute("DROP TABLE screenings")
    for table, col in (("participants", "screened_out_at"), ("participants", "screened_out_reason"),
                       ("trials", "latency")):
        c.execute(f"ALTER TABLE {table} DROP COLUMN {col}")
    c.execute("DELETE FROM schema_migrations WHERE version = ?", (LATENCY,))
    assert "latency" not in columns(store, "trials")  # the premise: a store before that version
    assert migrations.apply(store, MIGRATIONS) == [LATENCY]
    assert {"screened_out_at", "screened_out_reason"} <= columns(store, "participants")
    assert "latency" in columns(store, "trials") and "figures" in columns(store, "screenings")
    assert migrations.apply(store, MIGRATIONS) == []


def test_attempts_screening_out_and_a_trials_latency_summary(store):
    sid = store.create_study("s", {}, seed=1)["id"]
    pid = store.add_participant(sid, "tok", "novice", 0, ["manual"], 0)
    other = store.add_participant(sid, "tok2", "novice", 1, ["manual"], 0)
    store.insert_events([(pid, None, 1.0, "connect", '{"client":"10.0.0.7","user_agent":"X"}'),
                         (other, None, 1.0, "connect", None)])
    fig = {"input": "keyboard", "rtt_ms_p95": 240.0, "fps": 60.0}
    why = [{"code": "rtt_high", "measured": 240.0, "limit": 150.0, "message": "..."}]
    store.save_screening(pid, 1, why, fig)
    store.screen_out(pid, 2, why, fig)
    p = store.get_participant(pid)
    assert p["screened_out_at"] is not None and p["screened_out_reason"] == "rtt_high"
    assert [(s["attempt"], s["passed"], s["reasons"][0]["code"], s["figures"]) for s in store.screenings(pid)] == [
        (1, 0, "rtt_high", fig), (2, 0, "rtt_high", fig)]
    assert store.list_events(pid) == [] and len(store.list_events(other)) == 1, "only theirs are erased"
    assert [s["participant_id"] for s in store.list_screenings(sid)] == [pid, pid]
    starts = {r["role"]: r for r in store.participant_starts(sid)}
    assert "screened_out_at" in starts["novice"]

    t = store.create_trial(other, 0, 0, "manual", [0.0] * 6, 1, 10, 0.033)
    summary = {"rtt_ms_median": 12.0, "rtt_ms_p95": 20.0}
    assert not store.set_trial_latency(t["id"], other, summary), "a trial that has not run"
    store.transition_trial(t["id"], TrialStatus.RUNNING)
    assert not store.set_trial_latency(t["id"], pid, summary), "another participant's"
    assert store.set_trial_latency(t["id"], other, summary), "its last tick ran: before its end is committed"
    store.transition_trial(t["id"], TrialStatus.COMPLETED, reason="time", metrics={"steps": 10})
    assert not store.set_trial_latency(t["id"], other, {"rtt_ms_median": 99.0}), "the first one is kept"
    row = store.get_trial(t["id"])
    assert row["latency"] == summary and row["metrics"] == {"steps": 10}
    store.delete_participant(pid)
    assert store.list_screenings(sid) == []

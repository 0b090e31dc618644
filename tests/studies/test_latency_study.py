"""Issue 24 in the studies: the [requirements] table and its judge, latency in the analysis
(per condition, above the limits during the study, --exclude-latency), and hsc simulate --rtt-ms."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from records.store import Store
from studies import latency
from studies import protocol as P
from studies.requirements import Requirements
from studies.results import LATENCY_COLUMNS, TRIAL_COLUMNS, analyze_study, trial_table
from studies.rtt_sweep import condition_rows, parse_rtts
from studies.simulate import simulate_study

GOOD = {"input": "gamepad", "gamepad": {"id": "Pad", "mapping": "standard"}, "drift": 0.02, "rtt_ms_median": 40.0,
        "rtt_ms_p95": 60.0, "pings": 29, "fps": 60.0, "width": 1280, "height": 720}


def test_requirements_are_a_checked_protocol_table_with_defaults():
    p = P.load().with_overrides({"requirements": {"input": "gamepad"}, "screened_out": {"code": "S1"}})
    assert p.requirements == Requirements(input="gamepad", max_rtt_ms=150.0, min_fps=50.0)
    assert P.Protocol.from_dict(p.to_dict()) == p and P.load().requirements is None
    assert P.load("online").requirements.max_rtt_ms == 100.0  # the shipped online study screens
    for bad, named in (({"max_rtt": 100}, "unknown key(s) ['max_rtt']"), ({"input": "mouse"}, "input must be one of"),
                       ({"min_fps": -1}, "min_fps must be a number in [0, 240]"),
                       ({"retries": 1.5}, "retries must be an integer")):
        with pytest.raises(P.ProtocolError, match=re.escape(named)):
            P.load().with_overrides({"requirements": bad})
    with pytest.raises(P.ProtocolError, match="needs a \\[requirements\\] table"):
        P.load().with_overrides({"screened_out": {"code": "S1"}})
    with pytest.raises(P.ProtocolError, match="redirect names \\['PID'\\]"):
        P.load().with_overrides({"requirements": {}, "screened_out": {"redirect": "https://x/?p={PID}"}})


@pytest.mark.parametrize("change, codes", [
    ({}, []),
    ({"input": "keyboard", "gamepad": None, "drift": None}, ["no_gamepad"]),
    ({"rtt_ms_p95": 151.0}, ["rtt_high"]), ({"rtt_ms_p95": 150.0}, []),  # the limit itself passes
    ({"rtt_ms_p95": None, "pings": 0}, ["rtt_high"]),  # not measured: cannot show that it meets it
    ({"fps": 49.9}, ["fps_low"]), ({"width": 799}, ["window_small"]), ({"height": 599}, ["window_small"]),
    ({"drift": 0.16}, ["stick_drift"]), ({"fps": 10.0, "rtt_ms_p95": 500.0}, ["rtt_high", "fps_low"]),
])
def test_the_judge_names_every_limit_a_setup_fails(change, codes):
    reasons = Requirements(input="gamepad").judge({**GOOD, **change})
    assert [r.code for r in reasons] == codes
    for r in reasons:
        assert r.message and r.limit is not None
    assert [r.code for r in Requirements(input="any").judge({**GOOD, "input": "keyboard", "drift": None})] == []


def table(rows) -> pd.DataFrame:
    base = {c: None for c in TRIAL_COLUMNS}
    return pd.DataFrame([{**base, "status": "completed", "practice": False, "role": "novice", "withdrawn": False,
                          **r} for r in rows], columns=list(TRIAL_COLUMNS))


def test_above_the_limits_means_most_of_the_study_not_one_bad_trial():
    rows = []
    for pid, p95s in ((1, [80, 90, 400]), (2, [200, 210, 90]), (3, [60, 70, 80])):
        for i, (cond, p95) in enumerate(zip(["manual", "mda", "hybrid"], p95s)):
            rows.append({"participant_id": pid, "condition": cond, "rtt_ms_median": p95 / 2, "rtt_ms_p95": p95,
                         "fps_median": 30.0 if pid == 3 else 60.0, "frames_dropped": i, "display_ms_median": p95})
    t = table(rows + [{"participant_id": 4, "condition": "manual"}])  # a bot: no summary
    res = latency.analyze(t, Requirements(max_rtt_ms=150, min_fps=50))
    assert [(a["participant_id"], a["why"]) for a in res["above_limits"]] == [
        (2, ["round trip 200 ms > 150 ms"]), (3, ["frame rate 30 < 50"])]
    assert (res["participants"], res["measured"], res["limits"]["source"]) == (4, 3, "protocol")
    manual = res["conditions"]["manual"]
    assert manual["trials"] == 3 and manual["rtt_ms_p95"] == np.median([80, 200, 60])
    assert manual["frames_dropped"] == 0 and res["conditions"]["hybrid"]["frames_dropped"] == 6
    kept = latency.exclude(t, res)
    assert sorted(kept["participant_id"].unique()) == [1, 4]
    text = latency.sentence({**res, "excluded": 2})
    assert "2 of 4 participants" in text and "excluded" in text and "P2 (round trip 200 ms > 150 ms)" in text
    assert "--exclude-latency" in latency.sentence(res) and "default limits" in latency.sentence(
        latency.analyze(t, None))


@pytest.mark.slow
def test_hsc_analyze_exclude_latency_drops_the_slow_participants_with_a_sentence(tmp_path):
    store = Store(tmp_path / "d" / "hsc.sqlite3")
    proto = P.load().with_overrides({"trials_per_condition": 2, "practice_trials": 0,
                                     "requirements": {"max_rtt_ms": 120}})
    res = simulate_study(store, proto, participants=4, seed=3)
    sid = res.study["id"]
    rows = trial_table(store, sid)
    slow = sorted(rows["participant_id"].unique())[:1]
    for _, r in rows.iterrows():  # the page's summaries: one participant on a 300 ms path throughout
        p95 = 300.0 if r.participant_id in slow else 40.0
        assert store.set_trial_latency(int(r.trial_id), int(r.participant_id),
                                       {"rtt_ms_median": p95 - 10, "rtt_ms_p95": p95, "fps_median": 60.0,
                                        "display_ms_median": p95 + 20, "display_ms_p95": p95 + 40,
                                        "frames_dropped": 0, "samples": 300})
    store.close()
    run = lambda *a: subprocess.run([sys.executable, "-m", "server.cli", "analyze", "--data", str(tmp_path / "d"),  # noqa: E731
                                     *a], capture_output=True, text=True, timeout=120)
    kept, dropped = run(), run("--exclude-latency")
    assert kept.returncode == 0 and dropped.returncode == 0, dropped.stderr
    assert "4 participants" in kept.stdout and "3 participants" in dropped.stdout
    assert f"1 of 4 participants were above the protocol's limits" in dropped.stdout
    assert f"P{slow[0]} (round trip 300 ms > 120 ms)" in dropped.stdout and "are excluded" in dropped.stdout
    assert "They are included" in kept.stdout and "latency per condition" in kept.stdout
    store = Store(tmp_path / "d" / "hsc.sqlite3")
    assert analyze_study(store, sid, exclude_latency=True)["study"]["participants"] == 3
    assert set(LATENCY_COLUMNS) <= set(trial_table(store, sid).dropna(axis=1, how="all").columns)


@pytest.mark.slow
def test_simulate_rtt_ms_prints_the_table_and_delay_hurts_manual_control(tmp_path):
    res = subprocess.run([sys.executable, "-m", "server.cli", "simulate", "--data", str(tmp_path / "d"),
                          "--participants", "4", "--trials", "3", "--seed", "5", "--skills", "0.5", "1.0",
                          "--rtt-ms", "0,200", "--quiet"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    lines = [line.split() for line in res.stdout.splitlines()[1:] if line.strip()[:1].isdigit()]
    got = {(float(c[0]), c[1]): c for c in lines}
    assert set(got) == {(r, c) for r in (0.0, 200.0) for c in ("manual", "mda", "hybrid")}
    # The table against the stored trials (an independent read of the same studies).
    store = Store(tmp_path / "d" / "hsc.sqlite3")
    studies = {s["name"]: s["id"] for s in store.list_studies()}
    for rtt in (0, 200):
        t = trial_table(store, studies[f"simulated-paper-seed5-rtt{rtt}ms"])
        t = t[~t["practice"].astype(bool)]
        for cond, g in t.groupby("condition"):
            row = got[(float(rtt), cond)]
            assert float(row[3]) == pytest.approx(g["j_ratio"].astype(float).mean(), abs=5e-4)
            assert row[5] == f"{int(g['crashed'].astype(bool).sum())}/{len(g)}"
        ticks = store.get_ticks(int(t["trial_id"].iloc[0]))
        assert {k["rtt_ms"] for k in ticks} == {float(rtt)}  # the simulated path, stored with the ticks
    # Premise of the table: a 200 ms round trip on top of the reaction delay makes manual control worse.
    assert float(got[(200.0, "manual")][3]) > float(got[(0.0, "manual")][3])
    assert float(got[(200.0, "hybrid")][6]) == 0.0


def test_rtt_list_errors_say_what_is_expected():
    assert parse_rtts("0, 100,200") == [0.0, 100.0, 200.0]
    for bad in ("", "a,b", "0,0", "-5", "2000", ",".join(map(str, range(11)))):
        with pytest.raises(ValueError, match="--rtt-ms takes"):
            parse_rtts(bad)
    assert condition_rows(table([{"participant_id": 1, "condition": "manual", "j_ratio": 2.0, "theta_avg": 1.0,
                                  "crashed": True}]), 50)[0]["hybrid_advantage"] is None

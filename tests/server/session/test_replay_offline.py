"""A stored live trial replayed offline gives the same J_ratio and theta_avg (issue 25, acceptance 4).

A bot plays a hybrid and an MDA trial over the real WebSocket protocol (uvicorn on loopback).
The stored trials (x0 and T from the trial rows, the ticks decoded by records.ticks, the metrics
row) are then replayed by the offline simulation's path: the arbiters of studies.plan, the trials
stepped together by core.batch.step_many with each stored u_h, the references by
core.trial.expert_references and the metrics by core.trial.trial_metrics.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from core.batch import step_many
from core.trial import TrialRun, expert_references, trial_metrics
from server.bot import play
from studies import plan
from studies.study import load_study


def test_a_stored_live_trial_replays_offline_to_the_same_metrics(live):
    study = live.study("replay-offline", conditions=["hybrid", "mda"], trials_per_condition=1, trial_steps=150, countdown=0)
    p = live.enroll(study["id"])
    res = asyncio.run(play(live.ws, p["token"], skill=0.2, seed=3))
    assert res.done and not res.errors
    store = live.rt.store
    rows = [t for t in store.list_trials(study["id"]) if t["status"] == "completed"]
    assert sorted(t["condition"] for t in rows) == ["hybrid", "mda"]
    loaded = load_study(store, study["id"])
    ticks = [store.get_ticks(t["id"]) for t in rows]  # decoded by records.ticks
    for t, tk in zip(rows, ticks):
        assert [r["k"] for r in tk] == list(range(len(tk))) and len(tk) == t["metrics"]["steps"]
    hybrid = next(tk for t, tk in zip(rows, ticks) if t["condition"] == "hybrid")
    assert len({r["theta"] for r in hybrid}) > 1, "the guard switched: the replay has decisions to reproduce"

    x0s = np.array([t["x0"] for t in rows])
    runs = [TrialRun(loaded.plant, plan.make_arbiter(t["condition"], loaded.plant, loaded.expert, loaded.protocol),
                     x0, t["T"]) for t, x0 in zip(rows, x0s)]
    while live_runs := [s for s, r in enumerate(runs) if not r.done]:
        rec = step_many([runs[s] for s in live_runs], [ticks[s][runs[s].k]["u_h"] for s in live_runs])
        for j, s in enumerate(live_runs):
            stored = ticks[s][int(rec.k[j])]
            np.testing.assert_allclose(rec.x_next[j], stored["x_next"], rtol=1e-12, atol=1e-9)
            assert rec.theta[j] == stored["theta"]
    references = expert_references(loaded.plant, loaded.expert, x0s, int(rows[0]["T"]))
    for t, run, ref in zip(rows, runs, references):
        assert run.k == len(ticks[rows.index(t)])
        offline = trial_metrics(run, loaded.expert, ref, stale_ticks=t["metrics"]["stale_ticks"],
                                expert_model=loaded.expert_label)
        online = t["metrics"]
        print(f"\n[replay] {t['condition']}: J_ratio online {online['j_ratio']!r} offline {offline['j_ratio']!r}, "
              f"theta_avg {online['theta_avg']!r} / {offline['theta_avg']!r}, "
              f"J_expert {online['j_expert']!r} / {offline['j_expert']!r}")
        for key in ("j_ratio", "j_expert", "j_e"):
            assert offline[key] == pytest.approx(online[key], rel=1e-12, abs=0), key
        assert offline["theta_avg"] == pytest.approx(online["theta_avg"], rel=0, abs=1e-12)
        assert {k: offline[k] for k in ("steps", "mode_switches", "touched_down", "landed", "crashed",
                                        "expert_model")} == {k: online[k] for k in ("steps", "mode_switches",
                                                                                    "touched_down", "landed",
                                                                                    "crashed", "expert_model")}

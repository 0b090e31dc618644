"""Acceptance: `hsc simulate --participants 6 --seed 0` then `hsc analyze --json` reproduces the
paper's qualitative findings; the reported ANOVAs equal pingouin's and scipy's recomputed from
the exported CSV (CLI and streamed REST export). Full paper settings (10 trials per condition)."""

from __future__ import annotations

import io
import json
import sqlite3
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from scipy import stats
from studies_live import serve

from records.store import Store
from server.cli import main
from studies.protocol import load
from studies.results import analyze_study
from studies.simulate import simulate_study


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    data = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "--data", str(data), "--participants", "6", "--seed", "0", "--quiet"]) == 0
    return data


def run_cli(capsys, *argv) -> str:
    capsys.readouterr()
    assert main(list(argv)) == 0
    return capsys.readouterr().out


def test_simulation_writes_the_live_schema(simulated):
    db = sqlite3.connect(simulated / "hsc.sqlite3")
    n_part, = db.execute("SELECT COUNT(*) FROM participants WHERE role = 'novice'").fetchone()
    statuses = dict(db.execute("SELECT status, COUNT(*) FROM trials GROUP BY status").fetchall())
    steps = [json.loads(m)["steps"] for (m,) in db.execute("SELECT metrics FROM trials")]
    n_ticks, = db.execute("SELECT SUM(n) FROM tick_blocks").fetchone()
    orders = [tuple(json.loads(o)) for (o,) in db.execute("SELECT condition_order FROM participants")]
    # The paper protocol: 3 practice trials, then 3 blocks of 10 (practice is flown, not analysed).
    assert n_part == 6 and statuses == {"completed": 6 * (3 + 30)}
    n_practice, = db.execute("SELECT COUNT(*) FROM trials WHERE condition = 'practice' AND block = -1").fetchone()
    assert n_practice == 6 * 3
    assert n_ticks == sum(steps)  # every tick of every trial stored
    assert all(sorted(o) == ["hybrid", "manual", "mda"] for o in orders)
    # the ticks obey the hybrid rule u = clip(theta u_h + (1 - theta) u_a) (independent of the arbiter code)
    # Blocks as documented (records/ticks.py): float64 little-endian, one row of the tick columns
    # without trial_id per tick; decoded here with numpy, independently of Store.iter_ticks.
    cols = ["k", "t", "lateness", *[f"x{i}" for i in range(6)], *[f"xn{i}" for i in range(6)],
            "uh0", "uh1", "ua0", "ua1", "u0", "u1", "theta", "mode", "stale",
            "loss_1", "loss_half", "loss_0", "recoverable", "rtt_ms", "input_age_ms", "levelled"]
    blocks = db.execute("SELECT n, data FROM tick_blocks JOIN trials ON trials.id = trial_id "
                        "WHERE condition = 'hybrid' LIMIT 300").fetchall()
    ticks = np.concatenate([np.frombuffer(data, dtype="<f8").reshape(n, len(cols)) for n, data in blocks])
    assert len(ticks) > 2000
    rows = ticks[:, [cols.index(c) for c in ("uh0", "uh1", "ua0", "ua1", "u0", "u1", "theta")]].tolist()
    for uh0, uh1, ua0, ua1, u0, u1, th in rows:
        for uh, ua, u in ((uh0, ua0, u0), (uh1, ua1, u1)):
            assert u == pytest.approx(min(1.0, max(-1.0, th * uh + (1 - th) * ua)), abs=1e-12)
    # The guard's evidence (issue 21): every hybrid tick carries the three mode losses (finite, or
    # +inf where the mode was not eligible) and whether the chosen mode passed the recoverability
    # test; the other conditions' ticks have them empty (NaN).
    losses = ticks[:, [cols.index(c) for c in ("loss_1", "loss_half", "loss_0")]]
    recoverable = ticks[:, cols.index("recoverable")]
    assert not np.isnan(losses).any() and np.all(losses > 0)
    assert set(np.unique(recoverable)) <= {0.0, 1.0} and recoverable.mean() > 0.95
    assert np.isinf(losses).any()  # some mode was vetoed somewhere
    theta = ticks[:, cols.index("theta")]
    chosen = losses[np.arange(len(ticks)), np.rint(2 * (1 - theta)).astype(int)]  # columns theta = 1, 0.5, 0
    assert np.isfinite(chosen[recoverable == 1.0]).all()  # the guard never chose a mode it had excluded
    other = db.execute("SELECT n, data FROM tick_blocks JOIN trials ON trials.id = trial_id "
                       "WHERE condition = 'manual' LIMIT 20").fetchall()
    manual = np.concatenate([np.frombuffer(data, dtype="<f8").reshape(n, len(cols)) for n, data in other])
    assert np.isnan(manual[:, [cols.index(c) for c in ("loss_1", "loss_half", "loss_0", "recoverable")]]).all()


def test_acceptance_paper_findings(simulated, capsys):
    res = json.loads(run_cli(capsys, "analyze", "--data", str(simulated), "--json"))
    f = res["findings"]
    hm = f["hybrid_vs_manual"]
    assert hm["lower"] and hm["mean_a"] < hm["mean_b"]
    # The paper's claim (p < 0.001) is carried by the trial-level one-way ANOVA; the
    # within-subject test on the 6 participants' means (paired, Holm) must hold at 0.05 too.
    assert hm["trial_level"]["p"] < 0.001 and "trial_level" in hm["significant_at"]
    assert hm["participant_level"]["p_holm"] < 0.05
    assert res["one_way_anova"]["p"] < 0.001
    means = {c: res["conditions"][c]["j_ratio_mean"] for c in ("manual", "mda", "hybrid")}
    assert means["hybrid"] == min(means.values())
    # Better manual performers get more authority (issue 11's acceptance 4: rho < -0.5). The
    # guard hands authority back only on a 15 % margin (HybridParams.return_hysteresis); with a
    # symmetric 5 % this seed gave -0.49 (docs/arbitration.md: the rates over 128 held-out seeds).
    assert f["more_skill_more_authority"]["spearman_rho"] < -0.5
    print(f"\n[simulated study, seed 0] one-way p = {res['one_way_anova']['p']:.3g}; hybrid vs manual paired "
          f"(Holm) p = {hm['participant_level']['p_holm']:.3g}; mda vs manual trial-level p = "
          f"{f['mda_vs_manual']['trial_level']['p']:.3g}; Spearman rho = "
          f"{f['more_skill_more_authority']['spearman_rho']:.3f}")
    assert "trial_level" in f["mda_vs_manual"] and "p" in f["mda_vs_manual"]["trial_level"]
    assert res["rm_anova"]["n_participants"] == 6


def findings(seed: int) -> dict:
    """Issue 11's four criteria of one simulated study (6 participants, the paper's protocol)."""
    store = Store(Path(tempfile.mkdtemp()) / "hsc.sqlite3")
    try:
        study = simulate_study(store, load("paper"), participants=6, seed=seed).study
        a = analyze_study(store, study["id"])
    finally:
        store.close()
    c = a["conditions"]
    holm = next(r["p_holm"] for r in a["pairwise"] if {r["a"], r["b"]} == {"hybrid", "manual"})
    return dict(anova=a["one_way_anova"]["p"] < 1e-3 and min(c, key=lambda k: c[k]["j_ratio_mean"]) == "hybrid",
                holm=holm < 0.05, rho=a["authority_vs_skill"]["spearman_rho"], landed=c["hybrid"]["landed_rate"])


@pytest.mark.slow
def test_the_paper_findings_hold_at_most_seeds():
    """The acceptance over seeds 1-4, not one: all four criteria at 3 of 4 (measured over 128
    held-out seeds: docs/arbitration.md), and nearly every hybrid trial lands."""
    rows = [findings(seed) for seed in range(1, 5)]
    print("\n" + "\n".join(f"seed {seed}: {r}" for seed, r in zip(range(1, 5), rows)))
    assert sum(r["anova"] and r["holm"] and r["rho"] < -0.5 for r in rows) >= 3
    assert all(r["anova"] for r in rows)
    assert np.mean([r["landed"] for r in rows]) >= 0.98


def test_more_skill_more_authority_over_a_range_with_near_experts(tmp_path, capsys):
    data = tmp_path / "wide"
    assert main(["simulate", "--data", str(data), "--participants", "6", "--seed", "0", "--skills", "0", "0.9",
                 "--quiet"]) == 0
    f = json.loads(run_cli(capsys, "analyze", "--data", str(data), "--json"))["findings"]
    assert f["more_skill_more_authority"]["spearman_rho"] < -0.5
    assert f["hybrid_vs_manual"]["lower"] and f["hybrid_vs_manual"]["trial_level"]["p"] < 0.001


def test_acceptance_anova_recomputed_from_exported_csv(simulated, capsys, tmp_path):
    out = tmp_path / "trials.csv"
    run_cli(capsys, "export", "--data", str(simulated), "--format", "csv", "--out", str(out))
    res = json.loads(run_cli(capsys, "analyze", "--data", str(simulated), "--json"))
    t = pd.read_csv(out)
    t = t[(t.status == "completed") & (t.role == "novice") & ~t.practice]
    assert len(t) == 180
    groups = [g.j_ratio.to_numpy() for _, g in t.groupby("condition")]
    F, p = stats.f_oneway(*groups)
    assert res["one_way_anova"]["F"] == pytest.approx(F, rel=1e-9)
    assert res["one_way_anova"]["p"] == pytest.approx(p, rel=1e-6)
    means = t.groupby(["participant_id", "condition"], as_index=False).j_ratio.mean()
    aov = pg.rm_anova(data=means, dv="j_ratio", within="condition", subject="participant_id",
                      correction=True, detailed=True)
    assert res["rm_anova"]["F"] == pytest.approx(aov.loc[0, "F"], rel=1e-9)
    assert res["rm_anova"]["p"] == pytest.approx(aov.loc[0, "p_unc"], rel=1e-6)
    assert res["rm_anova"]["p_gg"] == pytest.approx(aov.loc[0, "p_GG_corr"], rel=1e-6)
    assert (res["rm_anova"]["df_condition"], res["rm_anova"]["df_error"]) == (2, 10)
    # the hybrid-vs-manual trial-level test, recomputed
    hm = stats.f_oneway(t[t.condition == "hybrid"].j_ratio, t[t.condition == "manual"].j_ratio)
    assert res["findings"]["hybrid_vs_manual"]["trial_level"]["p"] == pytest.approx(hm.pvalue, rel=1e-6)


@pytest.mark.slow
def test_rest_export_analysis_and_figures(simulated, capsys, tmp_path):
    cli_csv = run_cli(capsys, "export", "--data", str(simulated), "--format", "csv")
    cli_ticks = run_cli(capsys, "export", "--data", str(simulated), "--format", "csv", "--ticks")
    with serve(simulated) as live, live.api() as c:
        sid = next(s["id"] for s in c.get("/api/studies").json() if s["name"].startswith("simulated"))
        with c.stream("GET", f"/api/studies/{sid}/export", params={"format": "csv", "ticks": 0}) as r:
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
            assert "attachment" in r.headers["content-disposition"]
            rest_csv = "".join(r.iter_text())
        assert rest_csv == cli_csv
        with c.stream("GET", f"/api/studies/{sid}/export", params={"format": "csv", "ticks": 1}) as r:
            ticks = pd.read_csv(io.StringIO("".join(r.iter_text())))
        assert len(ticks) == len(cli_ticks.splitlines()) - 1 == pd.read_csv(io.StringIO(cli_csv)).steps.sum()
        assert {"trial_id", "k", "x_x", "x_y", "uh_x", "ua_x", "u_x", "theta"} <= set(ticks.columns)
        js = c.get(f"/api/studies/{sid}/export", params={"format": "json"}).json()
        assert len(js) == 198 and sum(r["practice"] for r in js) == 18 and {"j_ratio", "theta_avg", "x0_x", "block"} <= set(js[0])
        a = c.get(f"/api/studies/{sid}/analysis").json()
        cli = json.loads(run_cli(capsys, "analyze", "--data", str(simulated), "--study", str(sid), "--json"))
        assert a["one_way_anova"] == pytest.approx(cli["one_way_anova"])
        assert a["rm_anova"] == pytest.approx(cli["rm_anova"])
        for name in ("fig5", "fig6"):
            png = c.get(f"/api/studies/{sid}/figures/{name}.png")
            assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
        svg = c.get(f"/api/studies/{sid}/figures/fig5.svg")
        assert svg.headers["content-type"].startswith("image/svg") and b"<svg" in svg.content
        assert c.get(f"/api/studies/{sid}/figures/fig7.png").status_code == 404
        assert c.get(f"/api/studies/{sid}/export", params={"format": "xml"}).status_code == 422

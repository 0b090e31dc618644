"""studies.analysis against hand-coded formulas and scipy (independent of pingouin)."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from studies import analysis


def make_table(seed=0, n=6, trials=10, effect=(3.0, 2.9, 1.5)):
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(n):
        skill = rng.normal(0, 0.4)
        for block, (cond, mu) in enumerate(zip(("manual", "mda", "hybrid"), effect)):
            for t in range(trials):
                rows.append({"participant_id": p, "condition": cond, "block": block,
                             "status": "completed", "j_ratio": mu + skill + rng.normal(0, 0.5),
                             "theta_avg": float(np.clip(0.5 - skill / 2 + rng.normal(0, 0.05), 0, 1))})
    rows.append({"participant_id": 0, "condition": "manual", "block": 0, "status": "interrupted",
                 "j_ratio": 1e6, "theta_avg": 1.0})  # not completed: must be ignored
    return pd.DataFrame(rows)


def test_one_way_anova_matches_hand_formula():
    t = make_table()
    res = analysis.one_way_anova(t)
    c = t[t.status == "completed"]
    groups = [g.j_ratio.to_numpy() for _, g in c.groupby("condition")]
    grand = c.j_ratio.mean()
    ssb = sum(len(g) * (g.mean() - grand) ** 2 for g in groups)
    ssw = sum(((g - g.mean()) ** 2).sum() for g in groups)
    k, n = len(groups), len(c)
    F = (ssb / (k - 1)) / (ssw / (n - k))
    assert res["F"] == pytest.approx(F, rel=1e-10)
    assert res["p"] == pytest.approx(stats.f.sf(F, k - 1, n - k), rel=1e-8)
    assert (res["df_between"], res["df_within"]) == (2, n - 3)


def _hand_rm(means):
    wide = means.pivot(index="participant_id", columns="condition", values="j_ratio").to_numpy()
    n, k = wide.shape
    grand = wide.mean()
    ss_cond = n * ((wide.mean(0) - grand) ** 2).sum()
    ss_subj = k * ((wide.mean(1) - grand) ** 2).sum()
    ss_tot = ((wide - grand) ** 2).sum()
    ss_err = ss_tot - ss_cond - ss_subj
    F = (ss_cond / (k - 1)) / (ss_err / ((n - 1) * (k - 1)))
    # Greenhouse-Geisser epsilon from the double-centred covariance of the conditions.
    S = np.cov(wide, rowvar=False)
    D = S - S.mean(0) - S.mean(1)[:, None] + S.mean()
    eps = np.trace(D) ** 2 / ((k - 1) * (D**2).sum())
    p_gg = stats.f.sf(F, eps * (k - 1), eps * (n - 1) * (k - 1))
    ng2 = ss_cond / (ss_cond + ss_subj + ss_err)
    return F, stats.f.sf(F, k - 1, (n - 1) * (k - 1)), eps, p_gg, ng2


def test_rm_anova_matches_hand_formula_with_gg_correction():
    t = make_table(seed=3)
    res = analysis.rm_anova(t)
    means = analysis.participant_means(t)
    F, p, eps, p_gg, ng2 = _hand_rm(means)
    assert res["F"] == pytest.approx(F, rel=1e-9)
    assert res["p"] == pytest.approx(p, rel=1e-6)
    assert res["epsilon_gg"] == pytest.approx(eps, rel=1e-9)
    assert res["p_gg"] == pytest.approx(p_gg, rel=1e-6)
    assert res["ng2"] == pytest.approx(ng2, rel=1e-9)
    assert (res["df_condition"], res["df_error"]) == (2, 10)


def test_pairwise_are_holm_corrected_paired_t_tests():
    t = make_table(seed=5)
    res = analysis.pairwise(t)
    wide = analysis.participant_means(t).pivot(index="participant_id", columns="condition", values="j_ratio")
    raw = {}
    for r in res:
        tt = stats.ttest_rel(wide[r["a"]], wide[r["b"]])
        assert r["T"] == pytest.approx(tt.statistic, rel=1e-9)
        assert r["p"] == pytest.approx(tt.pvalue, rel=1e-8)
        raw[(r["a"], r["b"])] = tt.pvalue
    # Holm by hand.
    order = sorted(raw, key=raw.get)
    m, running, holm = len(order), 0.0, {}
    for i, key in enumerate(order):
        running = max(running, min(1.0, (m - i) * raw[key]))
        holm[key] = running
    for r in res:
        assert r["p_holm"] == pytest.approx(holm[(r["a"], r["b"])], rel=1e-8)
    assert len(res) == 3


def test_authority_vs_skill_and_order_effect():
    t = make_table(seed=7)
    a = analysis.authority_vs_skill(t)
    assert len(a["participants"]) == 6
    c = t[t.status == "completed"]
    th = c[c.condition == "hybrid"].groupby("participant_id").theta_avg.mean()
    jr = c[c.condition == "manual"].groupby("participant_id").j_ratio.mean()
    rho = stats.spearmanr(jr, th).statistic
    assert a["spearman_rho"] == pytest.approx(rho, rel=1e-9)
    assert a["spearman_rho"] < 0  # better (lower) manual J_ratio -> more authority, by construction
    o = analysis.order_effect(t)
    assert o["df_block"] == 2 and set(o["mean_by_block"]) == {0, 1, 2}


def test_incomplete_data_gives_a_message_not_an_exception():
    t = make_table().query("participant_id == 0")
    assert "error" in analysis.rm_anova(t)
    with pytest.raises(ValueError, match="lacks column"):
        analysis.one_way_anova(pd.DataFrame({"x": [1]}))

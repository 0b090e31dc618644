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


def tlx_answers(value, n=3):
    """NASA-TLX answers of n participants after each of three condition blocks: ``value(pid, cond, item)``."""
    from studies.pages import TLX_ITEMS

    return pd.DataFrame([{"participant_id": pid, "questionnaire": "tlx", "preset": "nasa-tlx", "block": b,
                          "condition": c, "item": item, "value": float(value(pid, c, item))}
                         for pid in range(n) for b, c in enumerate(("manual", "mda", "hybrid")) for item in TLX_ITEMS])


def test_alike_tlx_answers_say_why_instead_of_raising():
    """Bots answer every slider at its middle: pingouin returns no F (was KeyError: 'F')."""
    import pingouin as pg

    alike = tlx_answers(lambda p, c, i: 50)
    means = analysis.tlx_table(alike)
    assert len(means) == 9  # premise: three full participants, so the sample is not the reason
    aov = pg.rm_anova(data=means, dv="tlx", within="condition", subject="participant_id", detailed=True)
    assert "F" not in aov.columns  # premise: what broke the whole analysis
    res = analysis.tlx_anova(alike)
    assert "F" not in res and "every raw TLX score is alike (50 for every participant" in res["error"]
    assert res["conditions"]["hybrid"] == {"mean": 50.0, "sd": 0.0, "n": 3}
    # Participants differ, conditions shift everyone by the same amount: no residual variance.
    shifted = analysis.tlx_anova(tlx_answers(lambda p, c, i: 20 + 10 * p + {"manual": 0, "mda": 5, "hybrid": 9}[c]))
    assert "no residual variance" in shifted["error"]
    # One participant's answer moved: now there is an F (the check is no blanket refusal).
    varied = analysis.tlx_anova(tlx_answers(lambda p, c, i: 50 + (p == 1 and c == "mda") * 10 + p))
    assert varied["F"] is not None and varied["df_condition"] == 2


def test_each_part_is_computed_on_its_own():
    """J_ratio alike in every trial (a degenerate dry run): the rm-ANOVA and the order check say
    why; the per-condition summary and the one-way ANOVA's degrees of freedom are still there."""
    t = make_table(seed=1).assign(j_ratio=1.0)
    res = analysis.analyze(t)
    assert set(res) == set(analysis.PARTS)
    assert "every J_ratio is alike" in res["rm_anova"]["error"]
    assert "every J_ratio is alike" in res["order_effect"]["error"]
    assert res["conditions"]["manual"]["trials"] == 60
    assert res["one_way_anova"]["df_between"] == 2
    broken = analysis.computed("x", lambda: {"a": 1}["F"])
    assert broken == {"error": "could not be computed (KeyError: 'F')"}


def test_authority_vs_skill_needs_three_participants_and_says_so():
    t = make_table(seed=2, n=2)
    a = analysis.authority_vs_skill(t)
    assert "spearman_rho" not in a and a["error"] == ("needs at least three participants with both hybrid and "
                                                      "manual trials; found 2")
    f = analysis.findings(t)["more_skill_more_authority"]
    assert f["holds"] is False and f["spearman_rho"] is None


def test_a_relation_holds_only_below_alpha():
    """rho = -0.80 at n = 4 has p = 0.20: the direction alone is no finding."""
    rows = []
    for pid, (jr, th) in enumerate(((1.0, 0.9), (2.0, 0.6), (3.0, 0.7), (4.0, 0.3))):
        for cond, j, theta in (("manual", jr, 1.0), ("hybrid", 1.1, th)):
            rows += [{"participant_id": pid, "condition": cond, "block": 0, "status": "completed",
                      "j_ratio": j, "theta_avg": theta}] * 2
    t = pd.DataFrame(rows)
    ref = stats.spearmanr([1, 2, 3, 4], [0.9, 0.6, 0.7, 0.3])
    assert ref.statistic == pytest.approx(-0.8) and ref.pvalue == pytest.approx(0.2)  # the premise
    f = analysis.findings(t)["more_skill_more_authority"]
    assert f["spearman_rho"] == pytest.approx(-0.8) and f["p"] == pytest.approx(0.2) and f["n"] == 4
    assert f["holds"] is False


def test_two_conditions_have_one_pair_whose_holm_p_is_its_own():
    """A protocol of two conditions: pingouin gives no p_corr for one comparison (was KeyError)."""
    t = make_table(seed=4).query("condition != 'mda'")
    (r,) = analysis.pairwise(t)
    wide = analysis.participant_means(t).pivot(index="participant_id", columns="condition", values="j_ratio")
    ref = stats.ttest_rel(wide[r["a"]], wide[r["b"]])
    assert r["p"] == pytest.approx(ref.pvalue, rel=1e-8) and r["p_holm"] == r["p"]


def test_two_participants_and_three_conditions_say_what_is_missing():
    """pingouin's sphericity test divides by zero for 2 participants and 3 conditions (a dry run with two bots)."""
    import pingouin as pg

    t = make_table(seed=6, n=2)
    means = analysis.participant_means(t)
    with pytest.raises(ZeroDivisionError):  # the premise
        pg.rm_anova(data=means, dv="j_ratio", within="condition", subject="participant_id", correction=True)
    res = analysis.analyze(t)
    assert res["rm_anova"]["error"] == ("pingouin cannot test 3 conditions with 2 participants (its sphericity test "
                                        "divides by zero): needs another participant")
    assert len(res["pairwise"]) == 3  # the paired tests still run

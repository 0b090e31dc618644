"""studies.report: the analysis as tables and sentences (hsc analyze's text output)."""

from studies.report import report

RESULT = {
    "study": {"id": 3, "name": "pilot", "ordering": "balanced", "participants": 6, "completed_trials": 180},
    "conditions": {"hybrid": {"trials": 60, "j_ratio_mean": 1.25, "j_ratio_sd": 0.5, "j_ratio_median": 1.1,
                              "theta_avg_mean": 0.6, "landed_rate": 0.9},
                   "manual": {"trials": 60, "j_ratio_mean": 3.0, "j_ratio_sd": 1.5, "j_ratio_median": 2.9,
                              "theta_avg_mean": 1.0, "landed_rate": 0.3}},
    "one_way_anova": {"F": 50.0, "p": 1e-12, "df_between": 1, "df_within": 118, "eta2": 0.3},
    "rm_anova": {"F": 12.0, "p": 0.004, "df_condition": 1, "df_error": 5, "ng2": 0.41, "p_gg": 0.02},
    "pairwise": [{"a": "hybrid", "b": "manual", "T": -3.9, "dof": 5.0, "p": 0.011, "p_holm": 0.033,
                  "hedges_g": -1.7, "mean_a": 1.25, "mean_b": 3.0}],
    "order_effect": {"F": 4.5, "p": 0.04, "df_block": 1, "df_error": 5, "mean_by_block": {"0": 2.3, "1": 1.9}},
    "findings": {
        "hybrid_vs_manual": {"a": "hybrid", "b": "manual", "mean_a": 1.25, "mean_b": 3.0, "lower": True,
                             "trial_level": {"p": 1e-12}, "participant_level": {"p_holm": 0.033, "hedges_g": -1.7}},
        "mda_vs_manual": {"a": "mda", "b": "manual", "mean_a": 2.9, "mean_b": 3.0, "lower": True,
                          "trial_level": {"p": 0.6}, "participant_level": {"p_holm": 0.7, "hedges_g": -0.1}},
        "more_skill_more_authority": {"spearman_rho": -0.83, "p": 0.04, "n": 6}},
}


def test_report_has_tables_effect_sizes_order_check_and_sentences():
    text = "\n".join(report(RESULT))
    assert "eta2 = 0.300" in text and "eta2_G = 0.410" in text and "-1.70" in text  # effect sizes
    assert "order check" in text and "block 1: 2.300" in text and "an order effect on J_ratio (p = 0.040)" in text
    assert ("J_ratio under the hybrid controller (1.250) is lower than under manual control (3.000): supported "
            "over trials (one-way ANOVA, p < 0.001) and within participants") in text
    assert "and under manual control (3.000): no test supports a difference" in text
    assert "got more authority under the hybrid controller: Spearman rho = -0.83 (p = 0.040, n = 6)." in text
    assert "trial_level" not in text and "neither" not in text  # no machine words in the sentences


def test_trial_level_only_is_said_so():
    res = {**RESULT, "findings": {"hybrid_vs_manual": {**RESULT["findings"]["hybrid_vs_manual"],
                                                        "participant_level": {"p_holm": 0.2, "hedges_g": -0.5}}}}
    text = "\n".join(report(res))
    assert "supported over trials only" in text and "does not reach 0.05 (Holm p = 0.200)" in text


def test_a_relation_is_not_stated_above_alpha():
    """The issue's case: rho = -0.80, p = 0.20, n = 4 must not read as "better performers got more authority"."""
    res = {**RESULT, "findings": {"more_skill_more_authority": {"spearman_rho": -0.80, "p": 0.20, "n": 4}},
           "order_effect": {**RESULT["order_effect"], "p": 0.3}}
    text = "\n".join(report(res))
    assert "got more authority" not in text and "got less authority" not in text
    assert ("no evidence of a relation between manual performance and authority under the hybrid controller "
            "(Spearman rho = -0.80, p = 0.200, n = 4") in text
    assert "no evidence of an order effect on J_ratio (p = 0.300)" in text


def test_a_part_that_cannot_be_computed_says_why_in_its_place():
    res = {**RESULT, "rm_anova": {"error": "every J_ratio is alike"}, "pairwise": {"error": "could not be computed"},
           "tlx_rm_anova": {"error": "every raw TLX score is alike (50 for every participant and condition)",
                            "conditions": {"manual": {"mean": 50.0, "sd": 0.0, "n": 3}}}}
    text = "\n".join(report(res))
    assert "repeated-measures ANOVA of J_ratio: every J_ratio is alike" in text
    assert "one-way ANOVA over trials (the paper's)" in text  # the rest is still shown
    assert "pairwise tests: could not be computed" in text
    assert "raw NASA-TLX: every raw TLX score is alike (50 for every participant and condition); means manual: 50.0" in text

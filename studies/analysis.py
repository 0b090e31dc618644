"""Statistics of a study from its tidy trial table (one row per trial).

* ``one_way_anova`` - the paper's test (scipy): J_ratio across conditions, trials treated
  as independent. Kept for replication only: the design is within-subject.
* ``rm_anova`` - repeated-measures ANOVA on per-participant means (pingouin), with the
  Greenhouse-Geisser corrected p and generalised eta squared.
* ``pairwise`` - paired t-tests between conditions on per-participant means, Holm
  corrected, with Hedges' g.
* ``authority_vs_skill`` - theta_avg under the hybrid condition against the participant's
  manual J_ratio (the paper's Fig. 5 bottom), with Spearman's rho.
* ``order_effect`` - J_ratio by block position (repeated-measures ANOVA on the
  per-participant means of each position).

Only completed trials count; the table's other rows are ignored. Each part is computed on its
own (:func:`analyze`): one that cannot be computed is ``{"error": why}`` in its place (too few
participants, answers all alike, ...) and the others are still there.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pandas as pd
import pingouin as pg
from scipy import stats

from records.status import TrialStatus

from . import conditions

log = logging.getLogger("hsc.analysis")
#: The level at which a sentence states a relation or a difference (studies.report); below it,
#: "no evidence of ...".
ALPHA = 0.05

def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def completed(table: pd.DataFrame) -> pd.DataFrame:
    """Rows of completed trials with a finite J_ratio."""
    need = {"participant_id", "condition", "j_ratio"}
    missing = need - set(table.columns)
    if missing:
        raise ValueError(f"the trial table lacks column(s) {sorted(missing)}")
    t = table
    if "status" in t.columns:
        t = t[t["status"] == TrialStatus.COMPLETED.value]
    t = t[np.isfinite(pd.to_numeric(t["j_ratio"], errors="coerce"))]
    return t.assign(j_ratio=t["j_ratio"].astype(float))


def participant_means(table: pd.DataFrame, dv: str = "j_ratio") -> pd.DataFrame:
    """Per-participant, per-condition mean of ``dv`` for participants with every condition."""
    t = completed(table)
    means = t.groupby(["participant_id", "condition"], as_index=False)[dv].mean()
    n_cond = means["condition"].nunique()
    full = means.groupby("participant_id")["condition"].transform("nunique") == n_cond
    return means[full].reset_index(drop=True)


def one_way_anova(table: pd.DataFrame) -> dict:
    """scipy's one-way ANOVA of J_ratio across conditions (trials as independent samples)."""
    t = completed(table)
    groups = [g["j_ratio"].to_numpy() for _, g in t.groupby("condition")]
    if len(groups) < 2 or any(len(g) < 2 for g in groups):
        return {"error": "need at least two conditions with two completed trials each"}
    res = stats.f_oneway(*groups)
    k, n = len(groups), sum(len(g) for g in groups)
    grand = t["j_ratio"].mean()
    ss_between = sum(len(g) * (g.mean() - grand) ** 2 for g in groups)
    ss_total = float(((t["j_ratio"] - grand) ** 2).sum())
    return {"F": _finite(res.statistic), "p": _finite(res.pvalue), "df_between": k - 1,
            "df_within": n - k, "eta2": _finite(ss_between / ss_total) if ss_total > 0 else None,
            "n_trials": int(n)}


def rm_anova(table: pd.DataFrame) -> dict:
    """pingouin's repeated-measures ANOVA of per-participant mean J_ratio across conditions."""
    return _rm_anova(participant_means(table), "j_ratio", "J_ratio")


def tlx_table(answers: pd.DataFrame) -> pd.DataFrame:
    """Raw NASA-TLX per participant and condition: the mean of the six subscales (0-100) of each
    after-block TLX answered in full, averaged over the condition's blocks; only participants
    with every condition. ``answers``: the questionnaire table (:mod:`studies.results`)."""
    from .pages import TLX_ITEMS

    cols = ["participant_id", "condition", "tlx"]
    if answers.empty or "preset" not in answers.columns:
        return pd.DataFrame(columns=cols)
    t = answers[(answers["preset"] == "nasa-tlx") & answers["item"].isin(TLX_ITEMS) & answers["condition"].notna()]
    t = t[np.isfinite(pd.to_numeric(t["value"], errors="coerce"))]
    per_block = t.groupby(["participant_id", "questionnaire", "block", "condition"])["value"].agg(["mean", "count"])
    per_block = per_block[per_block["count"] == len(TLX_ITEMS)].reset_index()
    means = per_block.groupby(["participant_id", "condition"], as_index=False)["mean"].mean().rename(
        columns={"mean": "tlx"})
    n_cond = means["condition"].nunique()
    full = means.groupby("participant_id")["condition"].transform("nunique") == n_cond
    return means[full].reset_index(drop=True)[cols]


def tlx_anova(answers: pd.DataFrame) -> dict:
    """Repeated-measures ANOVA of raw TLX across conditions (as :func:`rm_anova`), with each
    condition's mean and SD."""
    means = tlx_table(answers)
    out = _rm_anova(means, "tlx", "raw TLX score", who="participants who answered the TLX after every condition")
    out["conditions"] = {c: {"mean": _finite(g["tlx"].mean()), "sd": _finite(g["tlx"].std(ddof=1)) if len(g) > 1
                             else None, "n": int(len(g))} for c, g in means.groupby("condition")}
    return out


def no_variance(means: pd.DataFrame, dv: str, within: str, what: str) -> str | None:
    """Why an rm-ANOVA of ``dv`` across ``within`` has no F, or None: every value alike (bots
    answering the middle of every scale), or the levels differing by the same amount for every
    participant (no residual variance). pingouin then returns no ``F`` at all."""
    wide = means.pivot(index="participant_id", columns=within, values=dv).to_numpy(float)
    if np.ptp(wide) == 0:
        return (f"every {what} is alike ({wide.flat[0]:g} for every participant and {within}): there is no "
                "variance to test")
    resid = wide - wide.mean(1, keepdims=True) - wide.mean(0, keepdims=True) + wide.mean()
    if (resid**2).sum() <= 1e-20 * ((wide - wide.mean()) ** 2).sum():
        return (f"the {within}s differ by the same amount for every participant (no residual variance): an F "
                "cannot be computed")
    return None


def _rm_anova(means: pd.DataFrame, dv: str, what: str, within: str = "condition",
              who: str = "participants who completed every condition") -> dict:
    n_subj = means["participant_id"].nunique()
    n_levels = means[within].nunique() if len(means) else 0
    if n_subj < 2 or n_levels < 2:
        return {"error": f"needs at least two {who} and two {within}s; found {n_subj} participant"
                         f"{'' if n_subj == 1 else 's'} and {n_levels} {within}{'' if n_levels == 1 else 's'}",
                "n_participants": int(n_subj)}
    why = no_variance(means, dv, within, what)
    if why is not None:
        return {"error": why, "n_participants": int(n_subj)}
    try:
        aov = pg.rm_anova(data=means, dv=dv, within=within, subject="participant_id",
                          correction=True, detailed=True, effsize="ng2")
    except ZeroDivisionError:  # pingouin's Mauchly test, e.g. 2 participants and 3 levels
        return {"error": f"pingouin cannot test {n_levels} {within}s with {n_subj} participants (its sphericity "
                         "test divides by zero): needs another participant", "n_participants": int(n_subj)}
    if "F" not in aov.columns:
        return {"error": "pingouin's rm_anova returned no F for these data", "n_participants": int(n_subj)}
    row = aov.iloc[0]
    err = aov.iloc[1]
    out = {"F": _finite(row["F"]), "p": _finite(row["p_unc"]), f"df_{within}": int(row["DF"]),
           "df_error": int(err["DF"]), "ng2": _finite(row["ng2"]), "n_participants": int(n_subj)}
    if "p_GG_corr" in aov.columns:
        out["p_gg"] = _finite(row["p_GG_corr"])
        out["epsilon_gg"] = _finite(row["eps"])
    return out


def pairwise(table: pd.DataFrame) -> list[dict]:
    """Holm-corrected paired t-tests of per-participant mean J_ratio, with Hedges' g."""
    means = participant_means(table)
    if means["participant_id"].nunique() < 2 or means["condition"].nunique() < 2:
        return []
    res = pg.pairwise_tests(data=means, dv="j_ratio", within="condition", subject="participant_id",
                            padjust="holm", effsize="hedges")
    return [{"a": r["A"], "b": r["B"], "T": _finite(r["T"]), "dof": _finite(r["dof"]),
             "p": _finite(r["p_unc"]), "p_holm": _finite(r.get("p_corr", r["p_unc"])),  # one pair: Holm = raw
             "hedges_g": _finite(r["hedges"]),
             "mean_a": _finite(means[means.condition == r["A"]]["j_ratio"].mean()),
             "mean_b": _finite(means[means.condition == r["B"]]["j_ratio"].mean())}
            for _, r in res.iterrows()]


def authority_vs_skill(table: pd.DataFrame, assisted: str = "hybrid", baseline: str = "manual") -> dict:
    """Per participant: mean theta_avg under ``assisted`` and mean J_ratio under ``baseline``."""
    t = completed(table)
    th = t[t.condition == assisted].groupby("participant_id")["theta_avg"].mean()
    jr = t[t.condition == baseline].groupby("participant_id")["j_ratio"].mean()
    both = pd.concat([th.rename("theta_avg"), jr.rename("manual_j_ratio")], axis=1).dropna()
    rows = [{"participant_id": int(pid), "theta_avg": float(r.theta_avg),
             "manual_j_ratio": float(r.manual_j_ratio)} for pid, r in both.iterrows()]
    out = {"participants": rows, "n": len(rows)}
    if len(both) < 3:
        out["error"] = (f"needs at least three participants with both {assisted} and {baseline} trials; "
                        f"found {len(both)}")
    elif both["manual_j_ratio"].nunique() < 2 or both["theta_avg"].nunique() < 2:
        out["error"] = "every participant has the same manual J_ratio or the same theta_avg: no rank correlation"
    else:
        rho, p = stats.spearmanr(both["manual_j_ratio"], both["theta_avg"])
        out["spearman_rho"], out["p"] = _finite(rho), _finite(p)
    return out


def order_effect(table: pd.DataFrame) -> dict:
    """Does J_ratio depend on the block position (1st, 2nd, 3rd block)? rm-ANOVA over the
    per-participant means of each position (participants with every position)."""
    t = completed(table)
    if "block" not in t.columns:
        return {"error": "the trial table has no block column"}
    means = t.groupby(["participant_id", "block"], as_index=False)["j_ratio"].mean()
    n_blocks = means["block"].nunique()
    full = means.groupby("participant_id")["block"].transform("nunique") == n_blocks
    means = means[full]
    out = _rm_anova(means, "j_ratio", "J_ratio", within="block", who="participants who completed every block")
    out.pop("ng2", None)
    if "F" in out:
        out["mean_by_block"] = {int(b): float(v) for b, v in means.groupby("block")["j_ratio"].mean().items()}
    return out


def condition_summary(table: pd.DataFrame) -> dict:
    """Per condition (in the registry's order): trials, mean and SD of J_ratio, mean theta_avg,
    landing rate."""
    t = completed(table)
    out = {}
    groups = dict(list(t.groupby("condition")))
    for cond in conditions.sort(groups):
        g = groups[cond]
        out[cond] = {"trials": int(len(g)), "j_ratio_mean": float(g["j_ratio"].mean()),
                     "j_ratio_sd": _finite(g["j_ratio"].std(ddof=1)) if len(g) > 1 else None,
                     "j_ratio_median": float(g["j_ratio"].median())}
        if "theta_avg" in g:
            out[cond]["theta_avg_mean"] = float(g["theta_avg"].astype(float).mean())
        if "landed" in g:
            out[cond]["landed_rate"] = float(g["landed"].astype(float).mean())
    return out


def versus(table: pd.DataFrame, a: str, b: str, alpha: float = 0.001) -> dict:
    """Is J_ratio lower under ``a`` than under ``b``? Both levels of evidence, side by side.

    * ``trial_level``: scipy's one-way ANOVA over the trials of the two conditions (the
      paper's unit of analysis; with two groups F = t^2 of the pooled t-test);
    * ``participant_level``: the Holm-corrected paired t-test of per-participant means
      (from :func:`pairwise`; few degrees of freedom with few participants).

    ``significant_at`` lists which of the two reach ``p < alpha``.
    """
    t = completed(table)
    ga, gb = (t[t.condition == c]["j_ratio"].to_numpy() for c in (a, b))
    out: dict = {"a": a, "b": b, "alpha": alpha}
    if len(ga) < 2 or len(gb) < 2:
        return {**out, "error": f"need two completed trials under both {a} and {b}"}
    res = stats.f_oneway(ga, gb)
    out["mean_a"], out["mean_b"] = float(ga.mean()), float(gb.mean())
    out["lower"] = bool(ga.mean() < gb.mean())
    out["trial_level"] = {"test": "one-way ANOVA over trials (scipy.stats.f_oneway)",
                          "F": _finite(res.statistic), "p": _finite(res.pvalue),
                          "df_between": 1, "df_within": int(len(ga) + len(gb) - 2)}
    pair = next((r for r in pairwise(table) if {r["a"], r["b"]} == {a, b}), None)
    if pair is not None:
        out["participant_level"] = {"test": "paired t-test of participant means, Holm-corrected (pingouin)",
                                    "T": pair["T"], "dof": pair["dof"], "p": pair["p"],
                                    "p_holm": pair["p_holm"], "hedges_g": pair["hedges_g"]}
    sig = []
    if out["trial_level"]["p"] is not None and out["trial_level"]["p"] < alpha:
        sig.append("trial_level")
    if pair is not None and pair["p_holm"] is not None and pair["p_holm"] < alpha:
        sig.append("participant_level")
    out["significant_at"] = sig
    return out


def findings(table: pd.DataFrame) -> dict:
    """The paper's qualitative claims, each with the test that carries it."""
    conds = set(completed(table)["condition"])
    out = {}
    if {"hybrid", "manual"} <= conds:
        out["hybrid_vs_manual"] = versus(table, "hybrid", "manual")
    if {"mda", "manual"} <= conds:
        out["mda_vs_manual"] = versus(table, "mda", "manual")
    if {"hybrid", "mda"} <= conds:
        out["hybrid_vs_mda"] = versus(table, "hybrid", "mda")
    avs = authority_vs_skill(table)
    if {"hybrid", "manual"} <= conds:
        rho, p = avs.get("spearman_rho"), avs.get("p")
        out["more_skill_more_authority"] = {
            "spearman_rho": rho, "p": p, "n": avs["n"], "alpha": ALPHA,
            "holds": bool(rho is not None and p is not None and rho < 0 and p < ALPHA),
            "meaning": "rho between manual J_ratio and hybrid theta_avg; negative = better manual "
                       "performers (lower J_ratio) get more authority; holds only at p < alpha",
            **({"error": avs["error"]} if "error" in avs else {})}
    return out


def computed(name: str, fn, *args):
    """``fn(*args)``, or ``{"error": why}`` when it raises: one part of the analysis that fails
    (an input nobody foresaw) must not take the others with it. Logged with its traceback."""
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 - reported in the part's place, and logged
        log.exception("the %s part of the analysis failed", name)
        return {"error": f"could not be computed ({type(exc).__name__}: {exc})"[:500]}


PARTS = {"conditions": condition_summary, "one_way_anova": one_way_anova, "rm_anova": rm_anova,
         "pairwise": pairwise, "authority_vs_skill": authority_vs_skill, "order_effect": order_effect,
         "findings": findings}


def analyze(table: pd.DataFrame) -> dict:
    """Every analysis above, as one JSON-ready dict; each part computed on its own (:func:`computed`)."""
    completed(table)  # a table without the needed columns is the caller's error, said at once
    return {name: computed(name, fn, table) for name, fn in PARTS.items()}

"""Latency in the analysis (docs/latency.md): each condition's latency, the participants above
the protocol's limits during the study (not only at the check), and leaving them out.

The figures are the page's per-trial summaries (:data:`studies.results.LATENCY_COLUMNS`) of the
rows the statistics use (:func:`studies.results.analysis_table`). A participant is *above the
limits* when, over their trials with a summary, the median of the trials' 95th-percentile round
trips exceeds ``max_rtt_ms`` or the median frame rate is below ``min_fps``: a single bad trial
does not flag anyone, a connection that was slow for most of the study does. The limits are the
protocol's ``[requirements]`` (:mod:`studies.requirements`), else its defaults.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

from records.status import TrialStatus

from .requirements import Requirements

FIGURES = ("rtt_ms_median", "rtt_ms_p95", "display_ms_median", "display_ms_p95", "fps_median", "frames_dropped")


def _median(s: pd.Series) -> float | None:
    v = pd.to_numeric(s, errors="coerce").dropna()
    return float(v.median()) if len(v) else None


def _measured(table: pd.DataFrame) -> pd.DataFrame:
    """Completed rows that carry the page's summary (a round trip median)."""
    t = table
    if "status" in t.columns:
        t = t[t["status"] == TrialStatus.COMPLETED.value]
    if "rtt_ms_median" not in t.columns:
        return t.iloc[0:0]
    return t[pd.to_numeric(t["rtt_ms_median"], errors="coerce").notna()]


def by_condition(table: pd.DataFrame) -> dict:
    """Per condition: trials with a summary and the median of each figure over them
    (``frames_dropped``: the total); and whether the round trip differs between conditions
    (Kruskal-Wallis over the trials' medians: by design it must not)."""
    t = _measured(table)
    out: dict = {"conditions": {}}
    for cond, g in t.groupby("condition"):
        row = {"trials": int(len(g)), **{f: _median(g[f]) for f in FIGURES if f != "frames_dropped"}}
        dropped = pd.to_numeric(g["frames_dropped"], errors="coerce").dropna()
        row["frames_dropped"] = int(dropped.sum()) if len(dropped) else None
        out["conditions"][cond] = row
    groups = [pd.to_numeric(g["rtt_ms_median"]).to_numpy() for _, g in t.groupby("condition")]
    if len(groups) >= 2 and all(len(g) >= 2 for g in groups) and np.ptp(np.concatenate(groups)) > 0:
        h, p = stats.kruskal(*groups)
        out["differ"] = {"test": "Kruskal-Wallis over the trials' median round trips", "H": float(h), "p": float(p)}
    return out


def above_limits(table: pd.DataFrame, limits: Requirements) -> list[dict]:
    """The participants above ``limits`` during the study (see the module docstring), with why."""
    out = []
    for pid, g in _measured(table).groupby("participant_id"):
        rtt, fps = _median(g["rtt_ms_p95"]), _median(g["fps_median"])
        why = []
        if rtt is not None and rtt > limits.max_rtt_ms:
            why.append(f"round trip {rtt:.0f} ms > {limits.max_rtt_ms:g} ms")
        if fps is not None and fps < limits.min_fps:
            why.append(f"frame rate {fps:.0f} < {limits.min_fps:g}")
        if why:
            out.append({"participant_id": int(pid), "trials": int(len(g)), "rtt_ms_p95": rtt, "fps_median": fps,
                        "why": why})
    return out


def analyze(table: pd.DataFrame, requirements: Requirements | None, excluded: bool = False) -> dict:
    """The latency part of the analysis of ``table`` (the analysed rows, before any exclusion)."""
    limits = requirements or Requirements()
    above = above_limits(table, limits)
    people = int(table["participant_id"].nunique()) if "participant_id" in table.columns else 0
    measured = int(_measured(table)["participant_id"].nunique()) if people else 0
    return {"limits": {"max_rtt_ms": limits.max_rtt_ms, "min_fps": limits.min_fps,
                       "source": "protocol" if requirements is not None else "defaults"},
            "participants": people, "measured": measured, **by_condition(table),
            "above_limits": above, "excluded": len(above) if excluded else 0}


def exclude(table: pd.DataFrame, result: dict) -> pd.DataFrame:
    """``table`` without the participants ``result`` (:func:`analyze`) found above the limits."""
    drop = {p["participant_id"] for p in result["above_limits"]}
    return table[~table["participant_id"].isin(drop)].reset_index(drop=True)


def sentence(result: dict) -> str:
    """How many participants were above the limits during the study, and what was done about it."""
    if "error" in result:
        return f"- Latency: {result['error']}."
    lim, above = result["limits"], result["above_limits"]
    where = "the protocol's" if lim["source"] == "protocol" else "the default"
    rule = (f"{where} limits (median over their trials of the 95th-percentile round trip at most "
            f"{lim['max_rtt_ms']:g} ms, median frame rate at least {lim['min_fps']:g})")
    if result["measured"] == 0:
        return f"- Latency: no trial carries the page's latency summary, so nobody could be checked against {rule}."
    if not above:
        return f"- Latency: all {result['measured']} participants with latency figures stayed within {rule}."
    names = "; ".join(f"P{p['participant_id']} ({', '.join(p['why'])})" for p in above)
    n = len(above)
    if result["excluded"]:
        return (f"- Latency: {n} of {result['participants']} participants were above {rule} during the study and "
                f"are excluded from every test above: {names}.")
    return (f"- Latency: {n} of {result['participants']} participants were above {rule} during the study: {names}. "
            "They are included; `hsc analyze --exclude-latency` leaves them out.")


def _ms(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f}"


def report_lines(result: dict | None) -> list[str]:
    """The latency table per condition (for :func:`studies.report.report`)."""
    if result and "error" in result:
        return [f"  latency: {result['error']}"]
    if not result or not result.get("conditions"):
        return []
    lines = ["  latency per condition (medians over trials of the page's summaries):",
             "  condition  trials  RTT ms  RTT p95  display ms  display p95   fps  dropped"]
    for c, v in result["conditions"].items():
        lines.append(f"  {c:<9}  {v['trials']:>6}  {_ms(v['rtt_ms_median']):>6}  {_ms(v['rtt_ms_p95']):>7}  "
                     f"{_ms(v['display_ms_median']):>10}  {_ms(v['display_ms_p95']):>11}  "
                     f"{_ms(v['fps_median']):>4}  {v['frames_dropped'] if v['frames_dropped'] is not None else 'n/a':>7}")
    d = result.get("differ")
    if d:
        lines.append(f"  round trip across conditions: {d['test']}, H = {d['H']:.2f}, p = {d['p']:.3f}")
    return [*lines, ""]

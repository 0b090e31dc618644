"""What latency does to the task: the same simulated study behind paths of several round trips
(``hsc simulate --rtt-ms 0,100,200``; docs/latency.md).

Each round trip is a study of its own (same seed, same participants, same trials), simulated
with the round trip added to every human's reaction delay (:func:`core.motor.delay_steps`).
Per round trip and condition the table gives the mean J_ratio, the mean theta_avg, the crashes
and the hybrid's advantage: the condition's mean J_ratio minus the hybrid's (positive: the
hybrid did better; 0 on the hybrid's own row).
"""

from __future__ import annotations

import pandas as pd

from records.store import Store

from .protocol import Protocol
from .results import analysis_table, trial_table
from .simulate import simulate_study


def parse_rtts(text: str) -> list[float]:
    """``"0,100,200"`` -> [0.0, 100.0, 200.0] (ms); each in [0, 1000], at most 10, distinct."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"--rtt-ms takes round trips in ms separated by commas, e.g. 0,100,200; found {text!r}") \
            from None
    if not values or len(values) > 10 or len(set(values)) != len(values) or not all(0 <= v <= 1000 for v in values):
        raise ValueError(f"--rtt-ms takes 1 to 10 distinct round trips in [0, 1000] ms, found {text!r}")
    return values


def condition_rows(table: pd.DataFrame, rtt_ms: float) -> list[dict]:
    """The table's rows of one round trip: per condition J_ratio, theta_avg, crashes, the hybrid's advantage."""
    t = table[table["status"] == "completed"]
    means = t.groupby("condition")["j_ratio"].apply(lambda s: pd.to_numeric(s, errors="coerce").mean())
    hybrid = means.get("hybrid")
    rows = []
    for cond, g in t.groupby("condition"):
        rows.append({"rtt_ms": rtt_ms, "condition": cond, "trials": int(len(g)), "j_ratio": float(means[cond]),
                     "theta_avg": float(pd.to_numeric(g["theta_avg"]).mean()),
                     "crashes": int(g["crashed"].astype(bool).sum()),
                     "hybrid_advantage": None if hybrid is None else float(means[cond] - hybrid)})
    return rows


def sweep(store: Store, protocol: Protocol, rtts_ms: list[float], name: str | None = None, **simulate) -> list[dict]:
    """Simulate ``protocol`` behind each round trip of ``rtts_ms``; the rows of the table."""
    rows = []
    base = name or f"simulated-{protocol.name}-seed{simulate.get('seed', 0)}"
    for rtt in rtts_ms:
        res = simulate_study(store, protocol, name=f"{base}-rtt{rtt:g}ms", transport=rtt / 1e3, **simulate)
        rows += [{**r, "study": res.study["id"]} for r in
                 condition_rows(analysis_table(trial_table(store, res.study["id"])), rtt)]
    return rows


def table_lines(rows: list[dict]) -> list[str]:
    """The table as text (the same as docs/latency.md's)."""
    head = f"{'RTT ms':>6}  {'condition':<9}  {'trials':>6}  {'J_ratio':>8}  {'theta_avg':>9}  {'crashes':>7}  " \
           f"{'hybrid advantage':>16}"
    out = [head, "-" * len(head)]
    for r in rows:
        adv = "" if r["hybrid_advantage"] is None else f"{r['hybrid_advantage']:+.3f}"
        out.append(f"{r['rtt_ms']:>6g}  {r['condition']:<9}  {r['trials']:>6}  {r['j_ratio']:>8.3f}  "
                   f"{r['theta_avg']:>9.2f}  {r['crashes']:>3}/{r['trials']:<3}  {adv:>16}")
    return out

"""The analysis of a study as text a researcher can paste: tables, then sentences.

``report(result)`` turns :func:`studies.results.analyze_study`'s dict into lines: the
per-condition table (n, mean, SD, median J_ratio, theta_avg, landed), the omnibus tests
(the paper's one-way ANOVA over trials, the repeated-measures ANOVA over participant means),
the pairwise tests (paired t, Holm, Hedges' g), authority against skill, the order check, and
one sentence per claim saying which test supports it at which level.
"""

from __future__ import annotations

from . import conditions
from .analysis import ALPHA
from .latency import report_lines as latency_lines
from .latency import sentence as latency_sentence


def _p(p) -> str:
    if p is None:
        return "p = n/a"
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def _num(v, spec: str = ".3f") -> str:
    return "n/a" if v is None else format(v, spec)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    line = lambda cells: "  " + "  ".join(c.rjust(w) if i else c.ljust(w)  # noqa: E731
                                           for i, (c, w) in enumerate(zip(cells, widths)))
    return [line(header), "  " + "  ".join("-" * w for w in widths), *map(line, rows)]


def report(res: dict) -> list[str]:
    """Lines of text for one analysis result (see the module docstring)."""
    s = res["study"]
    out = [f"study {s['id']} {s['name']!r} ({s['ordering']}): {s['participants']} participants, "
           f"{s['completed_trials']} completed trials (novices, practice excluded)", ""]
    conds = res.get("conditions", {})
    if "error" in conds:
        out += [f"  J_ratio by condition: {conds['error']}", ""]
        conds = {}
    out += _table(["condition", "trials", "J_ratio mean", "SD", "median", "theta_avg", "landed"],
                  [[c, str(v["trials"]), _num(v["j_ratio_mean"]), _num(v.get("j_ratio_sd")),
                    _num(v.get("j_ratio_median")), _num(v.get("theta_avg_mean"), ".2f"),
                    f"{v.get('landed_rate', 0):.0%}"] for c, v in conds.items()])
    out.append("")
    o, r = res.get("one_way_anova", {}), res.get("rm_anova", {})
    rows = []
    if "F" in o:
        rows.append(["one-way ANOVA over trials (the paper's)", f"F({o['df_between']}, {o['df_within']})",
                     f"{_num(o['F'], '.2f')}", _p(o["p"]), f"eta2 = {_num(o.get('eta2'))}"])
    if "F" in r:
        rows.append(["repeated-measures ANOVA, participant means", f"F({r['df_condition']}, {r['df_error']})",
                     f"{_num(r['F'], '.2f')}", f"{_p(r['p'])}, GG {_p(r.get('p_gg'))}",
                     f"eta2_G = {_num(r.get('ng2'))}"])
    if rows:
        out += _table(["test", "df", "F", "p", "effect size"], rows)
    for name, part in (("one-way ANOVA over trials", o), ("repeated-measures ANOVA of J_ratio", r)):
        if "error" in part:
            out.append(f"  {name}: {part['error']}")
    out.append("")
    pw = res.get("pairwise", [])
    if isinstance(pw, dict):
        out += [f"  pairwise tests: {pw.get('error', 'n/a')}", ""]
    elif pw:
        out += _table(["pair (paired t on participant means)", "mean a", "mean b", "t", "df", "p", "p Holm",
                       "Hedges' g"],
                      [[f"{x['a']} vs {x['b']}", _num(x["mean_a"]), _num(x["mean_b"]), _num(x["T"], ".2f"),
                        _num(x["dof"], ".0f"), _num(x["p"], ".4f"), _num(x["p_holm"], ".4f"),
                        _num(x["hedges_g"], ".2f")] for x in pw])
        out.append("")
    avs = res.get("authority_vs_skill", {})
    if "spearman_rho" in avs:
        out += [f"  authority vs skill (hybrid theta_avg vs manual J_ratio, {avs.get('n')} participants): "
                f"Spearman rho = {_num(avs['spearman_rho'], '.2f')}, {_p(avs['p'])}", ""]
    elif "error" in avs:
        out += [f"  authority vs skill: {avs['error']}", ""]
    oe = res.get("order_effect", {})
    if "F" in oe:
        means = ", ".join(f"block {int(b) + 1}: {m:.3f}" for b, m in oe.get("mean_by_block", {}).items())
        out.append(f"  order check (J_ratio by block position, rm-ANOVA): F({oe['df_block']}, {oe['df_error']}) = "
                   f"{_num(oe['F'], '.2f')}, {_p(oe['p'])}; means {means}")
        out.append("")
    elif "error" in oe:
        out += [f"  order check: {oe['error']}", ""]
    tlx = res.get("tlx_rm_anova")
    if tlx:
        means = ", ".join(f"{c}: {v['mean']:.1f} (SD {_num(v.get('sd'), '.1f')})"
                          for c, v in tlx.get("conditions", {}).items() if v.get("mean") is not None)
        if "F" in tlx:
            out.append(f"  raw NASA-TLX (rm-ANOVA over participant means): F({tlx['df_condition']}, {tlx['df_error']}) = "
                       f"{_num(tlx['F'], '.2f')}, {_p(tlx['p'])}, eta2_G = {_num(tlx.get('ng2'))}; means {means}")
        else:
            out.append(f"  raw NASA-TLX: {tlx.get('error', 'n/a')}; means {means or 'none'}")
        out.append("")
    out += latency_lines(res.get("latency"))
    out.append("What the tests support:")
    out += sentences(res)
    return out


def sentences(res: dict) -> list[str]:
    """One sentence per claim, saying which test supports it at which level (and the latency's)."""
    return _sentences(res) + ([latency_sentence(res["latency"])] if res.get("latency") else [])


def phrase(condition: str) -> str:
    """How a sentence names the condition (the registry's phrase; an unknown one by its name)."""
    try:
        return conditions.get(condition).phrase
    except KeyError:
        return condition


def _sentences(res: dict) -> list[str]:
    lines = []
    f = res.get("findings", {})
    for key in ("hybrid_vs_manual", "hybrid_vs_mda", "mda_vs_manual"):
        v = f.get(key)
        if not v or "trial_level" not in v:
            if v and "error" in v:
                lines.append(f"- {v['a']} against {v['b']}: not tested ({v['error']}).")
            continue
        a, b = phrase(v["a"]), phrase(v["b"])
        tl, pl = v["trial_level"], v.get("participant_level", {})
        direction = "lower" if v["lower"] else "higher"
        tl_sig = tl["p"] is not None and tl["p"] < ALPHA
        pl_sig = pl.get("p_holm") is not None and pl["p_holm"] < ALPHA
        text = (f"- J_ratio under {a} ({v['mean_a']:.3f}) is {direction} than under {b} ({v['mean_b']:.3f}): ")
        if not (tl_sig or pl_sig):
            text = f"- J_ratio under {a} ({v['mean_a']:.3f}) and under {b} ({v['mean_b']:.3f}): "
        if tl_sig and pl_sig:
            text += (f"supported over trials (one-way ANOVA, {_p(tl['p'])}) and within participants "
                     f"(paired t on means, Holm {_p(pl['p_holm'])}, Hedges' g = {pl['hedges_g']:.2f}).")
        elif tl_sig:
            text += (f"supported over trials only (one-way ANOVA, {_p(tl['p'])}); within participants the "
                     f"paired test on means does not reach {ALPHA} (Holm {_p(pl.get('p_holm'))}).")
        elif pl_sig:
            text += (f"supported within participants (Holm {_p(pl['p_holm'])}) but not over trials "
                     f"({_p(tl['p'])}).")
        else:
            text += (f"no test supports a difference (trials {_p(tl['p'])}, participants Holm "
                     f"{_p(pl.get('p_holm'))}).")
        lines.append(text)
    m = f.get("more_skill_more_authority")
    if m:
        rho, p, n = m["spearman_rho"], m["p"], m.get("n")
        if rho is None or p is None:
            lines.append(f"- Authority against skill: not tested ({m.get('error', 'no rank correlation')}).")
        elif p < ALPHA:
            trend = "more" if rho < 0 else "less"
            lines.append(f"- Participants who did better in manual control (lower J_ratio) got {trend} authority "
                         f"under the hybrid controller: Spearman rho = {rho:.2f} ({_p(p)}, n = {n}).")
        else:
            lines.append(f"- Authority against skill: no evidence of a relation between manual performance and "
                         f"authority under the hybrid controller (Spearman rho = {rho:.2f}, {_p(p)}, n = {n}; "
                         f"a relation is stated only at p < {ALPHA}).")
    oe = res.get("order_effect", {})
    if "F" in oe:
        found = oe["p"] is not None and oe["p"] < ALPHA
        lines.append(f"- Block order: {'an order effect' if found else 'no evidence of an order effect'} "
                     f"on J_ratio ({_p(oe['p'])}).")
    return lines

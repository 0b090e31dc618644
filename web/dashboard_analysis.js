// The analysis (GET /api/studies/<id>/analysis) as tables a researcher can paste into a
// spreadsheet or a paper: J_ratio by condition, the omnibus tests, the pairwise tests (Holm,
// Hedges' g), the order check, the raw NASA-TLX, then the sentences saying which test supports
// which claim (studies/report.py writes the same as text). A part that could not be computed
// says why in its place (p.why[data-part]). Pure DOM building, no HTML strings.

const fmt = (v, d = 3) => (v === null || v === undefined || Number.isNaN(v) ? "n/a" : Number(v).toFixed(d));
const pval = (p) => (p === null || p === undefined ? "n/a" : p < 0.001 ? "< 0.001" : Number(p).toFixed(3));

function node(tag, text, attrs = {}) {
  const n = document.createElement(tag);
  if (text !== undefined) n.textContent = text;
  for (const [k, v] of Object.entries(attrs)) n.setAttribute(k, v);
  return n;
}

/** A titled table; numeric columns (all but the first) right-aligned. */
function table(id, title, header, rows) {
  const t = node("table", undefined, { "data-table": id });
  const head = node("tr");
  header.forEach((h, i) => head.append(node("th", h, i ? { class: "n" } : {})));
  t.append(node("thead"));
  t.tHead.append(head);
  const body = node("tbody");
  for (const r of rows) {
    const tr = node("tr");
    r.forEach((c, i) => tr.append(node("td", String(c), i ? { class: "n" } : {})));
    body.append(tr);
  }
  t.append(body);
  return [node("h3", title), t];
}

export function analysisTables(a) {
  const out = [];
  const s = a.study;
  out.push(node("p", `Study ${s.id} "${s.name}" (${s.ordering}): ${s.participants} participant${s.participants === 1 ? "" : "s"}, ` +
    `${s.completed_trials} completed trials (novices, practice excluded).`));
  // Each part says why it is missing in its own place; the others are shown regardless.
  const why = (name, part) => { if (part && part.error) out.push(node("p", `${name}: ${part.error}.`, { class: "why", "data-part": name })); };
  const conds = Object.entries(a.conditions?.error ? {} : a.conditions || {});
  why("J_ratio by condition", a.conditions);
  if (conds.length) {
    out.push(...table("conditions", "J_ratio by condition", ["condition", "trials", "mean", "SD", "median", "θ_avg", "landed"],
      conds.map(([c, v]) => [c, v.trials, fmt(v.j_ratio_mean), fmt(v.j_ratio_sd), fmt(v.j_ratio_median),
        fmt(v.theta_avg_mean, 2), v.landed_rate === undefined ? "n/a" : `${Math.round(100 * v.landed_rate)} %`])));
  }
  const tests = [];
  const o = a.one_way_anova || {};
  const r = a.rm_anova || {};
  if ("F" in o) tests.push(["one-way ANOVA over trials (the paper's)", `${o.df_between}, ${o.df_within}`, fmt(o.F, 2), pval(o.p), "–", `η² = ${fmt(o.eta2)}`]);
  if ("F" in r) tests.push(["repeated-measures ANOVA, participant means", `${r.df_condition}, ${r.df_error}`, fmt(r.F, 2), pval(r.p), pval(r.p_gg), `η²G = ${fmt(r.ng2)}`]);
  if (tests.length) out.push(...table("omnibus", "Omnibus tests (J_ratio)", ["test", "df", "F", "p", "p (GG)", "effect size"], tests));
  why("One-way ANOVA", o);
  why("Repeated-measures ANOVA", r);
  const pw = Array.isArray(a.pairwise) ? a.pairwise : [];
  if (pw.length) {
    out.push(...table("pairwise", "Pairwise (paired t on participant means, Holm)", ["pair", "mean a", "mean b", "t", "df", "p", "p Holm", "Hedges' g"],
      pw.map((x) => [`${x.a} vs ${x.b}`, fmt(x.mean_a), fmt(x.mean_b), fmt(x.T, 2), fmt(x.dof, 0), pval(x.p), pval(x.p_holm), fmt(x.hedges_g, 2)])));
  } else why("Pairwise tests", a.pairwise);
  const avs = a.authority_vs_skill || {};
  if ("spearman_rho" in avs) {
    out.push(...table("authority", "Authority against skill (hybrid θ_avg vs manual J_ratio)", ["participants", "Spearman ρ", "p"],
      [[avs.n, fmt(avs.spearman_rho, 2), pval(avs.p)]]));
  } else why("Authority against skill", avs);
  const oe = a.order_effect || {};
  if ("F" in oe) {
    const blocks = Object.entries(oe.mean_by_block || {});
    out.push(...table("order", "Order check (J_ratio by block position, rm-ANOVA)", ["test", "df", "F", "p", ...blocks.map(([b]) => `block ${Number(b) + 1}`)],
      [["block position", `${oe.df_block}, ${oe.df_error}`, fmt(oe.F, 2), pval(oe.p), ...blocks.map(([, m]) => fmt(m))]]));
  } else why("Order check", oe);
  const tlx = a.tlx_rm_anova;
  if (tlx) {
    const rows = Object.entries(tlx.conditions || {}).map(([c, v]) => [c, v.n, fmt(v.mean, 1), fmt(v.sd, 1)]);
    if (rows.length) out.push(...table("tlx", "Raw NASA-TLX (0–100) by condition", ["condition", "participants", "mean", "SD"], rows));
    if ("F" in tlx) {
      out.push(...table("tlx-anova", "Raw NASA-TLX: repeated-measures ANOVA", ["test", "df", "F", "p", "p (GG)", "effect size"],
        [["rm-ANOVA, participant means", `${tlx.df_condition}, ${tlx.df_error}`, fmt(tlx.F, 2), pval(tlx.p), pval(tlx.p_gg), `η²G = ${fmt(tlx.ng2)}`]]));
    } else why("Raw NASA-TLX", tlx);
  }
  if ((a.sentences || []).length) {
    out.push(node("h3", "What the tests support"));
    const ul = node("ul", undefined, { id: "analysis-sentences" });
    for (const line of a.sentences) ul.append(node("li", line.replace(/^- /, "")));
    out.push(ul);
  }
  return out;
}

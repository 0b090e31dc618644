// The study checks itself, on the dashboard: the preflight (problems keep the public link
// closed, warnings do not), the texts as participants see them ({trials} etc. filled from the
// plan), and the progress towards the target (novices by status and by block order, the order
// the next novice gets). GET /api/studies/<id>/preflight, POST /api/preflight, GET .../progress.

import { api, node } from "./dashboard_api.js";

const PLURAL = (n, word) => `${n} ${word}${n === 1 ? "" : "s"}`;

function items(id, title, list) {
  const ul = node("ul", undefined, { id, class: id.endsWith("problems") ? "problems" : "warnings" });
  for (const p of list) {
    const li = node("li", undefined, { "data-key": p.key });
    li.append(node("code", p.key), ` ${p.message}`);
    ul.append(li);
  }
  return list.length ? [node("h4", title), ul] : [];
}

/** The texts as a participant sees them: the consent page and the end screen. */
function texts(res) {
  const d = node("details", undefined, { class: "texts-preview" });
  d.append(node("summary", "Texts as participants see them"));
  const c = res.texts.consent;
  if (c) {
    d.append(node("h4", `Consent page: ${c.title}`));
    d.append(node("div", c.text, { class: "text-preview", "data-text": "consent" }));
    d.append(node("p", `☐ ${c.checkbox}  [${c.agree}]  [${c.decline}]`, { class: "hint" }));
  } else d.append(node("p", "No consent page: visitors start at once.", { class: "hint" }));
  const e = res.texts.completion;
  d.append(node("h4", "End screen"));
  d.append(node("p", [e.text, e.code && `Completion code: ${e.code}`, e.redirect && `then to ${e.redirect}`]
    .filter(Boolean).join(" · ") || "(nothing: no code, text or redirect)", { "data-text": "completion" }));
  d.append(node("p", `Filled from the plan: ${Object.entries(res.numbers).map(([k, v]) => `{${k}} = ${v}`).join(", ")}.`, { class: "hint" }));
  return d;
}

/** A preflight result as nodes; ``draft``: a protocol not yet made into a study. */
export function preflightNodes(res, draft = false) {
  const n = res.problems.length;
  const head = n
    ? `${PLURAL(n, "problem")}: ${draft ? "a study made from this would keep its public link closed" : "the public link stays closed until they are fixed (make the study again with fixed texts: Create a study → Texts)"}.`
    : `No problems${res.warnings.length ? ` (${PLURAL(res.warnings.length, "warning")})` : ""}: the public link may open.`;
  return [node("p", head, { class: n ? "error" : "ok", "data-problems": String(n) }),
    ...items(draft ? "draft-problems" : "preflight-problems", "Problems", res.problems),
    ...items(draft ? "draft-warnings" : "preflight-warnings", "Warnings", res.warnings), texts(res)];
}

export async function loadPreflight(studyId) {
  return api(`/api/studies/${studyId}/preflight`);
}

/** The progress panel's content. */
export function progressNodes(p) {
  const out = [];
  const done = p.completed;
  if (p.target) {
    const bar = node("progress", undefined, { max: String(p.target), value: String(Math.min(done, p.target)) });
    out.push(node("p", `Target ${p.target} novices${p.target_per_order ? ` (${p.target_per_order} per block order)` : ""}: ` +
      `${done} completed, ${p.remaining} to go.`, { id: "progress-target" }), bar);
  } else out.push(node("p", `${done} novices completed (no target_participants in the protocol).`, { id: "progress-target" }));
  const st = node("table", undefined, { id: "progress-status" });
  st.append(node("tbody"));
  for (const [s, v] of Object.entries(p.by_status)) {
    const tr = node("tr", undefined, { "data-status": s });
    tr.append(node("td", s, { "data-status": s }), node("td", String(v), { class: "n" }));
    st.tBodies[0].append(tr);
  }
  out.push(node("h4", "Novices by status"), st);
  const next = p.next.order.join(" → ");
  const ot = node("table", undefined, { id: "progress-orders" });
  ot.append(node("thead"), node("tbody"));
  const h = node("tr");
  for (const t of ["block order", "active", "in progress", "completed"]) h.append(node("th", t));
  ot.tHead.append(h);
  for (const o of p.by_order) {
    const order = o.order.join(" → ");
    const tr = node("tr", undefined, order === next ? { class: "next", "data-next": "true" } : {});
    for (const v of [order, o.active, o.in_progress, o.completed]) tr.append(node("td", String(v)));
    ot.tBodies[0].append(tr);
  }
  out.push(node("h4", `Novices by block order (${p.ordering})`), ot);
  out.push(node("p", `The next novice (enrollment ${p.next.enrollment_index}) gets ${next}: ${p.next.rule}.`, { id: "progress-next" }));
  const others = Object.entries(p.other_roles);
  if (others.length) out.push(node("p", `Not counted: ${others.map(([r, n]) => PLURAL(n, r)).join(", ")}.`, { class: "hint" }));
  return out;
}

export async function loadProgress(studyId) {
  return api(`/api/studies/${studyId}/progress`);
}

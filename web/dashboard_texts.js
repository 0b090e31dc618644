// Texts without editing TOML on the server: the create form's consent and end-screen fields,
// filled from the chosen protocol file (or from a study, "Copy into a new study"), sent as
// overrides of POST /api/studies, and checked first with POST /api/preflight. A study's texts
// never change once made (its participants agreed to them): a fixed text is a new study.

import { $, api } from "./dashboard_api.js";
import { preflightNodes } from "./dashboard_checks.js";

const FIELDS = [
  ["text-consent-title", "consent", "title"], ["text-consent-text", "consent", "text"],
  ["text-consent-checkbox", "consent", "checkbox"], ["text-completion-code", "completion", "code"],
  ["text-completion-redirect", "completion", "redirect"], ["text-completion-text", "completion", "text"],
];
let base = {}; // the stored form of what the fields were filled from

/** Fill the fields from a protocol's stored form (its templates: {trials} stays {trials}). */
export function setTexts(protocol) {
  base = protocol || {};
  for (const [id, table, key] of FIELDS) $(id).value = base[table]?.[key] ?? "";
  $("draft-preflight").replaceChildren();
}

/** The overrides the fields make: a table whose fields differ from the protocol's (consent only with text and checkbox). */
export function textOverrides() {
  const out = {};
  for (const table of ["consent", "completion"]) {
    const mine = FIELDS.filter(([, t]) => t === table);
    const changed = mine.some(([id, , key]) => $(id).value !== (base[table]?.[key] ?? ""));
    if (!changed) continue;
    const values = Object.fromEntries(mine.map(([id, , key]) => [key, $(id).value]).filter(([, v]) => v !== ""));
    out[table] = { ...(base[table] || {}), ...values };
    for (const [id, , key] of mine) if ($(id).value === "") delete out[table][key];
  }
  if (out.consent && !(out.consent.text && out.consent.checkbox)) delete out.consent;
  return out;
}

/** The body of POST /api/studies (and, without the name, of POST /api/preflight) the form makes. */
export function studyBody(source) {
  const body = source.startsWith("study:") ? { copy_of: Number(source.slice(6)) } : { protocol: source };
  const overrides = textOverrides();
  if ($("study-ordering").value) body.ordering = $("study-ordering").value;
  if ($("study-trials").value) overrides.trials_per_condition = Number($("study-trials").value);
  if (Object.keys(overrides).length) body.overrides = overrides;
  return body;
}

export async function checkDraft(source) {
  const box = $("draft-preflight");
  try {
    box.replaceChildren(...preflightNodes(await api("/api/preflight", { method: "POST", body: studyBody(source) }), true));
  } catch (err) {
    box.replaceChildren(Object.assign(document.createElement("p"), { className: "error", textContent: err.message }));
  }
}

// The dashboard's results of a study: CSV exports and the codebook, the analysis with its
// figures, the expert model fitted from the study's demonstrations.

import { analysisTables } from "./dashboard_analysis.js";
import { $, api, status, token } from "./dashboard_api.js";

/** A table of the study as CSV (or the codebook as JSON), saved by the browser. */
export async function download(studyId, table) {
  try {
    const codebook = table === "codebook";
    const res = await api(codebook ? "/api/codebook" : `/api/studies/${studyId}/export?format=csv&table=${table}`, { raw: true });
    const blob = await res.blob();
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = codebook ? "codebook.json" : `study${studyId}-${table}.csv`;
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  } catch (err) { status(err.message, true); }
}

/** A figure, shown only once it exists (a study without completed trials has none: no broken image). */
async function figure(studyId, name) {
  const img = $(name);
  img.hidden = true;
  const res = await fetch(`/api/studies/${studyId}/figures/${name}.png`, { headers: { Authorization: `Bearer ${token()}` } });
  if (!res.ok) return false;
  img.src = URL.createObjectURL(await res.blob());
  img.hidden = false;
  return true;
}

/** The study's analysis tables and its figures 5 and 6. */
export async function analyze(studyId) {
  try {
    const a = await api(`/api/studies/${studyId}/analysis`);
    $("analysis").replaceChildren(...analysisTables(a));
    const shown = await Promise.all([figure(studyId, "fig5"), figure(studyId, "fig6")]);
    status(shown.every(Boolean) ? "Analysis done." : "Analysis done (no figures yet: the study has no completed trials).");
  } catch (err) { status(err.message, true); }
}

/** Fit the study's expert model from its expert demonstrations. */
export async function fitExpert(studyId) {
  try {
    const row = await api(`/api/studies/${studyId}/expert/fit`, { method: "POST", body: {} });
    status(`Fitted expert model version ${row.version} from ${row.model.source.demos} demonstrations.`);
  } catch (err) { status(err.message, true); }
}

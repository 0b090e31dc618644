// The dashboard's trial table: trials numbered as participants saw them (scored trials from 1,
// practice as P1, P2, ... - the server's `number`), filterable by participant and condition.

import { $, cell, fill, num } from "./dashboard_api.js";

let rows = [];
let onOpen = () => {}; // a click on a trial: the trial view (dashboard_trial.js)

function options(id, values, label) {
  const sel = $(id);
  const keep = sel.value;
  sel.replaceChildren(new Option(`every ${label}`, ""), ...values.map((v) => new Option(String(v), String(v))));
  sel.value = values.map(String).includes(keep) ? keep : "";
}

function render() {
  const pid = $("trial-participant").value;
  const cond = $("trial-condition").value;
  const shown = rows.filter((t) => (!pid || String(t.participant_id) === pid) && (!cond || t.condition === cond));
  fill("trials", shown, (tr, t) => {
    cell(tr, t.id); cell(tr, t.participant_id);
    cell(tr, t.practice ? `P${t.number}` : t.number).title = t.practice ? `practice trial ${t.number} (not scored)` : `trial ${t.number}`;
    cell(tr, t.condition); cell(tr, t.attempt); cell(tr, t.status);
    cell(tr, num(t.j_ratio)); cell(tr, num(t.theta_avg, 2)); cell(tr, t.landed === null ? "–" : t.landed ? "yes" : "no");
    tr.dataset.status = t.status;
    tr.dataset.participant = t.participant_id;
    tr.dataset.condition = t.condition;
    tr.dataset.id = t.id;
    if (t.practice) tr.classList.add("practice");
    tr.addEventListener("click", () => onOpen(t));
  });
  $("trial-count").textContent = `${shown.length} of ${rows.length} trial attempts`;
}

/** Show `trials` (GET /api/studies/{id}/trials); `open(trial)` is called when a row is clicked. */
export function showTrials(trials, open) {
  rows = trials;
  if (open) onOpen = open;
  options("trial-participant", [...new Set(trials.map((t) => t.participant_id))], "participant");
  options("trial-condition", [...new Set(trials.map((t) => t.condition))], "condition");
  render();
}

$("trial-participant").addEventListener("change", render);
$("trial-condition").addEventListener("change", render);

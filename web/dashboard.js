// Experimenter dashboard: plain ES module, talks to the REST API with the Bearer token kept
// in sessionStorage (gone when the tab closes). Live sessions are polled every second.

import { indicator } from "./authority.js";
import { $, TOKEN_KEY, api, button, cell, fill, num, setUnauthorised, status, token } from "./dashboard_api.js";
import { loadPreflight, loadProgress, preflightNodes, progressNodes } from "./dashboard_checks.js";
import { loadMonitor } from "./dashboard_monitor.js";
import { analyze, download, fitExpert } from "./dashboard_results.js";
import { checkDraft, setTexts, studyBody } from "./dashboard_texts.js";
import { showTrials } from "./dashboard_trials.js";
import { showTrial } from "./dashboard_trial.js";

let studyId = null;
let pollTimer = null;
let studies = []; // the last GET /api/studies
let protocols = []; // the last GET /api/protocols (the good ones)
let preflight = null; // the selected study's

// -- login ---------------------------------------------------------------------------------------
function logout(message = "") {
  sessionStorage.removeItem(TOKEN_KEY);
  clearInterval(pollTimer);
  $("app").classList.add("hidden");
  $("logout").classList.add("hidden");
  $("login").classList.remove("hidden");
  $("login-error").textContent = message;
}

async function login(tok) {
  sessionStorage.setItem(TOKEN_KEY, tok);
  try {
    await api("/api/studies");
  } catch (err) {
    if (err.message !== "unauthorised") $("login-error").textContent = err.message;
    return;
  }
  $("login").classList.add("hidden");
  $("app").classList.remove("hidden");
  $("logout").classList.remove("hidden");
  await Promise.all([loadProtocols(), loadStudies(), loadMonitor()]);
  let polls = 0;
  pollTimer = setInterval(() => {
    refreshLive().catch((e) => status(e.message, true));
    if (++polls % 60 === 0) loadMonitor(); // a monitor link expires after 10 minutes: keep a fresh one
  }, 1000);
}

// -- studies -------------------------------------------------------------------------------------
/** Protocol files: the good ones to choose from, each bad one with its error (file, line, column). */
async function loadProtocols() {
  const protos = await api("/api/protocols");
  const good = protocols = protos.filter((p) => !p.error);
  $("study-protocol").replaceChildren(...good.map((p) => new Option(`${p.file} (${p.ordering})`, p.file)));
  chooseProtocol();
  $("protocol-errors").replaceChildren(...protos.filter((p) => p.error).map((p) => {
    const li = document.createElement("li");
    li.dataset.file = p.file;
    li.textContent = `${p.file}.toml cannot be used${p.line ? ` (line ${p.line}, column ${p.column})` : ""}: ${p.error}`;
    return li;
  }));
}

/** The create form's texts follow the protocol chosen (a file, or the study copied). */
function chooseProtocol() {
  const v = $("study-protocol").value;
  const copied = v.startsWith("study:") ? studies.find((s) => `study:${s.id}` === v)?.protocol ?? null : null;
  if (!v.startsWith("study:")) $("study-protocol").querySelector("option[data-copy]")?.remove();
  setTexts(copied || protocols.find((p) => p.file === v));
}

/** "Copy into a new study": the form takes the selected study's protocol, to change its texts. */
function copyStudy() {
  const s = studies.find((x) => x.id === studyId);
  $("study-protocol").querySelector("option[data-copy]")?.remove();
  const opt = new Option(`copy of study ${s.id} (${s.name})`, `study:${s.id}`);
  opt.dataset.copy = "true";
  $("study-protocol").append(opt);
  $("study-protocol").value = opt.value;
  $("study-name").value = `${s.name}-2`;
  chooseProtocol();
  $("texts-edit").open = true;
  $("create-form").scrollIntoView();
  status(`The form holds study ${s.id}'s protocol: change its texts, check them, and create the new study.`);
}

async function loadStudies() {
  studies = await api("/api/studies");
  fill("studies", studies, (tr, s) => {
    cell(tr, s.id); cell(tr, s.name); cell(tr, s.protocol.ordering ?? s.protocol.order); cell(tr, (s.protocol.conditions || []).join(", "));
    tr.dataset.id = s.id;
    if (s.id === studyId) tr.classList.add("selected");
    tr.addEventListener("click", () => selectStudy(s.id, s.name));
  });
  if (studyId === null && studies.length) await selectStudy(studies[studies.length - 1].id, studies[studies.length - 1].name);
}

async function selectStudy(id, name) {
  studyId = id;
  $("current-name").textContent = `${id} · ${name}`;
  for (const tr of $("studies").querySelectorAll("tbody tr")) tr.classList.toggle("selected", Number(tr.dataset.id) === id);
  $("analysis").replaceChildren();
  for (const f of ["fig5", "fig6"]) { $(f).hidden = true; $(f).removeAttribute("src"); }
  status("");
  preflight = null;
  $("preflight").replaceChildren();
  await refreshStudy();
  preflight = { ...(await loadPreflight(id)), study: id };
  $("preflight").replaceChildren(...preflightNodes(preflight));
  showLink(studies.find((s) => s.id === studyId));
}

async function createStudy(ev) {
  ev.preventDefault();
  const body = { name: $("study-name").value.trim(), ...studyBody($("study-protocol").value) };
  try {
    const s = await api("/api/studies", { method: "POST", body });
    status(`Created study ${s.id} (${s.name}).`);
    studyId = null;
    await loadStudies();
    await selectStudy(s.id, s.name);
  } catch (err) { status(err.message, true); }
}

// -- participants, trials, sessions ------------------------------------------------------------
async function copy(text) {
  try { await navigator.clipboard.writeText(text); status(`Copied ${text}`); } catch { status(`Link: ${text}`); }
}

const shown = {}; // what each polled table shows now (JSON): unchanged data is not drawn again

/** Whether ``data`` differs from what ``key`` shows (and remember it): a row under the pointer stays put. */
function changed(key, data) {
  const text = JSON.stringify([studyId, data]);
  if (shown[key] === text) return false;
  shown[key] = text;
  return true;
}

let refreshing = null; // one refresh of a study at a time: a slow one is not overtaken by the next poll
async function refreshStudy() {
  if (studyId === null) return;
  if (refreshing?.id !== studyId) {
    const mine = { id: studyId };
    mine.done = drawStudy(studyId).finally(() => { if (refreshing === mine) refreshing = null; });
    refreshing = mine;
  }
  return refreshing.done;
}

async function drawStudy(id) {
  const [people, trials, progress] = await Promise.all([api(`/api/studies/${id}/participants`),
    api(`/api/studies/${id}/trials`), loadProgress(id)]);
  if (id !== studyId) return; // another study was selected meanwhile
  showLink(studies.find((s) => s.id === studyId));
  if (changed("trials", trials)) showTrials(trials, openTrial);
  if (changed("progress", progress)) $("progress").replaceChildren(...progressNodes(progress));
  const screened = people.filter((p) => p.status === "screened_out").length; // failed the device check
  $("screened-out").textContent = screened ? `${screened} screened out by the device check` : "";
  if (!changed("participants", people)) return;
  fill("participants", people, (tr, p) => {
    cell(tr, p.id); cell(tr, p.role);
    cell(tr, p.status).dataset.status = p.status;
    cell(tr, p.external_id); cell(tr, p.order.join(" → "));
    cell(tr, p.planned_trials ? `${p.completed_trials} / ${p.planned_trials}` : "–");
    const link = document.createElement("a");
    link.href = p.url; link.textContent = "open"; link.target = "_blank";
    cell(tr, "").appendChild(link);
    const actions = cell(tr, "");
    actions.append(button("Copy link", "copy", () => copy(p.url)));
    if (p.status !== "withdrawn") actions.append(button("Withdraw", "withdraw", () => withdraw(p)));
    actions.append(button("Delete", "delete danger", () => deleteParticipant(p)));
    tr.dataset.token = p.token;
    tr.dataset.status = p.status;
    tr.dataset.role = p.role;
  });
}

/** The trial view: the guard's evidence of one trial (web/dashboard_trial.js). */
async function openTrial(t) {
  $("trial-view").classList.remove("hidden");
  try { await showTrial($("trial-evidence"), t, token()); } catch (err) { status(err.message, true); }
}

async function refreshLive() {
  const sessions = await api("/api/sessions");
  const mine = studyId === null ? sessions : sessions.filter((s) => s.study_id === studyId);
  fill("sessions", mine, (tr, s) => {
    cell(tr, s.participant_id); cell(tr, s.state);
    cell(tr, s.trial_index === null ? "–" : `${s.trial_index + 1} / ${s.total}`); cell(tr, s.condition); cell(tr, num(s.theta, 2));
    indicatorCell(tr, s);
    cell(tr, num(s.rtt_ms, 0)).dataset.rtt = String(s.rtt_ms ?? ""); // the page's path (docs/latency.md)
    cell(tr, num(s.fps, 0));
    tr.dataset.participant = s.participant_id;
  });
  await refreshStudy();
}

/** The participant's authority indicator as their page shows it (/static/authority.json, the condition registry). */
function indicatorCell(tr, s) {
  const td = cell(tr, "–");
  if (!s.condition || s.theta === null || s.theta === undefined) return;
  const ind = indicator(s.condition, Number(s.theta));
  if (!ind.show) { td.textContent = "no indicator"; return; }
  const swatch = document.createElement("span");
  swatch.className = "swatch";
  swatch.style.background = ind.color;
  td.replaceChildren(swatch, ` ${ind.label}`);
  td.dataset.color = ind.color;
  td.dataset.label = ind.label;
}

async function enroll() {
  try {
    const p = await api(`/api/studies/${studyId}/participants`, { method: "POST", body: { role: $("enroll-role").value } });
    status(`Enrolled participant ${p.id} (${p.role}), order ${p.order.join(" → ")}.`);
    await refreshStudy();
  } catch (err) { status(err.message, true); }
}

/** The participant's flow as a pilot (stored as one, left out of balancing and analysis), in a new tab. */
async function preview() {
  const tab = window.open("", "_blank"); // opened in the click, so that no popup blocker stops it
  try {
    const p = await api(`/api/studies/${studyId}/participants`, { method: "POST", body: { role: "pilot" } });
    if (tab) tab.location = p.url;
    status(`Previewing as pilot ${p.id} in a new tab (not counted, not analysed): ${p.url}`);
    await refreshStudy();
  } catch (err) { if (tab) tab.close(); status(err.message, true); }
}

// -- the public link, withdrawal, deletion ---------------------------------------------------------
function showLink(s) {
  if (!s) return;
  const link = s.link || {};
  $("link-url").textContent = link.url ? `${link.url}${link.open ? "" : " (closed)"}` : "not opened yet";
  $("link-url").dataset.open = String(Boolean(link.open));
  $("link-toggle").textContent = link.open ? "Close the public link" : "Open the public link";
  const blocked = !link.open && Boolean(preflight?.problems.length) && preflight.study === s.id;
  $("link-toggle").disabled = blocked; // the server refuses it too (409)
  $("link-blocked").classList.toggle("hidden", !blocked);
  $("link-copy").classList.toggle("hidden", !link.url);
  $("declines").textContent = s.declines ? `${s.declines} declined consent` : "";
  $("delete-study").disabled = Boolean(s.is_default);
}

async function toggleLink() {
  const s = studies.find((x) => x.id === studyId);
  try {
    const link = await api(`/api/studies/${studyId}/link`, { method: "POST", body: { open: !s.link?.open } });
    s.link = link;
    showLink(s);
    status(link.open ? `The public link is open: ${link.url}` : "The public link is closed: only those enrolled can come back.");
  } catch (err) {
    if (err.status === 409 && err.body?.problems) { // the preflight found problems since: show them
      preflight = { ...preflight, problems: err.body.problems };
      $("preflight").replaceChildren(...preflightNodes(preflight));
    }
    status(err.message, true);
  }
}

async function withdraw(p) {
  if (!window.confirm(`Withdraw participant ${p.id}? Their data are kept, their link stops running trials.`)) return;
  try {
    await api(`/api/participants/${p.id}/withdraw`, { method: "POST", body: { reason: "withdrawn from the dashboard" } });
    status(`Participant ${p.id} withdrawn.`);
    await refreshStudy();
  } catch (err) { status(err.message, true); }
}

async function deleteParticipant(p) {
  if (!window.confirm(`Delete participant ${p.id} and ALL their data (trials, ticks, answers, events)? This cannot be undone.`)) return;
  try {
    const audit = await api(`/api/participants/${p.id}`, { method: "DELETE", body: { reason: "deleted from the dashboard" } });
    status(`Participant ${p.id} deleted (${audit.detail.trials} trials, ${audit.detail.answers} answers erased; audit row ${audit.id}).`);
    await refreshStudy();
  } catch (err) { status(err.message, true); }
}

async function deleteStudy() {
  const s = studies.find((x) => x.id === studyId);
  if (!window.confirm(`Delete study ${s.id} "${s.name}" and ALL data of its participants? This cannot be undone.`)) return;
  try {
    const audit = await api(`/api/studies/${studyId}`, { method: "DELETE", body: { reason: "deleted from the dashboard" } });
    studyId = null;
    await loadStudies();
    const n = audit.detail.participants;
    status(`Study ${s.id} deleted (${n} participant${n === 1 ? "" : "s"} erased; audit row ${audit.id}).`);
  } catch (err) { status(err.message, true); }
}

// -- wiring --------------------------------------------------------------------------------------
$("login-form").addEventListener("submit", (ev) => { ev.preventDefault(); login($("token").value.trim()); });
$("logout").addEventListener("click", () => logout());
$("create-form").addEventListener("submit", createStudy);
$("enroll").addEventListener("click", enroll);
for (const [id, table] of [["export-csv", "trials"], ["export-ticks", "ticks"], ["export-questionnaires", "questionnaires"],
  ["export-participants", "participants"], ["export-codebook", "codebook"]]) {
  $(id).addEventListener("click", () => download(studyId, table));
}
$("link-toggle").addEventListener("click", toggleLink);
$("link-copy").addEventListener("click", () => { const s = studies.find((x) => x.id === studyId); if (s?.link?.url) copy(s.link.url); });
$("delete-study").addEventListener("click", deleteStudy);
$("preview").addEventListener("click", preview);
$("copy-study").addEventListener("click", copyStudy);
$("study-protocol").addEventListener("change", chooseProtocol);
$("check-texts").addEventListener("click", () => checkDraft($("study-protocol").value));
$("analyze").addEventListener("click", () => analyze(studyId));
$("fit-expert").addEventListener("click", () => fitExpert(studyId));
setUnauthorised(logout);
if (token()) login(token());

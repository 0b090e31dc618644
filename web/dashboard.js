// Experimenter dashboard: plain ES module, talks to the REST API with the Bearer token kept
// in sessionStorage (gone when the tab closes). Live sessions are polled every second.

import { indicator } from "./authority.js";
import { analysisTables } from "./dashboard_analysis.js";
import { showTrial } from "./dashboard_trial.js";

const TOKEN_KEY = "hsc.admin";
const $ = (id) => document.getElementById(id);
let studyId = null;
let pollTimer = null;
let studies = []; // the last GET /api/studies

function token() { return sessionStorage.getItem(TOKEN_KEY); }

async function api(path, { method = "GET", body, raw = false } = {}) {
  const res = await fetch(path, {
    method,
    headers: { Authorization: `Bearer ${token()}`, ...(body ? { "Content-Type": "application/json" } : {}) },
    body: body ? JSON.stringify(body) : undefined,
  });
  if (res.status === 401) { logout("The token was refused: log in again."); throw new Error("unauthorised"); }
  if (!res.ok) {
    let detail = res.statusText;
    try { const j = await res.json(); detail = typeof j.detail === "string" ? j.detail : JSON.stringify(j.detail); } catch { /* not JSON */ }
    throw new Error(`${method} ${path}: ${res.status} ${detail}`);
  }
  return raw ? res : res.status === 204 ? null : res.json();
}

function status(text, isError = false) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("error", isError);
}

function cell(row, text) {
  const td = document.createElement("td");
  td.textContent = text ?? "–";
  row.appendChild(td);
  return td;
}

function fill(tableId, items, render) {
  const tbody = $(tableId).querySelector("tbody");
  tbody.replaceChildren(...items.map((item) => { const tr = document.createElement("tr"); render(tr, item); return tr; }));
}

const num = (v, d = 3) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));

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

async function loadMonitor() {
  try {
    const m = await api("/api/monitor");
    if (m && m.url) { $("monitor-link").href = m.url; $("monitor-link").classList.remove("hidden"); }
  } catch { /* no monitor on this server: no link */ }
}

// -- studies -------------------------------------------------------------------------------------
/** Protocol files: the good ones to choose from, each bad one with its error (file, line, column). */
async function loadProtocols() {
  const protos = await api("/api/protocols");
  const good = protos.filter((p) => !p.error);
  $("study-protocol").replaceChildren(...good.map((p) => new Option(`${p.file} (${p.ordering})`, p.file)));
  $("protocol-errors").replaceChildren(...protos.filter((p) => p.error).map((p) => {
    const li = document.createElement("li");
    li.dataset.file = p.file;
    li.textContent = `${p.file}.toml cannot be used${p.line ? ` (line ${p.line}, column ${p.column})` : ""}: ${p.error}`;
    return li;
  }));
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
  await refreshStudy();
}

async function createStudy(ev) {
  ev.preventDefault();
  const body = { name: $("study-name").value.trim(), protocol: $("study-protocol").value };
  if ($("study-ordering").value) body.ordering = $("study-ordering").value;
  if ($("study-trials").value) body.overrides = { trials_per_condition: Number($("study-trials").value) };
  try {
    const s = await api("/api/studies", { method: "POST", body });
    status(`Created study ${s.id} (${s.name}).`);
    studyId = null;
    await loadStudies();
    await selectStudy(s.id, s.name);
  } catch (err) { status(err.message, true); }
}

// -- participants, trials, sessions ------------------------------------------------------------
function button(text, className, onClick) {
  const b = document.createElement("button");
  b.type = "button"; b.textContent = text; b.className = className;
  b.addEventListener("click", onClick);
  return b;
}

async function copy(text) {
  try { await navigator.clipboard.writeText(text); status(`Copied ${text}`); } catch { status(`Link: ${text}`); }
}

async function refreshStudy() {
  if (studyId === null) return;
  const [people, trials] = await Promise.all([api(`/api/studies/${studyId}/participants`), api(`/api/studies/${studyId}/trials`)]);
  showLink(studies.find((s) => s.id === studyId));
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
  });
  fill("trials", trials, (tr, t) => {
    cell(tr, t.id); cell(tr, t.participant_id); cell(tr, t.index + 1); cell(tr, t.condition); cell(tr, t.status);
    cell(tr, num(t.j_ratio)); cell(tr, num(t.theta_avg, 2)); cell(tr, t.landed === null ? "–" : t.landed ? "yes" : "no");
    tr.dataset.status = t.status;
    tr.dataset.id = t.id;
    tr.dataset.condition = t.condition;
    tr.addEventListener("click", () => openTrial(t));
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
    tr.dataset.participant = s.participant_id;
  });
  await refreshStudy();
}

/** The participant's authority indicator as their page shows it (web/authority.json). */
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

// -- the public link, withdrawal, deletion ---------------------------------------------------------
function showLink(s) {
  if (!s) return;
  const link = s.link || {};
  $("link-url").textContent = link.url ? `${link.url}${link.open ? "" : " (closed)"}` : "not opened yet";
  $("link-url").dataset.open = String(Boolean(link.open));
  $("link-toggle").textContent = link.open ? "Close the public link" : "Open the public link";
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
  } catch (err) { status(err.message, true); }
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

// -- export, analysis, expert --------------------------------------------------------------------
async function download(table) {
  try {
    const res = await api(`/api/studies/${studyId}/export?format=csv&table=${table}`, { raw: true });
    const blob = await res.blob();
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = `study${studyId}-${table}.csv`;
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  } catch (err) { status(err.message, true); }
}

/** A figure, shown only once it exists (a study without completed trials has none: no broken image). */
async function figure(name) {
  const img = $(name);
  img.hidden = true;
  const res = await fetch(`/api/studies/${studyId}/figures/${name}.png`, { headers: { Authorization: `Bearer ${token()}` } });
  if (!res.ok) return false;
  img.src = URL.createObjectURL(await res.blob());
  img.hidden = false;
  return true;
}

async function analyze() {
  try {
    const a = await api(`/api/studies/${studyId}/analysis`);
    $("analysis").replaceChildren(...analysisTables(a));
    const shown = await Promise.all([figure("fig5"), figure("fig6")]);
    status(shown.every(Boolean) ? "Analysis done." : "Analysis done (no figures yet: the study has no completed trials).");
  } catch (err) { status(err.message, true); }
}

async function fitExpert() {
  try {
    const row = await api(`/api/studies/${studyId}/expert/fit`, { method: "POST", body: {} });
    status(`Fitted expert model version ${row.version} from ${row.model.source.demos} demonstrations.`);
  } catch (err) { status(err.message, true); }
}

// -- wiring --------------------------------------------------------------------------------------
$("login-form").addEventListener("submit", (ev) => { ev.preventDefault(); login($("token").value.trim()); });
$("logout").addEventListener("click", () => logout());
$("create-form").addEventListener("submit", createStudy);
$("enroll").addEventListener("click", enroll);
$("export-csv").addEventListener("click", () => download("trials"));
$("export-ticks").addEventListener("click", () => download("ticks"));
$("export-questionnaires").addEventListener("click", () => download("questionnaires"));
$("export-participants").addEventListener("click", () => download("participants"));
$("link-toggle").addEventListener("click", toggleLink);
$("link-copy").addEventListener("click", () => { const s = studies.find((x) => x.id === studyId); if (s?.link?.url) copy(s.link.url); });
$("delete-study").addEventListener("click", deleteStudy);
$("analyze").addEventListener("click", analyze);
$("fit-expert").addEventListener("click", fitExpert);
if (token()) login(token());

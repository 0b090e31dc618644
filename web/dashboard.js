// Experimenter dashboard: plain ES module, talks to the REST API with the Bearer token kept
// in sessionStorage (gone when the tab closes). Live sessions are polled every second.

import { indicator } from "./authority.js";

const TOKEN_KEY = "hsc.admin";
const $ = (id) => document.getElementById(id);
let studyId = null;
let pollTimer = null;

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
async function loadProtocols() {
  const protos = await api("/api/protocols");
  $("study-protocol").replaceChildren(...protos.map((p) => new Option(`${p.name} (${p.ordering})`, p.name)));
}

async function loadStudies() {
  const studies = await api("/api/studies");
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
  $("analysis").textContent = "";
  $("fig5").removeAttribute("src"); $("fig6").removeAttribute("src");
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
async function refreshStudy() {
  if (studyId === null) return;
  const [people, trials] = await Promise.all([api(`/api/studies/${studyId}/participants`), api(`/api/studies/${studyId}/trials`)]);
  fill("participants", people, (tr, p) => {
    cell(tr, p.id); cell(tr, p.role + (p.withdrawn_at ? " (withdrawn)" : "")); cell(tr, p.order.join(" → "));
    const link = document.createElement("a");
    link.href = p.url; link.textContent = "open"; link.target = "_blank";
    cell(tr, "").appendChild(link);
    const copy = document.createElement("button");
    copy.type = "button"; copy.textContent = "Copy link"; copy.className = "copy";
    copy.addEventListener("click", async () => {
      try { await navigator.clipboard.writeText(p.url); status(`Copied ${p.url}`); } catch { status(`Link: ${p.url}`); }
    });
    cell(tr, "").appendChild(copy);
    tr.dataset.token = p.token;
  });
  fill("trials", trials, (tr, t) => {
    cell(tr, t.id); cell(tr, t.participant_id); cell(tr, t.index); cell(tr, t.condition); cell(tr, t.status);
    cell(tr, num(t.j_ratio)); cell(tr, num(t.theta_avg, 2)); cell(tr, t.landed === null ? "–" : t.landed ? "yes" : "no");
    tr.dataset.status = t.status;
  });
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

// -- export, analysis, expert --------------------------------------------------------------------
async function download(ticks) {
  try {
    const res = await api(`/api/studies/${studyId}/export?format=csv&ticks=${ticks ? 1 : 0}`, { raw: true });
    const blob = await res.blob();
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = `study${studyId}-${ticks ? "ticks" : "trials"}.csv`;
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  } catch (err) { status(err.message, true); }
}

async function figure(name) {
  const res = await api(`/api/studies/${studyId}/figures/${name}.png`, { raw: true });
  $(name).src = URL.createObjectURL(await res.blob());
}

async function analyze() {
  try {
    const a = await api(`/api/studies/${studyId}/analysis`);
    $("analysis").textContent = JSON.stringify(a, null, 2);
    await Promise.all([figure("fig5"), figure("fig6")]);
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
$("export-csv").addEventListener("click", () => download(false));
$("export-ticks").addEventListener("click", () => download(true));
$("analyze").addEventListener("click", analyze);
$("fit-expert").addEventListener("click", fitExpert);
if (token()) login(token());

// What the dashboard's modules share: the REST call with the experimenter token (kept in
// sessionStorage), the status line, and small DOM builders. No state but the token.

export const TOKEN_KEY = "hsc.admin";
export const $ = (id) => document.getElementById(id);

export function token() { return sessionStorage.getItem(TOKEN_KEY); }

let onUnauthorised = () => {};
/** What a refused token does (dashboard.js: log out). */
export function setUnauthorised(fn) { onUnauthorised = fn; }

/** A REST call; a refusal throws an Error whose message is the server's `detail` (and `.body` the JSON). */
export async function api(path, { method = "GET", body, raw = false } = {}) {
  const res = await fetch(path, {
    method,
    headers: { Authorization: `Bearer ${token()}`, ...(body ? { "Content-Type": "application/json" } : {}) },
    body: body ? JSON.stringify(body) : undefined,
  });
  if (res.status === 401) { onUnauthorised("The token was refused: log in again."); throw new Error("unauthorised"); }
  if (!res.ok) {
    let detail = res.statusText;
    let json = null;
    try { json = await res.json(); detail = typeof json.detail === "string" ? json.detail : JSON.stringify(json.detail); } catch { /* not JSON */ }
    const err = new Error(`${method} ${path}: ${res.status} ${detail}`);
    err.status = res.status;
    err.body = json;
    throw err;
  }
  return raw ? res : res.status === 204 ? null : res.json();
}

export function status(text, isError = false) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("error", isError);
}

export function node(tag, text, attrs = {}) {
  const n = document.createElement(tag);
  if (text !== undefined && text !== null) n.textContent = text;
  for (const [k, v] of Object.entries(attrs)) n.setAttribute(k, v);
  return n;
}

export function cell(row, text) {
  const td = document.createElement("td");
  td.textContent = text ?? "–";
  row.appendChild(td);
  return td;
}

export function fill(tableId, items, render) {
  const tbody = $(tableId).querySelector("tbody");
  tbody.replaceChildren(...items.map((item) => { const tr = document.createElement("tr"); render(tr, item); return tr; }));
}

export function button(text, className, onClick) {
  const b = document.createElement("button");
  b.type = "button"; b.textContent = text; b.className = className;
  b.addEventListener("click", onClick);
  return b;
}

export const num = (v, d = 3) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));

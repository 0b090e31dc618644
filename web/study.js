// The public study link's page (/s/<slug>): the information and consent text, a required
// checkbox, start and decline (docs/participant.md). The panel's URL parameters (e.g.
// PROLIFIC_PID) are forwarded to the server with the consent; the server enrolls and the page
// goes on to the participant page. Text formatting: paragraphs (blank lines), "- " list
// items, **bold** — built as DOM nodes, never as HTML. A touch-only device sees the device
// gate instead of the consent (device_gate.js) and is not enrolled.

import { GATE, keyOrPad, touchOnly } from "./device_gate.js";

const $ = (id) => document.getElementById(id);
const base = location.pathname.replace(/\/+$/, "");
// The public link enrolls on consent; a participant's own link (/p/<token>, enrolled by hand)
// answers its consent page.
const lab = base.startsWith("/p/");
const paths = lab
  ? { info: "consent", agree: "consent", decline: "consent" }
  : { info: "info", agree: "enroll", decline: "decline" };

/** "**bold** and plain" -> nodes. */
function inline(text) {
  const out = [];
  text.split(/(\*\*[^*]+\*\*)/).forEach((part) => {
    if (/^\*\*[^*]+\*\*$/.test(part)) {
      const b = document.createElement("strong");
      b.textContent = part.slice(2, -2);
      out.push(b);
    } else if (part) out.push(document.createTextNode(part));
  });
  return out;
}

/** Paragraphs and "- " lists of `text` as nodes. */
export function formatted(text) {
  const nodes = [];
  for (const block of text.split(/\n\s*\n/)) {
    const lines = block.split("\n").map((l) => l.trim()).filter(Boolean);
    if (!lines.length) continue;
    if (lines.every((l) => l.startsWith("- "))) {
      const ul = document.createElement("ul");
      for (const l of lines) {
        const li = document.createElement("li");
        li.append(...inline(l.slice(2)));
        ul.append(li);
      }
      nodes.push(ul);
    } else {
      const p = document.createElement("p");
      p.append(...inline(lines.join(" ")));
      nodes.push(p);
    }
  }
  return nodes;
}

function show(page, title, text) {
  $("study").dataset.page = page;
  $("study-title").textContent = title;
  $("study-text").replaceChildren(...formatted(text));
  $("consent-form").hidden = page !== "consent";
}

async function post(path, body) {
  const r = await fetch(`${base}/${path}`, {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  });
  const data = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(data.detail || `the server answered ${r.status}`);
  return data;
}

async function start() {
  let info;
  try {
    const r = await fetch(`${base}/${paths.info}`);
    info = await r.json();
    if (!r.ok) throw new Error(info.detail || `the server answered ${r.status}`);
  } catch (err) {
    show("error", "This link does not work", `The study could not be loaded: ${err.message}`);
    return;
  }
  if (touchOnly()) {
    show("unsupported", GATE.title, GATE.text);
    await keyOrPad(); // a keyboard or a pad after all: on to the consent
  }
  const params = new URLSearchParams(location.search);
  const panel = {};
  for (const name of info.panel) if (params.get(name)) panel[name] = params.get(name);
  const c = info.consent;
  const digest = c ? c.digest : null;
  document.title = c ? c.title : info.name;
  if (c) {
    show("consent", c.title, c.text);
    $("consent-label").textContent = c.checkbox;
    $("agree").textContent = c.agree;
    $("decline").textContent = c.decline;
  } else {
    show("consent", info.name, info.description || "Press the button to start the study.");
    $("consent-check").closest("label").hidden = true;
    $("consent-check").checked = true;
    $("decline").hidden = true;
    $("agree").textContent = "Start the study";
  }
  const sync = () => { $("agree").disabled = !$("consent-check").checked; };
  $("consent-check").addEventListener("change", sync);
  sync();
  $("consent-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    if (!$("consent-check").checked) return;
    $("agree").disabled = true;
    try {
      const { url } = await post(paths.agree, lab ? { agree: true, consent_digest: digest } : { consent_digest: digest, panel });
      location.replace(url);
    } catch (err) {
      $("study-status").textContent = err.message;
      sync();
    }
  });
  $("decline").addEventListener("click", async () => {
    try {
      const { text } = await post(paths.decline, lab ? { agree: false, consent_digest: digest } : { consent_digest: digest });
      show("declined", "You declined", text);
    } catch (err) {
      $("study-status").textContent = err.message;
    }
  });
}

start();

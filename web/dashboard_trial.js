// The dashboard's trial view: one trial's guard evidence, the loss of each hybrid mode
// (theta = 1, 0.5, 0) over the trial on a log scale, under the authority the guard chose
// (shaded: the darker, the more the automation held). A mode that was not eligible (its
// recoverability test failed: loss "inf") is a row of marks along the top; a tick where no
// mode passed the test, a red mark along the bottom. The same panel as Fig. 5's
// (studies/evidence.py), drawn from GET /api/trials/{id}/ticks.

const SVG = "http://www.w3.org/2000/svg";
const MODES = [[1, "#2ca02c", "θ = 1"], [0.5, "#ff7f0e", "θ = 0.5"], [0, "#1f77b4", "θ = 0"]];
const W = 900, H = 230, L = 56, R = 10, T = 22, B = 28;

function el(name, attrs = {}, text) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  if (text !== undefined) e.textContent = text;
  return e;
}

/** Ticks (decoded JSON objects) → the evidence arrays; null where the guard stored none. */
export function evidence(ticks) {
  const num = (v) => (v === "inf" ? Infinity : v === null || v === undefined ? NaN : Number(v));
  const t = ticks.map((k) => k.t);
  const theta = ticks.map((k) => k.theta);
  const losses = ticks.map((k) => (k.losses || [null, null, null]).map(num));
  const recoverable = ticks.map((k) => num(k.recoverable));
  const any = losses.some((row) => row.some((v) => !Number.isNaN(v)));
  return any ? { t, theta, losses, recoverable } : null;
}

/** Draw the evidence of `trial` (a row of GET /api/studies/{id}/trials) into `svg`. */
export function draw(svg, trial, ev) {
  svg.replaceChildren();
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const title = `trial ${trial.id} · participant ${trial.participant_id} · ${trial.condition}`;
  if (!ev) {
    svg.append(el("text", { x: W / 2, y: H / 2, "text-anchor": "middle", fill: "#6b7280" },
      `${title}: no guard evidence stored (not a hybrid trial, or one recorded before this release)`));
    return;
  }
  const { t, theta, losses, recoverable } = ev;
  const finite = losses.flat().filter((v) => Number.isFinite(v) && v > 0);
  const lo = Math.log10(Math.min(...finite)) - 0.3, hi = Math.log10(Math.max(...finite)) + 0.6;
  const t0 = t[0], t1 = t[t.length - 1] + (t.length > 1 ? t[1] - t[0] : 1 / 30);
  const X = (s) => L + ((s - t0) / (t1 - t0)) * (W - L - R);
  const Y = (v) => T + (1 - (Math.log10(v) - lo) / (hi - lo)) * (H - T - B);
  const shade = el("g", { "data-part": "authority" });
  for (let a = 0; a < t.length;) { // one band per run of ticks at the same authority
    let b = a;
    while (b + 1 < t.length && theta[b + 1] === theta[a]) b++;
    const end = b + 1 < t.length ? t[b + 1] : t1;
    if (theta[a] < 1) shade.append(el("rect", { x: X(t[a]), y: T, width: X(end) - X(t[a]), height: H - T - B, fill: "#000", "fill-opacity": 0.18 * (1 - theta[a]) }));
    a = b + 1;
  }
  svg.append(shade);
  MODES.forEach(([value, colour, label], col) => {
    let d = "";
    let pen = false;
    const blocked = el("g", { "data-mode": value, "data-part": "not-eligible" });
    t.forEach((s, k) => {
      const v = losses[k][col];
      if (Number.isFinite(v) && v > 0) { d += `${pen ? "L" : "M"}${X(s).toFixed(1)},${Y(v).toFixed(1)}`; pen = true; } else pen = false;
      if (v === Infinity) blocked.append(el("line", { x1: X(s), x2: X(s), y1: T - 16 + 5 * col, y2: T - 12 + 5 * col, stroke: colour }));
    });
    svg.append(el("path", { d, fill: "none", stroke: colour, "stroke-width": 1.5, "data-mode": value }), blocked);
    svg.append(el("text", { x: L + 8 + 78 * col, y: H - 6, fill: colour, "font-size": 12 }, label));
  });
  const failed = el("g", { "data-part": "no-mode-recoverable" });
  t.forEach((s, k) => { if (recoverable[k] === 0) failed.append(el("line", { x1: X(s), x2: X(s), y1: H - B - 6, y2: H - B, stroke: "#d62728" })); });
  svg.append(failed);
  for (let p = Math.ceil(lo); p <= Math.floor(hi); p++) {
    svg.append(el("line", { x1: L - 4, x2: L, y1: Y(10 ** p), y2: Y(10 ** p), stroke: "#6b7280" }),
      el("text", { x: L - 6, y: Y(10 ** p) + 4, "text-anchor": "end", "font-size": 11, fill: "#374151" }, `1e${p}`));
  }
  svg.append(el("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "none", stroke: "#9ca3af" }),
    el("text", { x: L, y: 12, "font-size": 12, fill: "#111827" }, `${title} — mode losses under θ (shade: the automation's authority; | along the top: not eligible)`),
    el("text", { x: W - R, y: H - 6, "text-anchor": "end", "font-size": 11, fill: "#374151" }, `${t0.toFixed(1)}–${t1.toFixed(1)} s`));
}

/** Fetch a trial's ticks (NDJSON) with the experimenter's token and draw them into `svg`. */
export async function showTrial(svg, trial, token) {
  const res = await fetch(`/api/trials/${trial.id}/ticks`, { headers: { Authorization: `Bearer ${token}` } });
  if (!res.ok) throw new Error(`GET /api/trials/${trial.id}/ticks: ${res.status}`);
  const ticks = (await res.text()).split("\n").filter(Boolean).map((line) => JSON.parse(line));
  draw(svg, trial, evidence(ticks));
}

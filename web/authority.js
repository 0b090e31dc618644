// The authority indicator: what the participant is told about who controls the quadrotor.
//
// Colours and words come from /static/authority.json, the condition registry's table (studies/conditions.py,
// served by the server), the one table shared with the dashboard and
// the 3D monitor (server/authority.py). Manual and practice trials show no indicator; a hybrid
// trial shows the paper's three colours (blue = you, yellow = half, red = the automation); an
// MDA trial shows its two modes as the paper defines them: the input is accepted, or it is
// blocked and the shared input is zero - never "automation", which applies nothing there.

async function load() {
  try {
    const response = await fetch(new URL("./authority.json", import.meta.url));
    if (!response.ok) throw new Error(`HTTP ${response.status}`);
    return [Object.freeze(await response.json()), null];
  } catch (err) {
    return [null, `the authority table /static/authority.json could not be loaded (${err.message}); reload the page`];
  }
}

/** The table, or null with `loadError` saying why (the page shows it; an indicator call throws it). */
export const [TABLE, loadError] = await load();

const lerp = (a, b, t) => a + (b - a) * t;
const rgb = (c) => `rgb(${c[0]}, ${c[1]}, ${c[2]})`;

/** The table's entry for a condition; an unknown condition is an error naming the known ones. */
export function conditionEntry(condition) {
  if (!TABLE) throw new Error(loadError);
  const entry = TABLE.conditions[condition];
  if (!entry) {
    throw new Error(`no authority indicator is defined for condition "${condition}"; ` +
      `the condition registry (/static/authority.json) has ${Object.keys(TABLE.conditions).join(", ")}`);
  }
  return entry;
}

/**
 * What the indicator shows for `theta` (the human's authority, clamped to [0, 1]) in `condition`.
 * @returns {{show: boolean, color: string|null, label: string, name: string|null, theta: number}}
 */
export function indicator(condition, theta) {
  const entry = conditionEntry(condition);
  const t = Math.max(0, Math.min(1, Number.isFinite(theta) ? theta : 1));
  if (!entry.indicator) return { show: false, color: null, label: "", name: null, theta: t };
  const states = entry.states;
  const exact = states.find((s) => Math.abs(s.theta - t) < 1e-9);
  if (exact) return { show: true, color: rgb(exact.color), label: exact.label, name: exact.name, theta: t };
  const i = states.findIndex((s) => s.theta > t);
  const [a, b] = [states[i - 1], states[i]];
  const f = (t - a.theta) / (b.theta - a.theta);
  const color = a.color.map((v, j) => Math.round(lerp(v, b.color[j], f)));
  const you = Math.round(t * 100);
  const label = entry.between.replace("{you}", String(you)).replace("{automation}", String(100 - you));
  return { show: true, color: rgb(color), label, name: null, theta: t };
}

/** Hybrid colour of `theta` (the paper's scale: red 0, yellow 0.5, blue 1). */
export function authorityColor(theta) {
  return indicator("hybrid", theta).color;
}

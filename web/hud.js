// The HUD while a trial runs (top right of the field): what the trial is, the time left, the
// descent speed and the tilt against the landing limits, and a wall contact.
//
// The limits are the plant's, from hello.task (max_landing_speed, soft_landing_speed,
// max_landing_tilt, x_bounds; docs/protocol.md), never numbers of this page: a gauge is green
// within the soft limit, yellow up to the landing limit and red past it (a touchdown there
// crashes). The bar spans 1.5 times the limit, the limit a mark at two thirds.

import { units } from "./feedback.js";

const SPAN = 1.5; // a gauge's full bar, in multiples of its limit
const AT_WALL_PX = 0.5; // the plant stops the craft at a wall: |x| at the bound

/** "ok" | "warn" | "over" of a reading against its soft limit and its limit (over: red). */
export function gaugeLevel(value, soft, limit) {
  return value > limit ? "over" : value > soft ? "warn" : "ok";
}

/**
 * What the HUD shows for a state `x` ([x, y, xdot, ydot, psi, psidot], px, px/s, rad):
 * the descent speed (px/s, 0 while climbing), the tilt |psi| (rad), the wall touched
 * ("left" | "right" | null), each gauge's level.
 */
export function reading(x, task) {
  const descent = Math.max(0, -Number(x[3]));
  const tilt = Math.abs(Number(x[4]));
  const [lo, hi] = Array.isArray(task.x_bounds) ? task.x_bounds : [-Infinity, Infinity];
  const wall = x[0] <= lo + AT_WALL_PX ? "left" : x[0] >= hi - AT_WALL_PX ? "right" : null;
  return {
    descent, tilt, wall,
    descentLevel: gaugeLevel(descent, task.soft_landing_speed, task.max_landing_speed),
    tiltLevel: gaugeLevel(tilt, (2 / 3) * task.max_landing_tilt, task.max_landing_tilt),
  };
}

export class Hud {
  /** @param {HTMLElement} node  the #hud box (emptied and filled here) */
  constructor(node) {
    this.node = node;
    const doc = node.ownerDocument;
    const el = (tag, cls, text = "") => {
      const e = doc.createElement(tag);
      e.className = cls;
      e.textContent = text;
      return e;
    };
    this.line = el("p", "hud-line");
    const gauge = (id, name) => {
      const g = el("div", "gauge");
      g.id = id;
      const bar = el("span", "gauge-bar");
      bar.append(el("span", "gauge-fill"), el("span", "gauge-mark"));
      g.append(el("span", "gauge-name", name), bar, el("span", "gauge-value"));
      return g;
    };
    this.speed = gauge("gauge-speed", "Descent");
    this.tilt = gauge("gauge-tilt", "Tilt");
    this.legend = el("p", "hud-legend");
    this.wall = el("p", "hud-wall");
    this.wall.id = "hud-wall";
    node.replaceChildren(this.line, this.speed, this.tilt, this.legend, this.wall);
    this.walls = new Set(); // the walls touched in the trial on show (the feedback names them)
    this.clear();
  }

  /** A new trial starts: forget its walls. */
  startTrial() {
    this.walls = new Set();
  }

  /** Nothing on show (between trials). */
  clear() {
    this.node.hidden = true;
    this.line.textContent = "";
    this.speed.hidden = this.tilt.hidden = this.legend.hidden = this.wall.hidden = true;
    this.node.dataset.stale = "false";
    this.node.dataset.practice = "false";
  }

  /**
   * @param {{practice: boolean, label: string, task: object|null, msg: object|null}} what  msg: the
   *   newest state message (null in the countdown: the line only)
   */
  show({ practice, label, task, msg }) {
    const parts = practice ? [label] : [];
    const seconds = Number(task?.trial_seconds);
    const t = Number(msg?.t);
    if (msg && Number.isFinite(seconds) && Number.isFinite(t)) parts.push(`Time left ${Math.max(0, seconds - t).toFixed(1)} s`);
    // The server held zero input for this tick (none arrived in time, or the tab was hidden).
    if (msg?.stale) parts.push("no input received");
    this.line.textContent = parts.join(" · ");
    this.line.hidden = parts.length === 0;
    this.node.dataset.stale = String(Boolean(msg?.stale));
    this.node.dataset.practice = String(practice);
    const x = msg?.x;
    const known = Array.isArray(x) && task && Number.isFinite(task.max_landing_speed);
    this.speed.hidden = this.tilt.hidden = this.legend.hidden = !known;
    if (known) {
      const r = reading(x, task);
      const u = units(task);
      this._gauge(this.speed, r.descent, task.max_landing_speed, r.descentLevel, u.ms(r.descent),
        `limit ${u.ms(task.max_landing_speed)}`);
      this._gauge(this.tilt, r.tilt, task.max_landing_tilt, r.tiltLevel, r.tilt > Math.PI ? "> 180°" : u.deg(r.tilt),
        `limit ${u.deg(task.max_landing_tilt)}`);
      this.legend.textContent = `| = the landing limit: ${u.ms(task.max_landing_speed).replace(".0 ", " ")}, ${u.deg(task.max_landing_tilt)}`;
      if (r.wall) this.walls.add(r.wall);
      this.wall.hidden = !r.wall;
      this.wall.textContent = r.wall ? `At the ${r.wall} wall` : "";
      this.node.dataset.wall = r.wall ?? "";
    } else {
      this.wall.hidden = true;
    }
    this.node.hidden = this.line.hidden && !known;
  }

  _gauge(node, value, limit, lvl, text, title) {
    node.dataset.level = lvl;
    node.title = title;
    node.querySelector(".gauge-fill").style.width = `${(100 * Math.min(1, value / (SPAN * limit))).toFixed(1)}%`;
    node.querySelector(".gauge-mark").style.left = `${(100 / SPAN).toFixed(1)}%`;
    node.querySelector(".gauge-value").textContent = text;
  }
}

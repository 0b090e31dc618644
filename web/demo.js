// The instruction screen's animation: a scripted flight with the real plant, drawn on the
// trial canvas beside the instructions.
//
// The script is a list of key taps in *lean* terms (lean right, lean left, down, up); the
// keys shown for them come from the study's input mapping (controls.js), so with
// invert_x = true the animation honestly shows "tap <- to lean right". The motion is the
// plant's (xddot = -g psi, psiddot = b u_x, yddot = a u_y, gains from hello.task), integrated
// exactly for piecewise-constant input: what the participant sees is what the keys do. On a
// keyboard the server levels the craft while left/right is released (web/keyboard.json; the
// study's hello.task.keyboard_levelling): the animation applies that levelling at the server's
// ticks and flies the two-tap script it makes possible.

import { KEYBOARD } from "./keyboard.js";

const STEP_S = 1 / 240;
const TAP = 0.1;
const LOOP_S = 13.5;

// [start s, end s, lean (+1 right), vertical (+1 up)]. Lean right, stop the turning, lean back,
// level; drift; the same mirrored to stop over the pad; then descend and slow down to land.
const SCRIPT = [
  [1.2, 1.2 + TAP, 1, 0], [1.55, 1.55 + TAP, -1, 0], [2.4, 2.4 + TAP, -1, 0], [2.75, 2.75 + TAP, 1, 0],
  [3.35, 3.35 + TAP, -1, 0], [3.7, 3.7 + TAP, 1, 0], [4.55, 4.55 + TAP, 1, 0], [4.9, 4.9 + TAP, -1, 0],
  [5.4, 5.8, 0, -1], [9.7, 9.9, 0, 1], // 1.6 m/s down, slowed to 0.8 m/s before the ground
];
const START = [-220, 380, 0, 0, 0, 0];
// With the levelling: tap to lean right, it levels itself and drifts; tap left to stop; descend.
const SCRIPT_LEVELLED = [
  [1.2, 1.375, 1, 0], [4.2, 4.375, -1, 0], [5.4, 5.8, 0, -1], [9.7, 9.9, 0, 1],
];

/** Words for the keys of a device, and which key leans which way under the study's mapping. */
export function keyNames(device, controls) {
  const pad = device === "gamepad";
  const right = pad ? "stick right" : "→", left = pad ? "stick left" : "←";
  const [leanRight, leanLeft] = controls.rightMoves > 0 ? [right, left] : [left, right];
  return { leanRight, leanLeft, down: pad ? "stick down" : "↓", up: pad ? "stick up" : "↑", pad };
}

function captionsFor(k, task, levelled) {
  const fast = (task.max_landing_speed / task.px_per_m).toFixed(0);
  if (levelled) {
    return [
      [0, "No key pressed: it hovers in place."],
      [1.2, `Tap ${k.leanRight}: it leans right. Let go and it levels itself.`],
      [1.6, "The lean pushed it to the right: level again, it keeps drifting."],
      [4.2, `To stop, tap ${k.leanLeft}: it leans the other way for a moment, then levels.`],
      [5.4, `Hold ${k.down} to descend. It keeps falling at the same speed.`],
      [9.7, `Press ${k.up} to slow down before the ground.`],
      [10.9, `Landed softly on the pad: slower than ${fast} m/s and nearly level.`],
    ];
  }
  const tap = k.pad ? "Nudge" : "Tap"; // a pad is pushed briefly, keys are tapped
  return [
    [0, k.pad ? "Stick in the middle: it hovers in place." : "No key pressed: it hovers in place."],
    [1.2, `${tap} ${k.leanRight}: it starts to lean right, and keeps turning.`],
    [1.55, `${tap} ${k.leanLeft} to stop the turning. Leaning right, it speeds up to the right.`],
    [2.4, `${tap} ${k.leanLeft}, then ${k.leanRight}, to level out. Level, it keeps drifting.`],
    [3.35, "To stop, lean the other way for a moment, then level out."],
    [5.4, `Hold ${k.down} to descend. It keeps falling at the same speed.`],
    [9.7, `Press ${k.up} to slow down before the ground.`],
    [10.9, `Landed softly on the pad: slower than ${fast} m/s and nearly level.`],
  ];
}

/** The plant from state `s` over `dt` s with constant input (u_x, u_y): exact. */
function advance(s, ux, uy, dt, { g, b_psi: b, a_y: a }) {
  const [x, y, vx, vy, psi, w] = s;
  return [
    x + vx * dt - g * (psi * dt ** 2 / 2 + w * dt ** 3 / 6 + b * ux * dt ** 4 / 24),
    Math.max(0, y + vy * dt + a * uy * dt ** 2 / 2),
    vx - g * (psi * dt + w * dt ** 2 / 2 + b * ux * dt ** 3 / 6),
    y <= 0 ? 0 : vy + a * uy * dt,
    psi + w * dt + b * ux * dt ** 2 / 2,
    w + b * ux * dt,
  ];
}

export class Demo {
  /**
   * @param {object} task  hello.task (plant gains, thresholds, px_per_m)
   * @param {object} controls  the study's input mapping (controls.js)
   * @param {string} device  "gamepad" | "keyboard"
   */
  constructor(task, controls, device) {
    this.task = task;
    this.keys = keyNames(device, controls);
    this.rightMoves = controls.rightMoves;
    const level = device === "keyboard" && controls.levelling ? KEYBOARD.level_on_release : null;
    this.script = level ? SCRIPT_LEVELLED : SCRIPT;
    this.captions = captionsFor(this.keys, task, Boolean(level));
    this.t0 = null;
    // The whole loop, precomputed: the animation does not depend on the frame rate.
    this.path = [];
    let s = START.slice();
    const tick = Number(task.dt) > 0 ? Number(task.dt) : 0.033; // hello.task.dt, the server's tick
    let nextTick = 0, levelled = 0;
    for (let t = 0; t < LOOP_S; t += STEP_S) {
      const [lean, vertical] = this.inputAt(t);
      this.path.push(s);
      if (level && t >= nextTick) { // the server's levelling, once a tick, from the tick's state
        levelled = Math.max(-level.limit, Math.min(level.limit, -(level.kp * s[4] + level.kd * s[5])));
        nextTick += tick;
      }
      // stick [lean right] -> u_x through the mapping's sign: lean right is always u_x < 0.
      const ux = lean !== 0 || !level ? -lean : levelled;
      s = s[1] > 0 ? advance(s, ux, vertical, STEP_S, task) : s;
    }
  }

  /** [lean, vertical] held at script time t. */
  inputAt(t) {
    let lean = 0, vertical = 0;
    for (const [a, b, l, v] of this.script) if (t >= a && t < b) { lean += l; vertical += v; }
    return [lean, vertical];
  }

  /** State, caption and held keys at page time `now` (ms). */
  frame(now) {
    if (this.t0 === null) this.t0 = now;
    const t = ((now - this.t0) / 1000) % LOOP_S;
    const x = this.path[Math.min(this.path.length - 1, Math.floor(t / STEP_S))];
    const [lean, vertical] = this.inputAt(t);
    const caption = this.captions.filter(([at]) => t >= at).pop()[1];
    return { t, x, caption, lean, vertical };
  }

  /** Caption, keys and a speed/tilt readout over the demo's part of the canvas (pixels). */
  drawOverlay(ctx, f, box) {
    const { left, top, width, unit } = box;
    const pad = 0.6 * unit;
    ctx.save();
    ctx.textBaseline = "top";
    ctx.fillStyle = "rgba(8, 14, 22, 0.78)";
    ctx.fillRect(left + pad, top + pad, width - 2 * pad, 4.6 * unit);
    ctx.fillStyle = "#eef2f7";
    ctx.font = `600 ${Math.round(unit)}px system-ui, sans-serif`;
    wrap(ctx, f.caption, left + 1.2 * unit, top + 1.1 * unit, width - 2.4 * unit, 1.25 * unit, 3);
    const speed = (Math.max(0, -f.x[3]) / this.task.px_per_m).toFixed(1);
    const tilt = (Math.abs(f.x[4]) * 180 / Math.PI).toFixed(0);
    ctx.font = `${Math.round(0.85 * unit)}px system-ui, sans-serif`;
    ctx.fillStyle = "#a9b6c6";
    const readout = f.x[1] > 0 ? `falling ${speed} m/s · tilt ${tilt}°` : `touched down at ${speed} m/s · tilt ${tilt}°`;
    ctx.fillText(readout, left + 1.2 * unit, top + 5.4 * unit);
    this._keys(ctx, f, left + width - 7.2 * unit, top + 5.4 * unit, unit);
    ctx.restore();
  }

  _keys(ctx, f, x, y, unit) {
    // Which stick direction is held: leaning right is "right" unless the study inverts x.
    const right = this.rightMoves * f.lean;
    const held = { right: right > 0, left: right < 0, up: f.vertical > 0, down: f.vertical < 0 };
    const k = 1.7 * unit;
    if (this.keys.pad) {
      const cx = x + 1.5 * k, cy = y + 1.1 * k;
      ctx.strokeStyle = "#5a7090";
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.arc(cx, cy, k, 0, 2 * Math.PI);
      ctx.stroke();
      const dx = (held.right ? 1 : held.left ? -1 : 0) * 0.6 * k, dy = (held.down ? 1 : held.up ? -1 : 0) * 0.6 * k;
      ctx.fillStyle = dx || dy ? "#5aa9ff" : "#1b2a3c";
      ctx.beginPath();
      ctx.arc(cx + dx, cy + dy, 0.45 * k, 0, 2 * Math.PI);
      ctx.fill();
      return;
    }
    const cap = (dx, dy, label, on) => {
      ctx.fillStyle = on ? "#5aa9ff" : "#1b2a3c";
      ctx.strokeStyle = "#5a7090";
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      ctx.roundRect(x + dx * k, y + dy * k, 0.9 * k, 0.9 * k, 0.15 * k);
      ctx.fill();
      ctx.stroke();
      ctx.fillStyle = on ? "#06121f" : "#eef2f7";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.font = `700 ${Math.round(0.5 * k)}px system-ui, sans-serif`;
      ctx.fillText(label, x + (dx + 0.45) * k, y + (dy + 0.47) * k);
    };
    cap(1, 0, "↑", held.up);
    cap(0, 1, "←", held.left);
    cap(1, 1, "↓", held.down);
    cap(2, 1, "→", held.right);
  }
}

function wrap(ctx, text, x, y, width, lineHeight, maxLines) {
  const words = text.split(" ");
  let line = "";
  let n = 0;
  for (const w of words) {
    const next = line ? `${line} ${w}` : w;
    if (ctx.measureText(next).width > width && line) {
      ctx.fillText(line, x, y + n * lineHeight);
      n += 1;
      line = w;
      if (n >= maxLines) return;
    } else {
      line = next;
    }
  }
  if (line) ctx.fillText(line, x, y + n * lineHeight);
}

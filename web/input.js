// Input manager: gamepad (Gamepad API) and keyboard, emitting the two control axes.
//
// u = [u_x, u_y] in [-1, 1]^2. Left stick horizontal -> u_x (= +stick x, as the issue
// states); left stick vertical -> u_y with pushing up = climb, i.e. u_y = -axis1 on a
// standard-mapping pad (pushing up gives a negative axis value).
//
// The page polls `poll(now)` once per animation frame: Chrome's getGamepads() returns
// snapshots, so polling is the only reliable way to read a pad.

export const DEFAULT_DEADZONE = 0.12;

// Keyboard ramp: time (s) for a held key to take an axis from 0 to full deflection, and
// for a released axis to return to 0. A ramp (not a step) lets a keyboard user make small
// corrections by tapping (a 50 ms tap gives 0.25); a slow ramp adds lag that makes landing
// harder. Checked offline with a crude keyboard pilot (keys pressed when clip(K x) exceeds
// 0.3, 2-tick reaction delay, 40 seeded starts): 0.2 / 0.1 s landed 40 of 40, an earlier
// 0.35 / 0.2 s only 9 of 40.
const KEY_RISE_S = 0.2;
const KEY_FALL_S = 0.1;

const KEYS = {
  ArrowLeft: ["x", -1], KeyA: ["x", -1],
  ArrowRight: ["x", 1], KeyD: ["x", 1],
  ArrowUp: ["y", 1], KeyW: ["y", 1],
  ArrowDown: ["y", -1], KeyS: ["y", -1],
};

const CALIBRATION_KEY = "hsc.calibration.v1";

/** Radial deadzone: zero inside radius `dz`, rescaled so the output still reaches 1. */
export function radialDeadzone(x, y, dz = DEFAULT_DEADZONE) {
  const r = Math.hypot(x, y);
  if (!(r > dz)) return [0, 0]; // also catches NaN
  const scaled = Math.min(1, (r - dz) / (1 - dz));
  return [(x / r) * scaled, (y / r) * scaled];
}

const clamp1 = (v) => Math.max(-1, Math.min(1, v));

/** Approach `target` from `value` at `rate` per second over `dt` seconds. */
function approach(value, target, dt, riseS, fallS) {
  const toward0 = Math.abs(target) < Math.abs(value) || Math.sign(target) !== Math.sign(value);
  const rate = 1 / (toward0 ? fallS : riseS);
  const step = rate * dt;
  if (Math.abs(target - value) <= step) return target;
  return value + Math.sign(target - value) * step;
}

/**
 * Axis mapping for one pad: which axis is stick x / stick y and the sign that makes
 * "right" positive u_x and "up" positive u_y.
 */
export function standardMapping() {
  return { xAxis: 0, xSign: 1, yAxis: 1, ySign: -1, source: "standard" };
}

export class InputManager {
  /**
   * @param {Window} win
   * @param {{deadzone?: number, onPadConnected?: (pad: Gamepad) => void}} options
   */
  constructor(win, { deadzone = DEFAULT_DEADZONE, onPadConnected = () => {}, onPadDisconnected = () => {} } = {}) {
    this.win = win;
    this.deadzone = deadzone;
    this.onPadConnected = onPadConnected;
    this.onPadDisconnected = onPadDisconnected;
    this.padIndex = null; // index of the pad in use
    this.padInfo = null; // {id, mapping, timestamp} of the pad in use
    this.mapping = standardMapping();
    this.held = new Set(); // keyboard codes held
    this.keyAxes = { x: 0, y: 0 };
    this.prevButtons = [];
    this.lastNow = null;
    this.source = null; // "gamepad" | "keyboard" | null: what moved last
    this.u = [0, 0];
    this.buttonPressedEdge = false;

    win.addEventListener("keydown", (e) => {
      if (e.code in KEYS) {
        this.held.add(e.code);
        this.source = "keyboard";
        e.preventDefault(); // arrows must not scroll the page
      }
    });
    win.addEventListener("keyup", (e) => this.held.delete(e.code));
    // A key released while the window has no focus never sends keyup: drop all keys.
    win.addEventListener("blur", () => this.held.clear());
    win.addEventListener("gamepadconnected", (e) => this._adopt(e.gamepad));
    win.addEventListener("gamepaddisconnected", (e) => {
      if (e.gamepad && e.gamepad.index === this.padIndex) {
        const info = this.padInfo;
        this.padIndex = null;
        this.padInfo = null;
        this.prevButtons = [];
        this.onPadDisconnected(info);
      }
    });
  }

  _pads() {
    const nav = this.win.navigator;
    if (!nav.getGamepads) return [];
    return Array.from(nav.getGamepads() || []).filter((p) => p && p.connected !== false);
  }

  _adopt(pad) {
    if (!pad || this.padIndex !== null) return;
    this.padIndex = pad.index;
    this.padInfo = { id: String(pad.id), mapping: String(pad.mapping), timestamp: Number(pad.timestamp) };
    if (pad.mapping === "standard") {
      this.mapping = standardMapping();
    } else {
      this.mapping = this._loadCalibration(pad.id) || { ...standardMapping(), source: "guess" };
    }
    this.onPadConnected(pad);
  }

  /** True when the pad in use reports a non-standard mapping that has not been calibrated. */
  needsCalibration() {
    return this.padInfo !== null && this.padInfo.mapping !== "standard" && this.mapping.source === "guess";
  }

  _loadCalibration(id) {
    try {
      const all = JSON.parse(this.win.localStorage.getItem(CALIBRATION_KEY) || "{}");
      const m = all[id];
      return m && Number.isInteger(m.xAxis) && Number.isInteger(m.yAxis) ? { ...m, source: "calibrated" } : null;
    } catch {
      return null; // storage disabled or corrupt: calibrate again
    }
  }

  /** Store a mapping found by the calibration step for this pad id. */
  setCalibration(mapping) {
    this.mapping = { ...mapping, source: "calibrated" };
    if (!this.padInfo) return;
    try {
      const all = JSON.parse(this.win.localStorage.getItem(CALIBRATION_KEY) || "{}");
      all[this.padInfo.id] = mapping;
      this.win.localStorage.setItem(CALIBRATION_KEY, JSON.stringify(all));
    } catch {
      /* storage unavailable: the calibration lasts for this page only */
    }
  }

  /** Raw axes of the pad in use (for the calibration step), or null. */
  rawAxes() {
    const pad = this._currentPad();
    return pad ? Array.from(pad.axes) : null;
  }

  _currentPad() {
    const pads = this._pads();
    if (this.padIndex === null) {
      // Chrome may expose a pad without firing gamepadconnected (already connected
      // before load): adopt the first one whose buttons or sticks are in use.
      const active = pads.find((p) => p.buttons.some((b) => b.pressed) || p.axes.some((a) => Math.abs(a) > 0.5));
      if (active) this._adopt(active);
    }
    return pads.find((p) => p.index === this.padIndex) || null;
  }

  /**
   * Read the inputs for this animation frame.
   * @param {number} now  performance.now() in ms
   * @returns {{u: number[], source: string|null, pressed: boolean}} pressed: a gamepad
   *   button went down since the previous poll.
   */
  poll(now) {
    const dt = this.lastNow === null ? 0 : Math.min(0.1, Math.max(0, (now - this.lastNow) / 1000));
    this.lastNow = now;

    // Keyboard ramp toward the held direction.
    const target = { x: 0, y: 0 };
    for (const code of this.held) {
      const [axis, sign] = KEYS[code];
      target[axis] += sign;
    }
    for (const axis of ["x", "y"]) {
      this.keyAxes[axis] = approach(this.keyAxes[axis], clamp1(target[axis]), dt, KEY_RISE_S, KEY_FALL_S);
    }

    let padU = [0, 0];
    let pressed = false;
    const pad = this._currentPad();
    if (pad) {
      const m = this.mapping;
      const sx = m.xSign * (pad.axes[m.xAxis] ?? 0);
      const sy = m.ySign * (pad.axes[m.yAxis] ?? 0);
      padU = radialDeadzone(sx, sy, this.deadzone);
      const buttons = pad.buttons.map((b) => b.pressed);
      pressed = buttons.some((b, i) => b && !this.prevButtons[i]);
      this.prevButtons = buttons;
      this.padInfo.timestamp = Number(pad.timestamp);
      if (padU[0] !== 0 || padU[1] !== 0) this.source = "gamepad";
    }

    const keyU = [this.keyAxes.x, this.keyAxes.y];
    const keyActive = keyU[0] !== 0 || keyU[1] !== 0;
    const padActive = padU[0] !== 0 || padU[1] !== 0;
    // The device that moved last wins; an idle device never overrides an active one.
    let u = [0, 0];
    if (padActive && (!keyActive || this.source === "gamepad")) u = padU;
    else if (keyActive) u = keyU;
    this.u = [clamp1(u[0]), clamp1(u[1])];
    return { u: this.u, source: this.source, pressed };
  }
}

/**
 * Calibration for a non-standard pad: the participant pushes the stick right, then up.
 * Feed `update(axes)` each frame; it returns a mapping once both directions are seen.
 */
export class StickCalibration {
  constructor(threshold = 0.6) {
    this.threshold = threshold;
    this.step = "right"; // "right" -> "up" -> "release" -> "done"
    this.found = {};
  }

  _dominant(axes, exclude) {
    let best = -1;
    axes.forEach((a, i) => {
      if (i !== exclude && Math.abs(a) > this.threshold && (best < 0 || Math.abs(a) > Math.abs(axes[best]))) best = i;
    });
    return best;
  }

  /** @returns {object|null} the mapping when calibration is complete */
  update(axes) {
    if (this.step === "right") {
      const i = this._dominant(axes, -1);
      if (i >= 0) {
        this.found.xAxis = i;
        this.found.xSign = Math.sign(axes[i]);
        this.step = "center";
      }
    } else if (this.step === "center") {
      if (axes.every((a) => Math.abs(a) < 0.3)) this.step = "up";
    } else if (this.step === "up") {
      const i = this._dominant(axes, this.found.xAxis);
      if (i >= 0) {
        this.found.yAxis = i;
        this.found.ySign = Math.sign(axes[i]); // so that "up" maps to +u_y
        this.step = "release";
      }
    } else if (this.step === "release") {
      if (axes.every((a) => Math.abs(a) < 0.3)) {
        this.step = "done";
        return { ...this.found };
      }
    }
    return null;
  }
}

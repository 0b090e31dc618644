// Input manager: gamepad (Gamepad API) and keyboard, emitting the stick position.
//
// stick = [right, up] in [-1, 1]^2: left stick horizontal (right = +), left stick vertical with
// pushing up = + (a standard-mapping pad reports up as a negative axis 1); on the keyboard the
// ramped Left/Right (A/D) and Down/Up (S/W) axes. The stick is not the plant's input: the one
// mapping to (u_x, u_y) is in controls.js.
//
// The page polls `poll(now)` once per animation frame: Chrome's getGamepads() returns
// snapshots, so polling is the only reliable way to read a pad.

export const DEFAULT_DEADZONE = 0.12;

// The keyboard (keys -> axes, each axis's ramp) is web/keyboard.json (keyboard.js loads it),
// the one definition core/keyboard.py reproduces for the simulated keyboard pilots;
// tests/web/test_controls.py checks this module against that reproduction.
export const AXES = ["x", "y"];
const SNAP = 1e-9; // an axis this close to 0 on its way back is 0 (as core/keyboard.py)

const CALIBRATION_KEY = "hsc.calibration.v1";

/** Radial deadzone: zero inside radius `dz`, rescaled so the output still reaches 1. */
export function radialDeadzone(x, y, dz = DEFAULT_DEADZONE) {
  const r = Math.hypot(x, y);
  if (!(r > dz)) return [0, 0]; // also catches NaN
  const scaled = Math.min(1, (r - dz) / (1 - dz));
  return [(x / r) * scaled, (y / r) * scaled];
}

const clamp1 = (v) => Math.max(-1, Math.min(1, v));

/**
 * One frame of `dt` s of a keyboard axis toward the held keys' `target` (-1, 0 or 1), with the
 * axis's `ramp` {start, rise_s, cap, fall_s}: a held key jumps to `start` and grows to `cap` in
 * `rise_s`; released (or reversed) it falls back to 0 at 1 / `fall_s` per second first.
 */
export function approach(value, target, dt, ramp) {
  if (target !== 0 && (value === 0 || (value > 0) === (target > 0))) {
    const grow = ramp.rise_s > 0 ? (dt * (ramp.cap - ramp.start)) / ramp.rise_s : Infinity;
    return Math.sign(target) * Math.min(ramp.cap, Math.max(Math.abs(value), ramp.start) + grow);
  }
  const left = Math.abs(value) - (ramp.fall_s > 0 ? dt / ramp.fall_s : Infinity);
  return left > SNAP ? Math.sign(value) * left : 0; // a rounding residue is 0: released means 0
}

/**
 * Axis mapping for one pad: which axis is stick x / stick y and the sign that makes
 * "right" and "up" positive.
 */
export function standardMapping() {
  return { xAxis: 0, xSign: 1, yAxis: 1, ySign: -1, source: "standard" };
}

export class InputManager {
  /**
   * @param {Window} win
   * @param {{keyboard: object|null, deadzone?: number, onPadConnected?: (pad: Gamepad) => void}} options
   *   keyboard: web/keyboard.json's table (null: the keys do nothing)
   */
  constructor(win, { keyboard, deadzone = DEFAULT_DEADZONE, onPadConnected = () => {}, onPadDisconnected = () => {} } = {}) {
    this.win = win;
    this.keys = keyboard?.keys ?? {}; // code -> [axis, sign]
    this.ramps = keyboard?.ramp ?? null;
    this.deadzone = deadzone;
    this.onPadConnected = onPadConnected;
    this.onPadDisconnected = onPadDisconnected;
    this.padIndex = null; // index of the pad in use
    this.padInfo = null; // {id, mapping, timestamp} of the pad in use
    this.mapping = standardMapping();
    this.held = new Set(); // keyboard codes held
    this.tapped = new Set(); // codes pressed since the last poll: a tap between two frames still counts
    this.keyAxes = { x: 0, y: 0 };
    this.prevButtons = [];
    this.lastNow = null;
    this.source = null; // "gamepad" | "keyboard" | null: what moved last
    this.stick = [0, 0];

    win.addEventListener("keydown", (e) => {
      if (Object.hasOwn(this.keys, e.code)) {
        this.held.add(e.code);
        this.tapped.add(e.code);
        this.source = "keyboard";
        e.preventDefault(); // arrows must not scroll the page
      }
    });
    win.addEventListener("keyup", (e) => this.held.delete(e.code));
    // A key released while the window has no focus never sends keyup: drop all keys.
    win.addEventListener("blur", () => {
      this.held.clear();
      this.tapped.clear();
    });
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
   * @returns {{stick: number[], source: string|null, pressed: boolean}} stick: [right, up];
   *   pressed: a gamepad button went down since the previous poll.
   */
  poll(now) {
    const dt = this.lastNow === null ? 0 : Math.min(0.1, Math.max(0, (now - this.lastNow) / 1000));
    this.lastNow = now;

    // Keyboard ramp toward the held direction.
    const target = { x: 0, y: 0 };
    // A key pressed and let go between two frames (a quick tap on a 30 fps page) is held for
    // this one frame, so no tap is lost; after the poll only the keys still down count.
    for (const code of new Set([...this.held, ...this.tapped])) {
      const [axis, sign] = this.keys[code];
      target[axis] += sign;
    }
    this.tapped.clear();
    for (const axis of AXES) {
      this.keyAxes[axis] = this.ramps ? approach(this.keyAxes[axis], clamp1(target[axis]), dt, this.ramps[axis]) : 0;
    }

    let padStick = [0, 0];
    let pressed = false;
    const pad = this._currentPad();
    if (pad) {
      const m = this.mapping;
      const sx = m.xSign * (pad.axes[m.xAxis] ?? 0);
      const sy = m.ySign * (pad.axes[m.yAxis] ?? 0);
      padStick = radialDeadzone(sx, sy, this.deadzone);
      const buttons = pad.buttons.map((b) => b.pressed);
      pressed = buttons.some((b, i) => b && !this.prevButtons[i]);
      this.prevButtons = buttons;
      this.padInfo.timestamp = Number(pad.timestamp);
      if (padStick[0] !== 0 || padStick[1] !== 0) this.source = "gamepad";
    }

    const keyStick = [this.keyAxes.x, this.keyAxes.y];
    const keyActive = keyStick[0] !== 0 || keyStick[1] !== 0;
    const padActive = padStick[0] !== 0 || padStick[1] !== 0;
    // The device that moved last wins; an idle device never overrides an active one.
    let stick = [0, 0];
    if (padActive && (!keyActive || this.source === "gamepad")) stick = padStick;
    else if (keyActive) stick = keyStick;
    this.stick = [clamp1(stick[0]), clamp1(stick[1])];
    return { stick: this.stick, source: this.source, pressed };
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
        this.found.ySign = Math.sign(axes[i]); // so that "up" is positive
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

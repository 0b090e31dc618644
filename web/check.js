// The device and connection check (docs/latency.md, docs/participant.md): after consent and
// the press step, before anything is scored, when the server asks for it (`check`).
//
// For CHECK_MS the page pings the server every PING_MS (the round trip on the page's clock:
// pong received - its `t`), counts its animation frames (median interval -> frame rate),
// reads the resting left stick (the largest distance from centre: drift) and its window size,
// then sends them in one `device_check`. The server judges (studies/requirements.py) and
// answers `check_result`: passed -> the instructions; failed -> this screen says why and what
// would help, and "Try again" measures again; after the last try the server sends
// `screened_out` (its own completion code or redirect). `DeviceCheck` and the message
// handlers are pure (no DOM; tests/web/test_latency_page.py runs them under node); the two
// render functions are the screens' words (screens.js calls them).

import { Screen } from "./screen_states.js";
import { quantile } from "./latency.js";

export const CHECK_MS = 3000;
export const PING_MS = 100;

// ---- the server's messages (the flow's state: flow.check, flow.screenedOut) -----------------

export function onCheck(flow, msg) {
  flow.record(msg);
  flow.check = { request: msg.check, result: null, measuring: false, answers: 0 };
  // After the press step (it came late, or a reconnect past it): now; before it: after it (flow.anyPress).
  if (flow.screen === Screen.READY || flow.screen === Screen.INSTRUCTIONS) flow.go(Screen.CHECK);
  else flow.view.render();
}

export function onCheckResult(flow, msg) {
  flow.record(msg);
  if (msg.result.passed) {
    flow.check = null;
    if (flow.screen === Screen.CHECK) flow.go(Screen.INSTRUCTIONS);
  } else if (flow.check) {
    flow.check.result = msg.result;
    flow.check.answers += 1; // what the measurement waits for (a retry may clear the result at once)
    flow.view.render();
  }
}

export function onScreenedOut(flow, msg) {
  flow.record(msg);
  flow.screenedOut = msg.screened_out;
  flow.completion = msg.screened_out.completion ?? null;
  flow.check = null;
  flow.go(Screen.SCREENED_OUT);
}

// ---- measuring ---------------------------------------------------------------------------

export class DeviceCheck {
  /**
   * @param {{flow: object, send: (msg: object) => boolean, input: object, size: () => number[]}} deps
   *   input: the InputManager (padInfo, mapping, rawAxes()); size: [width, height] of the window.
   */
  constructor({ flow, send, input, size }) {
    Object.assign(this, { flow, send, input, size });
    this.phase = "idle"; // idle -> measuring -> sent (waiting for check_result) -> idle
  }

  /** Each animation frame (`now`: performance.now() ms). */
  frame(now) {
    const f = this.flow;
    const c = f.check;
    if (f.screen !== Screen.CHECK || !c) {
      this.phase = "idle";
      return;
    }
    if (this.phase === "sent" && c.answers > this.answered) this.phase = "idle";
    if (this.phase === "idle" && !c.result) this.start(now);
    if (this.phase !== "measuring") return;
    if (this.lastFrame !== null) this.intervals.push(now - this.lastFrame);
    this.lastFrame = now;
    const axes = this.input.padInfo ? this.input.rawAxes() : null;
    if (axes) {
      const m = this.input.mapping;
      this.drift = Math.max(this.drift ?? 0, Math.hypot(axes[m.xAxis] ?? 0, axes[m.yAxis] ?? 0));
    }
    if (now - this.nextPing >= 0 && now - this.started < CHECK_MS - PING_MS) {
      this.send({ type: "ping", id: this.pings, t: Number(now.toFixed(3)) });
      this.pings += 1;
      this.nextPing += PING_MS;
    }
    if (now - this.started >= CHECK_MS) this.finish();
  }

  start(now) {
    Object.assign(this, { phase: "measuring", started: now, nextPing: now, pings: 0, rtts: [], intervals: [],
                          lastFrame: null, drift: null });
    // A study that needs a gamepad checks the pad in use, whatever the press step saw.
    if (this.input.padInfo && this.flow.check.request.requirements.input === "gamepad") this.flow.device = "gamepad";
    this.flow.check.measuring = true;
    this.flow.view.render();
  }

  /** A `pong` (the answer to one of our pings) received at `now`. */
  pong(msg, now) {
    if (this.phase === "measuring" && Number.isFinite(msg.t)) this.rtts.push(now - msg.t);
  }

  /** The figures of this check (what `device_check` carries). */
  figures() {
    const [width, height] = this.size();
    const frame = quantile(this.intervals, 0.5);
    const r = (x) => (x === null ? null : Number(x.toFixed(3)));
    const pad = this.input.padInfo;
    const device = this.flow.device === "gamepad" && pad ? "gamepad" : "keyboard";
    return {
      type: "device_check", input: device, gamepad: pad ? { id: pad.id.slice(0, 200), mapping: pad.mapping } : null,
      drift: device === "gamepad" && this.drift !== null ? r(this.drift) : null,
      rtt_ms_median: r(quantile(this.rtts, 0.5)), rtt_ms_p95: r(quantile(this.rtts, 0.95)), pings: this.rtts.length,
      fps: frame ? r(1000 / frame) : null, width: Math.round(width), height: Math.round(height),
    };
  }

  finish() {
    this.phase = "sent";
    this.answered = this.flow.check.answers;
    this.flow.check.measuring = false;
    this.send(this.figures());
    this.flow.view.render();
  }
}

// ---- the screens' words --------------------------------------------------------------------

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  for (const c of children) node.append(c);
  return node;
}

/** Each reason: what was found, in plain words, and what would help. */
const REASONS = {
  no_gamepad: () => ["This study needs a gamepad, and none is connected.",
    "Plug in a gamepad (USB or Bluetooth), press one of its buttons, then try again."],
  rtt_high: (r) => [r.measured === null
    ? "The connection to the study server could not be measured."
    : `Your connection is too slow for this task: a signal takes ${Math.round(r.measured)} ms to reach the study server and come back (this study needs at most ${Math.round(r.limit)} ms).`,
  "Close other tabs and anything downloading or streaming, move closer to your Wi-Fi router or use a wired connection, then try again."],
  fps_low: (r) => [r.measured === null
    ? "Your browser's frame rate could not be measured."
    : `Your browser draws only ${Math.round(r.measured)} pictures a second (this study needs at least ${Math.round(r.limit)}).`,
  "Close other tabs and programs, plug in your laptop's charger, keep this window in front, then try again."],
  window_small: (r) => [`This window is too small (${r.measured.join(" × ")} pixels; this study needs at least ${r.limit.join(" × ")}).`,
    "Make the window larger or full screen (F11), then try again."],
  stick_drift: (r) => [`Your gamepad's left stick does not rest in its centre (it reads ${Number(r.measured).toFixed(2)} when released), so it would steer by itself.`,
    "Let go of the stick during the check. If that does not help, try another gamepad."],
};

/** The reasons as a list: what was found and (while a try is left) what would help. */
function reasonItems(reasons, withHelp = true) {
  return el("ul", { class: "check-reasons" }, ...reasons.map((r) => {
    const [found, help] = (REASONS[r.code] || (() => [r.message, ""]))(r);
    return el("li", { "data-reason": r.code }, el("strong", {}, found), withHelp ? ` ${help}` : "");
  }));
}

/** The check screen: measuring, waiting for the server, or why it failed and "Try again". */
export function renderCheck(f, out, env, continueHint) {
  const c = f.check;
  out.title("Checking your device and connection");
  if (!c || c.measuring || !c.result) {
    out.body(el("p", {}, "This takes 3 seconds and needs nothing from you."),
      el("p", { class: "big-instruction" }, el("strong", {}, f.device === "gamepad"
        ? "Please let go of the gamepad's sticks." : "Please wait.")));
    out.note(c && !c.measuring ? "Checking the result…" : "Measuring…");
    return;
  }
  const r = c.result;
  out.title("Your setup does not meet this study's requirements yet");
  out.body(reasonItems(r.reasons));
  out.body(el("p", {}, r.retries_left === 1
    ? "You can try once more."
    : `You can try ${r.retries_left} more times.`));
  out.action("Try again", ...continueHint(f, "to check again"));
}

/** The end screen of a participant screened out: why, and the study's code or redirect. */
export function renderScreenedOut(f, out, env) {
  const s = f.screenedOut || { reasons: [] };
  out.title("Thank you: this study cannot run on your setup");
  out.body(reasonItems(s.reasons, false));
  out.body(el("p", {}, "No flight was recorded; only the result of this check is kept."));
  const c = s.completion;
  if (!c) {
    out.body(el("p", {}, "You can close this tab now."));
    return;
  }
  if (c.text) out.body(el("p", {}, c.text));
  if (c.code) {
    out.body(el("p", {}, "Your code:"),
      el("p", { class: "completion-code", id: "completion-code", "data-code": c.code }, c.code));
  }
  if (c.redirect) {
    out.body(el("p", {}, `You will be taken back to the panel in ${Math.round(c.redirect_after)} s.`),
      el("p", {}, el("a", { class: "completion-link", id: "completion-link", href: c.redirect }, "Go back now")));
  } else if (c.code) {
    out.body(el("p", {}, "Copy this code into the panel's page; then you can close this tab."));
  }
}

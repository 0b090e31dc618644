// Participant flow: an explicit screen state machine driven by server messages and by the
// participant's "continue" presses (gamepad button, Enter/Space, or the panel button).
//
//   connecting -> welcome -> press -> [calibrate] -> instructions -> ready -> countdown -> running
//        ^   \                                                        ^                      |
//        |    elsewhere (link open in another tab: retrying)          +-- feedback <---------+
//        |  (reconnect: hello again, resume at ready)
//        +------------------------------------------------------------------ done / refused
//
// The server owns the protocol position: after a reload or a reconnect it says, in `hello`
// and `trial`, where the participant is, and the page simply follows. What each screen says
// is in screens.js; the authority indicator's colours and words in authority.js.

import { indicator, loadError } from "./authority.js";
import { inputMapping } from "./controls.js";
import { Demo } from "./demo.js";
import { StickCalibration } from "./input.js";
import { PRACTICE_LABEL, SCREENS } from "./screens.js";

export const Screen = Object.freeze({
  CONNECTING: "connecting",
  ELSEWHERE: "elsewhere",
  WELCOME: "welcome",
  PRESS: "press",
  CALIBRATE: "calibrate",
  INSTRUCTIONS: "instructions",
  READY: "ready",
  COUNTDOWN: "countdown",
  RUNNING: "running",
  FEEDBACK: "feedback",
  DONE: "done",
  REFUSED: "refused",
});

const LEAVE = ["done", "refused", "connecting", "elsewhere"]; // reachable from (almost) anywhere
const ALLOWED = {
  connecting: ["welcome", "ready", ...LEAVE],
  elsewhere: ["welcome", "ready", ...LEAVE],
  welcome: ["press", "welcome", ...LEAVE],
  press: ["calibrate", "instructions", ...LEAVE],
  calibrate: ["instructions", ...LEAVE],
  instructions: ["ready", ...LEAVE],
  ready: ["countdown", "ready", "feedback", ...LEAVE],
  countdown: ["running", "feedback", "ready", ...LEAVE],
  running: ["feedback", "ready", ...LEAVE],
  feedback: ["ready", ...LEAVE],
  done: ["done"],
  refused: ["refused", "connecting"],
};

const LOG_SIZE = 400;
// The feedback screen ignores "continue" this long, so a button still pressed from the
// flight (or mashed at touchdown) does not skip the feedback. Its button is disabled and its
// hint names no key meanwhile.
export const FEEDBACK_GUARD_MS = 600;

export class Flow {
  /**
   * @param {{send: (msg: object) => boolean, renderer: object, input: object, doc: Document}} deps
   */
  constructor({ send, renderer, input, doc = document }) {
    this.send = send;
    this.renderer = renderer;
    this.input = input;
    this.doc = doc;
    this.screen = Screen.CONNECTING;
    this.hello = null;
    this.task = null; // hello.task: thresholds, trial length, practice count, mapping
    this.controls = inputMapping(); // replaced by the study's at hello
    this.trial = null; // the announced trial not yet started/finished
    this.lastTrialAnnounced = null; // the trial flown last (the feedback names it)
    this.previousCondition = null;
    this.lastTrialEnd = null;
    this.doneReceived = false;
    this.finishedBefore = false; // done arrived before any trial on this page: completed earlier
    this.device = null; // "gamepad" | "keyboard" once the press step has passed
    this.calibration = null;
    this.readySentAt = null;
    this.lastState = null;
    this.states = 0;
    this.log = []; // last LOG_SIZE server messages, newest last (for diagnostics and tests)
    this.metaSent = false;
    this.showJRatio = false;
    this.showOutcome = true;
    this.refusal = null;

    this.$ = (id) => doc.getElementById(id);
    this.status("");
    this.$("panel-action").addEventListener("click", (e) => {
      // Keyboard activation is handled by the global Enter/Space handler (detail === 0).
      if (e.detail > 0) this.advance();
    });
  }

  // ---- transitions -------------------------------------------------------------------

  go(next) {
    if (!ALLOWED[this.screen].includes(next)) {
      throw new Error(`page flow: cannot go from "${this.screen}" to "${next}"`);
    }
    const prev = this.screen;
    this.screen = next;
    if (next === Screen.READY) this.showTrialOnCanvas(); // the next x0 appears with its card
    if (prev === Screen.INSTRUCTIONS || next === Screen.INSTRUCTIONS) {
      this.renderer.demo = next === Screen.INSTRUCTIONS ? new Demo(this.task, this.controls, this.device) : null;
    }
    if (next !== Screen.RUNNING && next !== Screen.COUNTDOWN) this.hideAuthority();
    this.render();
    this.updateProgress();
  }

  /** The participant pressed continue (button, Enter/Space, gamepad button). */
  advance() {
    if (this.$("panel-action").hidden || this.$("panel-action").disabled) return; // no key works now
    switch (this.screen) {
      case Screen.WELCOME:
        this.go(Screen.PRESS);
        break;
      case Screen.INSTRUCTIONS:
        this.toTrialOrDone();
        break;
      case Screen.READY:
        if (this.trial) this.startTrial();
        break;
      case Screen.FEEDBACK:
        if (this.doneReceived) this.go(Screen.DONE);
        else if (this.trial) this.go(Screen.READY);
        break;
      default:
        break; // nothing to continue on this screen
    }
  }

  /** Any key or any gamepad button, used by the "press any button" step. */
  anyPress(device) {
    if (this.screen !== Screen.PRESS) return false;
    this.device = device;
    if (device === "gamepad" && this.input.needsCalibration()) {
      this.calibration = new StickCalibration();
      this.go(Screen.CALIBRATE);
    } else {
      this.sendMeta();
      this.go(Screen.INSTRUCTIONS);
    }
    return true;
  }

  toTrialOrDone() {
    this.go(this.doneReceived ? Screen.DONE : Screen.READY);
  }

  startTrial() {
    this.send({ type: "ready" });
    this.readySentAt = performance.now();
    this.lastTrialAnnounced = this.trial;
    this.go(Screen.COUNTDOWN);
    this.setHud(null);
  }

  /** Draw the announced trial at its x0, unless the last trial's final frame is on show. */
  showTrialOnCanvas() {
    if (this.trial && this.screen !== Screen.FEEDBACK && this.renderer.trialId !== this.trial.id) {
      this.renderer.setTrial(this.trial);
    }
  }

  sendMeta() {
    const info = this.input.padInfo;
    const msg = { type: "meta", user_agent: navigator.userAgent, input: this.device, controls: this.controls.describe() };
    if (info) {
      msg.gamepad = { id: info.id, mapping: info.mapping, timestamp: info.timestamp };
      msg.calibration = info.mapping === "standard" ? null : this.input.mapping;
    }
    if (this.send(msg) && info) this.metaSent = true;
  }

  // ---- server messages -----------------------------------------------------------------

  record(msg) {
    this.log.push(msg);
    if (this.log.length > LOG_SIZE) this.log.splice(0, this.log.length - LOG_SIZE);
  }

  onHello(msg) {
    this.record(msg);
    if (!msg.task || typeof msg.task !== "object") {
      throw new Error("the server's hello has no \"task\" (thresholds, trial length): the server and this page do not match; reload the page");
    }
    this.hello = msg;
    this.task = msg.task;
    this.controls = inputMapping({ invertX: Boolean(msg.task.invert_x) });
    if (Number.isFinite(msg.task.pad_half_width)) this.renderer.padHalfWidth = msg.task.pad_half_width;
    this.trial = null;
    this.doneReceived = false;
    // Whether J_ratio / the outcome are shown after a trial are study settings (hello.study).
    this.showJRatio = Boolean(msg.study?.show_j_ratio ?? false);
    this.showOutcome = Boolean(msg.study?.show_outcome ?? true);
    this.updateProgress();
    if (this.device) this.sendMeta(); // each connection is a new server session: describe it again
    if (this.screen === Screen.CONNECTING || this.screen === Screen.ELSEWHERE) {
      this.go(this.device ? Screen.READY : Screen.WELCOME); // resume after a reconnect
    } else {
      this.render();
    }
  }

  onTrial(msg) {
    this.record(msg);
    this.trial = msg.trial;
    if (msg.trial.show_j_ratio !== undefined) this.showJRatio = Boolean(msg.trial.show_j_ratio);
    this.showTrialOnCanvas();
    this.updateProgress();
    // A trial announced while we show a running/countdown trial means the server moved
    // on (e.g. the old one was interrupted): follow it.
    if (this.screen === Screen.RUNNING || this.screen === Screen.COUNTDOWN) this.go(Screen.READY);
    else this.render();
  }

  onState(msg) {
    this.states += 1;
    this.lastState = msg;
    this.record(msg);
    if (this.screen === Screen.COUNTDOWN || this.screen === Screen.READY) {
      this.renderer.banner = null;
      this.go(Screen.RUNNING);
    }
    this.renderer.pushState(msg);
    this.setAuthority(Number(msg.theta));
    this.setHud(msg);
  }

  onTrialEnd(msg) {
    this.record(msg);
    this.lastTrialEnd = msg.trial;
    this.previousCondition = this.lastTrialAnnounced?.condition ?? msg.trial?.condition ?? null;
    this.trial = null;
    this.$("hud").textContent = "";
    this.renderer.banner = null;
    if (msg.trial && msg.trial.show_j_ratio !== undefined) this.showJRatio = Boolean(msg.trial.show_j_ratio);
    if (this.hello && this.hello.progress) {
      const p = msg.trial?.progress;
      this.hello.progress.done = Number.isFinite(p?.done)
        ? p.done
        : Math.min(this.hello.progress.total, (this.hello.progress.done ?? 0) + 1);
    }
    this.go(Screen.FEEDBACK);
  }

  onDone(msg) {
    this.record(msg);
    this.doneReceived = true;
    this.finishedBefore = this.lastTrialEnd === null;
    this.trial = null;
    if (this.hello && this.hello.progress) this.hello.progress.done = this.hello.progress.total;
    // Let the participant read the last feedback first; anywhere else finish at once.
    if (this.screen === Screen.FEEDBACK) this.render();
    else this.go(Screen.DONE);
  }

  onError(msg) {
    this.record(msg);
    this.lastError = msg;
    // A refusal's reason is the refusal screen's text; everything else goes to the status line.
    if (!["already_connected", "unknown_participant", "withdrawn"].includes(msg.code)) {
      this.status(`Server: ${msg.message || msg.code || "unspecified error"}`);
    }
    // "already_connected" is expected for a moment after a reload (the old socket is still
    // closing on the server); the transport retries, so it is not a page problem.
    if (msg.code !== "already_connected") console.warn(`hsc server error ${msg.code}: ${msg.message}`);
  }

  /** Connection status from the transport. */
  onConnection(st) {
    const node = this.$("connection");
    node.dataset.state = st.state;
    const retry = `retrying in ${Math.ceil((st.delay || 0) / 1000)} s`;
    const labels = {
      connecting: "Connecting…",
      open: "Connected",
      reconnecting: st.code === 4409 ? `Open in another tab – ${retry}` : `Connection lost – ${retry}`,
      refused: "Disconnected",
      closed: "Finished",
    };
    node.textContent = labels[st.state] || st.state;
    if (st.state === "reconnecting" && this.screen !== Screen.DONE) {
      this.renderer.banner = null;
      this.retryText = ` (next try in ${Math.ceil((st.delay || 0) / 1000)} s)`;
      const next = st.code === 4409 ? Screen.ELSEWHERE : Screen.CONNECTING;
      if (this.screen !== next || next === Screen.ELSEWHERE) this.go(next);
    } else if (st.state === "refused" && this.screen !== Screen.DONE) {
      this.refusal = { code: st.code, message: this.lastError?.message || st.reason || "" };
      this.go(Screen.REFUSED);
    } else if (st.state === "open") {
      this.status("");
    }
  }

  status(text) {
    // A page that could not load its authority table says so until it is reloaded.
    this.$("status").textContent = [loadError, text].filter(Boolean).join(" · ");
  }

  // ---- per-frame -------------------------------------------------------------------------

  /** Called once per animation frame with the polled input. */
  frame(now, polled) {
    if (polled.pressed) {
      if (!this.anyPress("gamepad")) this.advance();
    }
    if (this.screen === Screen.CALIBRATE) {
      const axes = this.input.rawAxes();
      const mapping = axes && this.calibration.update(axes);
      if (mapping) {
        this.input.setCalibration(mapping);
        this.sendMeta(); // now with the calibrated mapping
        this.go(Screen.INSTRUCTIONS);
      } else if (this.calibration.step !== this._calStep) {
        this._calStep = this.calibration.step;
        this.render();
      }
    }
    if (this.screen === Screen.COUNTDOWN) {
      const total = Number(this.trial?.countdown ?? 0);
      const left = total - (now - this.readySentAt) / 1000;
      this.renderer.banner = left > 0 ? String(Math.ceil(left)) : null;
    }
  }

  /** Whether input should be streamed to the server now. */
  wantsInput() {
    return this.screen === Screen.COUNTDOWN || this.screen === Screen.RUNNING;
  }

  /** The plant input for this frame's stick ([right, up]): the study's mapping. */
  inputFor(stick) {
    return this.controls.toInput(stick);
  }

  // ---- what the screens need to know ------------------------------------------------------

  isExpert() {
    return this.hello?.role === "expert";
  }

  isPractice(trial) {
    return trial?.condition === "practice";
  }

  practiceTotal() {
    return this.isExpert() ? 0 : Number(this.task?.practice_trials ?? 0);
  }

  /** Scored trials of the protocol (the total without the practice block). */
  scoredTotal() {
    const total = this.hello?.progress?.total;
    return Number.isFinite(total) ? total - this.practiceTotal() : null;
  }

  /** "Practice 2 of 3" or "Trial 4 of 30" (the server's `index` is 0-based over both). */
  trialName(trial) {
    const n = this.practiceTotal();
    if (this.isPractice(trial)) return `Practice ${trial.index + 1} of ${n}`;
    return `Trial ${trial.index - n + 1} of ${this.scoredTotal() ?? "?"}`;
  }

  blockChanged(trial) {
    return this.previousCondition !== null && trial.condition !== this.previousCondition && !this.isExpert();
  }

  progressSentence() {
    const p = this.hello.progress;
    const n = this.practiceTotal();
    if (n > 0 && p.done < n) return `You have completed ${p.done} of ${n} practice trials. You continue with the next one.`;
    const scored = p.done - n;
    return `You have completed ${n > 0 ? "the practice and " : ""}${scored} of ${this.scoredTotal()} trials. You continue with the next one.`;
  }

  /** The final state on show (feedback): x and tilt at touchdown, height when time ran out. */
  lastSeen() {
    const x = this.lastState?.x;
    return x ? { x: x[0], height: x[1], tilt: Math.abs(x[4]) } : {};
  }

  // ---- DOM -------------------------------------------------------------------------------

  setAuthority(theta) {
    const condition = this.lastTrialAnnounced?.condition ?? this.trial?.condition;
    const node = this.$("authority");
    if (!condition) return;
    const ind = indicator(condition, theta);
    node.hidden = !ind.show;
    node.dataset.theta = String(ind.theta);
    node.dataset.condition = condition;
    node.dataset.color = ind.color ?? "";
    node.dataset.label = ind.label;
    if (ind.color) node.style.setProperty("--theta-color", ind.color);
    node.querySelector(".label").textContent = ind.label;
  }

  hideAuthority() {
    this.$("authority").hidden = true;
  }

  setHud(msg) {
    const hud = this.$("hud");
    const parts = [];
    if (this.isPractice(this.lastTrialAnnounced)) parts.push(PRACTICE_LABEL);
    if (msg) {
      const seconds = Number(this.task?.trial_seconds);
      const t = Number(msg.t);
      if (Number.isFinite(seconds) && Number.isFinite(t)) parts.push(`Time left ${Math.max(0, seconds - t).toFixed(1)} s`);
      // The server held zero input for this tick (none arrived in time, or the tab was hidden).
      if (msg.stale) parts.push("no input received");
    }
    hud.textContent = parts.join(" · ");
    hud.dataset.stale = String(Boolean(msg?.stale));
    hud.dataset.practice = String(this.isPractice(this.lastTrialAnnounced));
  }

  updateProgress() {
    const p = this.hello?.progress;
    const node = this.$("progress");
    if (!p || !Number.isFinite(p.total)) {
      node.textContent = "Trial – of –";
      return;
    }
    node.dataset.done = String(p.done);
    node.dataset.total = String(p.total);
    if (this.doneReceived || p.done >= p.total) {
      node.textContent = `All ${this.scoredTotal()} trials complete`;
      return;
    }
    // On the feedback screen the bar still names the trial just flown.
    const shown = this.screen === Screen.FEEDBACK ? this.lastTrialAnnounced : this.trial;
    if (shown) {
      node.textContent = this.trialName(shown);
    } else {
      const next = { index: p.done, condition: p.done < this.practiceTotal() ? "practice" : "" };
      node.textContent = this.trialName(next);
    }
  }

  render() {
    const panel = this.$("panel");
    const title = this.$("panel-title");
    const body = this.$("panel-body");
    const action = this.$("panel-action");
    const hint = this.$("panel-hint");
    panel.dataset.screen = this.screen;
    this.doc.body.dataset.screen = this.screen;
    panel.hidden = false;
    action.hidden = true;
    action.disabled = false;
    clearTimeout(this._guardTimer);
    hint.replaceChildren();
    body.replaceChildren();
    title.textContent = "";
    let hintNodes = [];
    const out = {
      title: (text) => { title.textContent = text; },
      body: (...nodes) => body.append(...nodes),
      action: (label, ...hintParts) => {
        action.textContent = label;
        action.hidden = false;
        hintNodes = hintParts;
      },
      note: (text) => { hint.textContent = text; },
      hidePanel: () => { panel.hidden = true; },
      guard: () => this._guard(action),
    };
    SCREENS[this.screen](this, out);
    // The hint names a key only while the button (and so the key) works.
    if (!action.hidden && !action.disabled) hint.append(...hintNodes);
    if (!action.hidden && !action.disabled && !panel.hidden && this.doc.activeElement !== action) {
      action.focus({ preventScroll: true });
    }
  }

  /** Hold the feedback's button for FEEDBACK_GUARD_MS after it first shows, then render again. */
  _guard(action) {
    if (this.feedbackFor !== this.lastTrialEnd) {
      this.feedbackFor = this.lastTrialEnd;
      this.guardUntil = performance.now() + FEEDBACK_GUARD_MS;
    }
    const wait = this.guardUntil - performance.now();
    if (wait > 0 && !action.hidden) {
      action.disabled = true;
      this._guardTimer = setTimeout(() => this.render(), wait + 5);
    }
  }
}

// The participant page's DOM: the view of the screen state machine (flow.js).
//
// The flow decides *which* screen and keeps what the participant has seen; this module puts
// it on the page (the panel, the HUD, the progress bar, the authority indicator, the canvas's
// demo and trial), with one render function per screen (screens.js: the words).

import { indicator, loadError } from "./authority.js";
import { Demo } from "./demo.js";
import { keyboardError } from "./keyboard.js";
import { ScreenFlow } from "./flow.js";
import { Hud } from "./hud.js";
import { QuestionnaireForm } from "./questionnaire_form.js";
import { Close, Screen } from "./screen_states.js";
import { PRACTICE_LABEL, SCREENS } from "./screens.js";

// The feedback screen ignores "continue" this long, so a button still pressed from the
// flight (or mashed at touchdown) does not skip the feedback. Its button is disabled and its
// hint names no key meanwhile.
export const FEEDBACK_GUARD_MS = 600;

const CONNECTION_LABELS = {
  connecting: () => "Connecting…",
  open: () => "Connected",
  reconnecting: (st, retry) => (st.code === Close.ELSEWHERE ? `Open in another tab – ${retry}` : `Connection lost – ${retry}`),
  refused: () => "Disconnected",
  closed: () => "Finished",
};

export class ParticipantPage {
  /**
   * @param {{send: (msg: object) => boolean, renderer: object, input: object, doc?: Document}} deps
   */
  constructor({ send, renderer, input, doc = document }) {
    this.send = send;
    this.renderer = renderer;
    this.input = input;
    this.doc = doc;
    this.metaSent = false;
    this.calStep = null; // the calibration step on show
    this.feedbackFor = null; // the trial end whose feedback guard runs
    this.guardUntil = 0;
    this.guardTimer = null;
    this.redirectTimer = null; // the end screen's way back to the panel
    this.$ = (id) => doc.getElementById(id);
    this.hud = new Hud(this.$("hud"));
    this.flow = new ScreenFlow({
      send,
      needsCalibration: () => input.needsCalibration(),
      view: {
        entered: (prev, next) => this.entered(prev, next),
        render: () => this.render(),
        progress: () => this.updateProgress(),
        status: (text) => this.status(text),
        describe: () => this.sendMeta(),
        tick: (msg) => this.tick(msg),
        trialEnded: () => {
          this.hud.clear();
          this.renderer.banner = null;
        },
      },
    });
    this.form = new QuestionnaireForm({
      doc, input, advance: () => this.advance(), submit: (answers) => this.flow.submitAnswers(answers),
    });
    this.status("");
    this.$("panel-action").addEventListener("click", (e) => {
      // Keyboard activation is handled by the global Enter/Space handler (detail === 0).
      if (e.detail > 0) this.advance();
    });
  }

  /** Continue, if the panel's button (and so the key it names) works now. */
  advance() {
    if (this.$("panel-action").hidden || this.$("panel-action").disabled) return;
    if (this.flow.screen === Screen.QUESTIONNAIRE) {
      this.form.submit();
      return;
    }
    this.flow.advance();
    if (this.flow.screen === Screen.COUNTDOWN) this.setHud(null);
  }

  entered(prev, next) {
    if (next === Screen.READY) this.showTrialOnCanvas(); // the next x0 appears with its card
    if (next === Screen.COUNTDOWN) this.hud.startTrial();
    if (prev === Screen.INSTRUCTIONS || next === Screen.INSTRUCTIONS) {
      const f = this.flow;
      this.renderer.demo = next === Screen.INSTRUCTIONS ? new Demo(f.task, f.controls, f.device) : null;
    }
    if (next === Screen.RUNNING || next === Screen.CONNECTING || next === Screen.ELSEWHERE) this.renderer.banner = null;
    if (next !== Screen.RUNNING && next !== Screen.COUNTDOWN) this.hideAuthority();
    const c = this.flow.completion;
    if ((next === Screen.DONE || next === Screen.SCREENED_OUT) && c?.redirect && this.redirectTimer === null) {
      const go = () => this.doc.defaultView.location.assign(c.redirect);
      this.redirectTimer = setTimeout(go, Math.max(0, Number(c.redirect_after) || 0) * 1000);
    }
  }

  /** Draw the announced trial at its x0, unless the last trial's final frame is on show. */
  showTrialOnCanvas() {
    const f = this.flow;
    if (f.trial && f.screen !== Screen.FEEDBACK && this.renderer.trialId !== f.trial.id) {
      this.renderer.setTrial(f.trial);
    }
  }

  /** Describe the device to the server (meta): at the press step, after calibration, per connection. */
  sendMeta() {
    const info = this.input.padInfo;
    const f = this.flow;
    const msg = { type: "meta", user_agent: navigator.userAgent, input: f.device, controls: f.controls.describe() };
    if (info) {
      msg.gamepad = { id: info.id, mapping: info.mapping, timestamp: info.timestamp };
      msg.calibration = info.mapping === "standard" ? null : this.input.mapping;
    }
    if (this.send(msg) && info) this.metaSent = true;
  }

  // ---- server messages and connection status ------------------------------------------

  onHello(msg) {
    this.renderer.setField(msg.task); // the plant's walls, ground, ceiling and pad
    this.flow.onHello(msg);
  }

  onTrial(msg) {
    this.flow.onTrial(msg);
    this.showTrialOnCanvas();
  }

  tick(msg) {
    this.renderer.pushState(msg);
    this.setAuthority(Number(msg.theta));
    this.setHud(msg);
  }

  onError(msg) {
    this.flow.onError(msg);
    // "already_connected" is expected for a moment after a reload (the old socket is still
    // closing on the server); the transport retries, so it is not a page problem.
    if (msg.code !== "already_connected") console.warn(`hsc server error ${msg.code}: ${msg.message}`);
  }

  onConnection(st) {
    const node = this.$("connection");
    node.dataset.state = st.state;
    const label = CONNECTION_LABELS[st.state];
    node.textContent = label ? label(st, `retrying in ${Math.ceil((st.delay || 0) / 1000)} s`) : st.state;
    this.flow.onConnection(st);
  }

  status(text) {
    // A page that could not load its authority table says so until it is reloaded.
    this.$("status").textContent = [loadError, keyboardError, text].filter(Boolean).join(" · ");
  }

  // ---- per frame ----------------------------------------------------------------------------

  /** Called once per animation frame with the polled input. */
  frame(now, polled) {
    const f = this.flow;
    if (f.screen === Screen.QUESTIONNAIRE) this.form.pad(now, polled);
    else if (polled.pressed && !f.anyPress("gamepad")) this.advance();
    if (f.screen === Screen.CALIBRATE) {
      const axes = this.input.rawAxes();
      const mapping = axes && f.calibration.update(axes);
      if (mapping) {
        this.input.setCalibration(mapping);
        f.calibrated();
      } else if (f.calibration.step !== this.calStep) {
        this.calStep = f.calibration.step;
        this.render();
      }
    }
    if (f.screen === Screen.COUNTDOWN) {
      const left = f.countdownLeft(now);
      this.renderer.banner = left > 0 ? String(Math.ceil(left)) : null;
    }
  }

  // ---- DOM -------------------------------------------------------------------------------

  setAuthority(theta) {
    const condition = this.flow.shownCondition();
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
    const f = this.flow;
    this.hud.show({ practice: f.isPractice(f.lastTrialAnnounced), label: PRACTICE_LABEL, task: f.task, msg });
  }

  updateProgress() {
    const p = this.flow.hello?.progress;
    const node = this.$("progress");
    if (p && Number.isFinite(p.total)) {
      node.dataset.done = String(p.done);
      node.dataset.total = String(p.total);
    }
    node.textContent = this.flow.progressText();
  }

  render() {
    const f = this.flow;
    const panel = this.$("panel");
    const title = this.$("panel-title");
    const body = this.$("panel-body");
    const action = this.$("panel-action");
    const hint = this.$("panel-hint");
    panel.dataset.screen = f.screen;
    this.doc.body.dataset.screen = f.screen;
    panel.hidden = false;
    action.hidden = true;
    action.disabled = false;
    clearTimeout(this.guardTimer);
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
      guard: () => this.guard(action),
    };
    SCREENS[f.screen](f, out, { padInfo: this.input.padInfo, walls: [...this.hud.walls] });
    for (const input of body.querySelectorAll('input[type="range"]')) {
      // A click where the value already is (the middle) changes nothing, so no "input": pointerup too.
      for (const kind of ["input", "pointerup"]) input.addEventListener(kind, () => this.form.touched(input));
    }
    // Keys inside the questionnaire's form are the form's (arrows move a slider or a radio
    // button, letters type): they stop here, before the page's flight keys (which cancel them).
    body.querySelector(".questionnaire")?.addEventListener("keydown", (e) => {
      e.stopPropagation();
      if (!e.isComposing && !e.repeat) this.form.key(e);
    });
    // The hint names a key only while the button (and so the key) works.
    if (!action.hidden && !action.disabled) hint.append(...hintNodes);
    const first = body.querySelector(".q-item input, .q-item textarea");
    if (first) first.focus({ preventScroll: true }); // a questionnaire starts at its first question
    else if (!action.hidden && !action.disabled && !panel.hidden && this.doc.activeElement !== action) {
      action.focus({ preventScroll: true });
    }
  }

  /** Hold the feedback's button for FEEDBACK_GUARD_MS after it first shows, then render again. */
  guard(action) {
    const f = this.flow;
    if (this.feedbackFor !== f.lastTrialEnd) {
      this.feedbackFor = f.lastTrialEnd;
      this.guardUntil = performance.now() + FEEDBACK_GUARD_MS;
    }
    const wait = this.guardUntil - performance.now();
    if (wait > 0 && !action.hidden) {
      action.disabled = true;
      this.guardTimer = setTimeout(() => this.render(), wait + 5);
    }
  }
}

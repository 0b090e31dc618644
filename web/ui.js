// The participant page's DOM: the view of the screen state machine (flow.js).
//
// The flow decides *which* screen and keeps what the participant has seen; this module puts
// it on the page (the panel, the HUD, the progress bar, the authority indicator, the canvas's
// demo and trial), with one render function per screen (screens.js: the words).

import { indicator, loadError } from "./authority.js";
import { Demo } from "./demo.js";
import { keyboardError } from "./keyboard.js";
import { Close, Screen, ScreenFlow } from "./flow.js";
import { Hud } from "./hud.js";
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
    this.padStick = { at: 0, dir: null }; // the questionnaire's stick steps (edge + repeat)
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
      this.submitQuestionnaire();
      return;
    }
    this.flow.advance();
    if (this.flow.screen === Screen.COUNTDOWN) this.setHud(null);
  }

  // ---- questionnaires (mouse, keyboard or gamepad) -----------------------------------------

  /** The questionnaire's item boxes, in order. */
  items() {
    return [...this.$("panel-body").querySelectorAll(".q-item")];
  }

  /** The answers on the form: item id -> number, text or null (not answered). */
  answers() {
    const out = {};
    for (const box of this.items()) {
      const id = box.dataset.item;
      if (box.dataset.type === "slider") {
        const input = box.querySelector("input");
        out[id] = input.dataset.touched === "true" ? Number(input.value) : null;
      } else if (box.dataset.type === "likert") {
        const checked = box.querySelector("input:checked");
        out[id] = checked ? Number(checked.value) : null;
      } else {
        const text = box.querySelector("textarea").value;
        out[id] = text.trim() ? text : null;
      }
    }
    return out;
  }

  submitQuestionnaire() {
    const answers = this.answers();
    const missing = this.items().filter((b) => b.dataset.required === "true" && answers[b.dataset.item] === null);
    for (const b of this.items()) b.dataset.missing = String(missing.includes(b));
    if (missing.length) {
      this.$("panel-hint").textContent = `Please answer every question (${missing.length} left).`;
      this.focusItem(missing[0]);
      return;
    }
    this.flow.submitAnswers(answers);
  }

  focusItem(box) {
    const target = box.querySelector("input:checked") || box.querySelector("input, textarea");
    target.focus({ preventScroll: false });
    box.scrollIntoView({ block: "nearest" });
  }

  /** The item box holding the focus (-1: none, e.g. the submit button). */
  focusedIndex() {
    return this.items().findIndex((b) => b.contains(this.doc.activeElement));
  }

  /** Move the focus `by` items (past the last: the submit button). */
  moveFocus(by) {
    const items = this.items();
    const at = this.focusedIndex();
    const next = at < 0 ? (by > 0 ? items.length : items.length - 1) : at + by;
    if (next >= items.length) this.$("panel-action").focus();
    else this.focusItem(items[Math.max(0, next)]);
  }

  /** Change the focused item's answer by `steps` (slider: 5 points a step; Likert: one point). */
  nudge(steps) {
    const box = this.items()[this.focusedIndex()];
    if (!box) return;
    if (box.dataset.type === "slider") {
      const input = box.querySelector("input");
      input.value = String(Math.max(0, Math.min(100, Number(input.value) + 5 * steps)));
      this.touched(input);
      input.focus();
    } else if (box.dataset.type === "likert") {
      const radios = [...box.querySelectorAll("input")];
      const at = radios.findIndex((r) => r.checked);
      const next = radios[Math.max(0, Math.min(radios.length - 1, at < 0 ? Math.floor(radios.length / 2) : at + steps))];
      next.checked = true;
      next.focus();
    }
  }

  /** A slider the participant moved: it counts as answered and shows its value. */
  touched(input) {
    input.dataset.touched = "true";
    input.setAttribute("aria-valuetext", input.value);
    const out = input.closest(".q-item").querySelector(".q-value");
    if (out) out.textContent = input.value;
  }

  /** A key on the questionnaire screen: Enter goes to the next question (or submits on the
   * button); in a text box it is a new line. Arrows, Tab, Space work as in any form. */
  questionnaireKey(e) {
    if (e.key !== "Enter" || e.target?.tagName === "TEXTAREA") return;
    e.preventDefault();
    if (this.doc.activeElement === this.$("panel-action")) this.advance();
    else this.moveFocus(1);
  }

  /** The gamepad on the questionnaire screen: the stick steps (once, then every 300 ms while held). */
  questionnairePad(now, polled) {
    // Arrow keys also move the stick: those are the form's own (a slider's, a radio group's).
    const fromPad = polled.source === "gamepad" && this.input.held.size === 0;
    const [x, y] = fromPad ? polled.stick : [0, 0];
    const dir = Math.abs(y) > 0.6 ? (y > 0 ? "up" : "down") : Math.abs(x) > 0.6 ? (x > 0 ? "right" : "left") : null;
    const st = this.padStick;
    if (dir !== st.dir || (dir && now - st.at > 300)) {
      st.dir = dir;
      st.at = now;
      if (dir === "up") this.moveFocus(-1);
      else if (dir === "down") this.moveFocus(1);
      else if (dir) this.nudge(dir === "right" ? 1 : -1);
    }
    if (polled.pressed) {
      if (this.doc.activeElement === this.$("panel-action")) this.advance();
      else this.moveFocus(1);
    }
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
    if (f.screen === Screen.QUESTIONNAIRE) this.questionnairePad(now, polled);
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
      for (const kind of ["input", "pointerup"]) input.addEventListener(kind, () => this.touched(input));
    }
    // Keys inside the questionnaire's form are the form's (arrows move a slider or a radio
    // button, letters type): they stop here, before the page's flight keys (which cancel them).
    body.querySelector(".questionnaire")?.addEventListener("keydown", (e) => {
      e.stopPropagation();
      if (!e.isComposing && !e.repeat) this.questionnaireKey(e);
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

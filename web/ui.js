// Participant flow: an explicit screen state machine driven by server messages and by the
// participant's "continue" presses (gamepad button, Enter/Space, or the panel button).
//
//   connecting -> welcome -> press -> [calibrate] -> ready -> countdown -> running
//        ^                                             ^                     |
//        |  (reconnect: hello again, resume at ready)  +------ feedback <----+
//        +------------------------------------------------------ done / refused
//
// The server owns the protocol position: after a reload or a reconnect it says, in
// `hello` and `trial`, where the participant is, and the page simply follows.

import { authorityColor } from "./renderer.js";
import { StickCalibration } from "./input.js";

export const Screen = Object.freeze({
  CONNECTING: "connecting",
  WELCOME: "welcome",
  PRESS: "press",
  CALIBRATE: "calibrate",
  READY: "ready",
  COUNTDOWN: "countdown",
  RUNNING: "running",
  FEEDBACK: "feedback",
  DONE: "done",
  REFUSED: "refused",
});

const ALLOWED = {
  connecting: ["welcome", "ready", "done", "refused", "connecting"],
  welcome: ["press", "done", "refused", "connecting", "welcome"],
  press: ["calibrate", "ready", "done", "refused", "connecting"],
  calibrate: ["ready", "done", "refused", "connecting"],
  ready: ["countdown", "ready", "feedback", "done", "refused", "connecting"],
  countdown: ["running", "feedback", "ready", "done", "refused", "connecting"],
  running: ["feedback", "ready", "done", "refused", "connecting"],
  feedback: ["countdown", "ready", "done", "refused", "connecting"],
  done: ["done"],
  refused: ["refused", "connecting"],
};

const LOG_SIZE = 400;
// The feedback screen ignores "continue" this long, so a button still pressed from the
// flight (or mashed at touchdown) does not skip the feedback and start the next trial.
export const FEEDBACK_GUARD_MS = 600;

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  for (const c of children) node.append(c);
  return node;
}

function para(...children) {
  return el("p", {}, ...children);
}

const kbd = (text) => el("kbd", {}, text);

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
    this.trial = null; // the announced trial not yet started/finished
    this.lastTrialEnd = null;
    this.doneReceived = false;
    this.device = null; // "gamepad" | "keyboard" once the press step has passed
    this.calibration = null;
    this.readySentAt = null;
    this.lastState = null;
    this.states = 0;
    this.log = []; // last LOG_SIZE server messages, newest last (for diagnostics and tests)
    this.metaSent = false;
    this.showJRatio = false;

    this.$ = (id) => doc.getElementById(id);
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
    this.screen = next;
    this.render();
    this.updateProgress();
  }

  /** The participant pressed continue (button, Enter/Space, gamepad button). */
  advance() {
    switch (this.screen) {
      case Screen.WELCOME:
        this.go(Screen.PRESS);
        break;
      case Screen.READY:
      case Screen.FEEDBACK:
        if (this.$("panel-action").disabled) break; // feedback guard
        if (this.doneReceived) this.go(Screen.DONE);
        else if (this.trial) this.startTrial();
        break;
      default:
        break; // nothing to continue on this screen
    }
  }

  /** Any key or any gamepad button, used by the "press any button" step. */
  anyPress(device) {
    if (this.screen !== Screen.PRESS) return false;
    this.device = device;
    if (device === "keyboard") this.sendMeta();
    if (device === "gamepad" && this.input.needsCalibration()) {
      this.calibration = new StickCalibration();
      this.go(Screen.CALIBRATE);
    } else {
      if (device === "gamepad") this.sendMeta();
      this.toTrialOrDone();
    }
    return true;
  }

  toTrialOrDone() {
    if (this.doneReceived) this.go(Screen.DONE);
    else this.go(Screen.READY);
  }

  startTrial() {
    this.send({ type: "ready" });
    this.readySentAt = performance.now();
    this.go(Screen.COUNTDOWN);
  }

  sendMeta() {
    const info = this.input.padInfo;
    const msg = { type: "meta", user_agent: navigator.userAgent, input: this.device };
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
    this.hello = msg;
    this.trial = null;
    this.doneReceived = false;
    // Whether J_ratio is shown is a study setting; accept it from hello, its study or settings.
    this.showJRatio = Boolean(msg.show_j_ratio ?? msg.study?.show_j_ratio ?? msg.settings?.show_j_ratio ?? false);
    // Landed / crashed after each trial is a study setting too (default: shown).
    this.showOutcome = Boolean(msg.study?.show_outcome ?? true);
    this.updateProgress();
    if (this.device) this.sendMeta(); // each connection is a new server session: describe it again
    if (this.screen === Screen.CONNECTING) {
      this.go(this.device ? Screen.READY : Screen.WELCOME); // resume after a reconnect
    } else {
      this.render();
    }
  }

  onTrial(msg) {
    this.record(msg);
    this.trial = msg.trial;
    if (msg.trial.show_j_ratio !== undefined) this.showJRatio = Boolean(msg.trial.show_j_ratio);
    this.renderer.setTrial(msg.trial);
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
    this.lastTrialIndex = Number.isFinite(msg.trial?.index) ? msg.trial.index : this.trial?.index;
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
    this.updateProgress();
    this.go(Screen.FEEDBACK);
  }

  onDone(msg) {
    this.record(msg);
    this.doneReceived = true;
    this.trial = null;
    if (this.hello && this.hello.progress) this.hello.progress.done = this.hello.progress.total;
    // Let the participant read the last feedback first; anywhere else finish at once.
    if (this.screen === Screen.FEEDBACK) this.render();
    else this.go(Screen.DONE);
  }

  onError(msg) {
    this.record(msg);
    this.lastError = msg;
    const text = `Server: ${msg.message || msg.code || "unspecified error"}`;
    this.status(text);
    // "already_connected" is expected for a moment after a reload (the old socket is still
    // closing on the server); the transport retries, so it is not a page problem.
    if (msg.code !== "already_connected") console.warn(`hsc server error ${msg.code}: ${msg.message}`);
  }

  /** Connection status from the transport. */
  onConnection(st) {
    const node = this.$("connection");
    node.dataset.state = st.state;
    const labels = {
      connecting: "Connecting…",
      open: "Connected",
      reconnecting: st.code === 4409
        ? `Open in another tab – retrying in ${Math.ceil((st.delay || 0) / 1000)} s`
        : `Connection lost – retrying in ${Math.ceil((st.delay || 0) / 1000)} s`,
      refused: "Disconnected",
      closed: "Finished",
    };
    node.textContent = labels[st.state] || st.state;
    if (st.state === "reconnecting" && this.screen !== Screen.DONE) {
      this.renderer.banner = null;
      if (this.screen !== Screen.CONNECTING) this.go(Screen.CONNECTING);
    } else if (st.state === "refused" && this.screen !== Screen.DONE) {
      this.refusal = this.lastError?.message || st.reason || `the server closed the connection (code ${st.code})`;
      this.go(Screen.REFUSED);
    } else if (st.state === "open") {
      this.status("");
    }
  }

  status(text) {
    this.$("status").textContent = text;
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
        this.toTrialOrDone();
      } else if (this.calibration.step !== this._calStep) {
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

  // ---- DOM -------------------------------------------------------------------------------

  setAuthority(theta) {
    const t = Number.isFinite(theta) ? Math.max(0, Math.min(1, theta)) : 1;
    const color = authorityColor(t);
    const node = this.$("authority");
    node.dataset.theta = String(t);
    node.dataset.color = color;
    node.style.setProperty("--theta-color", color);
    const you = Math.round(t * 100);
    node.querySelector(".label").textContent =
      you === 100 ? "Authority: you 100%" : `Authority: you ${you}% · automation ${100 - you}%`;
  }

  setHud(msg) {
    // trial.T is a number of steps of trial.dt seconds (docs/protocol.md).
    const tr = this.trial;
    if (tr && Number.isFinite(tr.T) && Number.isFinite(tr.dt)) this.trialSeconds = tr.T * tr.dt;
    const t = Number(msg.t);
    const left = Number.isFinite(this.trialSeconds) && Number.isFinite(t)
      ? `Time left ${Math.max(0, this.trialSeconds - t).toFixed(1)} s`
      : "";
    // The server held zero input for this tick (none arrived in time, or the tab was hidden).
    const hud = this.$("hud");
    hud.textContent = msg.stale ? `${left} · no input received` : left;
    hud.dataset.stale = String(Boolean(msg.stale));
  }

  updateProgress() {
    const p = this.hello?.progress;
    const node = this.$("progress");
    if (!p || !Number.isFinite(p.total)) {
      node.textContent = "Trial – of –";
      return;
    }
    // On the feedback screen the bar still names the trial just flown.
    const shown = this.screen === Screen.FEEDBACK && this.lastTrialEnd ? this.lastTrialIndex : this.trial?.index;
    const current = Number.isFinite(shown) ? shown + 1 : Math.min(p.total, p.done + 1);
    node.textContent = this.doneReceived || p.done >= p.total ? `All ${p.total} trials complete` : `Trial ${current} of ${p.total}`;
    node.dataset.done = String(p.done);
    node.dataset.total = String(p.total);
  }

  /** 1-based trial number; the server's `index` is 0-based (docs/protocol.md). */
  trialNumber(trial) {
    return trial.index + 1;
  }

  isExpert() {
    return this.hello?.role === "expert";
  }

  render() {
    const panel = this.$("panel");
    const title = this.$("panel-title");
    const body = this.$("panel-body");
    const action = this.$("panel-action");
    const hint = this.$("panel-hint");
    panel.dataset.screen = this.screen;
    this.doc.body.dataset.screen = this.screen;
    panel.hidden = this.screen === Screen.RUNNING;
    action.hidden = true;
    action.disabled = false;
    clearTimeout(this._guardTimer);
    hint.textContent = "";
    body.replaceChildren();
    const pad = this.device === "gamepad";
    const pressWord = pad ? "press any button" : "press Enter or Space";
    const p = this.hello?.progress;

    switch (this.screen) {
      case Screen.CONNECTING:
        title.textContent = this.hello ? "Reconnecting…" : "Connecting…";
        body.append(para(this.hello
          ? "The connection to the study server was lost. The page reconnects by itself and continues where you left off."
          : "Connecting to the study server."));
        break;
      case Screen.WELCOME: {
        const back = p && p.done > 0;
        title.textContent = back ? "Welcome back" : "Welcome";
        if (this.isExpert()) body.append(el("span", { class: "role-badge" }, "Expert demonstration"));
        if (back) body.append(para(`You have completed ${p.done} of ${p.total} trials. You continue with the next one.`));
        body.append(para("Land the quadrotor gently on the landing pad in the middle of the ground."));
        body.append(el("ul", {},
          el("li", {}, "Left stick left/right tilts and moves the quadrotor sideways."),
          el("li", {}, "Left stick up climbs, down descends."),
          el("li", {}, "No gamepad? Use the arrow keys or ", kbd("W"), kbd("A"), kbd("S"), kbd("D"), "."),
          el("li", {}, this.isExpert()
            ? "Expert demonstration: you fly every trial on your own, without assistance. Your flights are recorded as demonstrations."
            : "An automation may share control with you. The indicator at the lower left shows how much authority you have."),
        ));
        action.textContent = "Continue";
        action.hidden = false;
        hint.append("Press ", kbd("Enter"), " or ", kbd("Space"), " to continue.");
        break;
      }
      case Screen.PRESS:
        title.textContent = "Connect your controller";
        body.append(para("Press any button on your gamepad (or a key on the keyboard)."));
        hint.textContent = "A gamepad only appears to the browser after you press one of its buttons.";
        break;
      case Screen.CALIBRATE: {
        const step = this.calibration.step;
        this._calStep = step;
        title.textContent = "Check your gamepad";
        body.append(para(`Your gamepad (${this.input.padInfo?.id || "unknown"}) does not report the standard layout.`));
        const ask = {
          right: "Push the LEFT stick fully to the RIGHT and hold it.",
          center: "Release the stick.",
          up: "Now push the LEFT stick fully UP and hold it.",
          release: "Release the stick.",
        }[step] || "";
        body.append(el("p", { class: "big-instruction" }, el("strong", {}, ask)));
        break;
      }
      case Screen.READY:
        if (this.doneReceived) break;
        if (!this.trial) {
          title.textContent = "Please wait";
          body.append(para("Waiting for the next trial from the server…"));
        } else {
          title.textContent = `Trial ${this.trialNumber(this.trial)} of ${this.trial.total ?? p?.total ?? "?"}`;
          if (this.isExpert()) body.append(el("span", { class: "role-badge" }, "Expert demonstration"));
          body.append(para("Get ready to land on the pad."));
          action.textContent = "Start";
          action.hidden = false;
          hint.append(pad ? "Press any button on your gamepad, or " : "Press ", kbd("Enter"), " / ", kbd("Space"), " to start.");
        }
        break;
      case Screen.COUNTDOWN:
        panel.hidden = true; // the countdown number is drawn over the field
        break;
      case Screen.FEEDBACK: {
        const r = this.lastTrialEnd || {};
        title.textContent = "Trial finished";
        const [cls, text] = !this.showOutcome ? ["result-hidden", "Well done"]
          : r.landed ? ["result-landed", "Landed on the pad"]
          : r.crashed ? ["result-crashed", "Crashed"]
          : r.touched_down ? ["result-other", "Touched down off the pad"]
          : ["result-other", "Time is up"];
        body.append(el("p", { class: `big-result ${cls}`, "data-result": cls.slice(7) }, el("strong", {}, text)));
        if (this.showJRatio && Number.isFinite(r.j_ratio)) {
          body.append(el("p", { "data-j-ratio": String(r.j_ratio) }, `Cost ratio to the expert (J ratio): ${r.j_ratio.toFixed(2)} (lower is better)`));
        }
        if (this.feedbackFor !== this.lastTrialEnd) {
          // First render of this feedback: hold "continue" for a moment (see FEEDBACK_GUARD_MS).
          this.feedbackFor = this.lastTrialEnd;
          this.guardUntil = performance.now() + FEEDBACK_GUARD_MS;
        }
        const wait = this.guardUntil - performance.now();
        if (wait > 0) {
          action.disabled = true;
          this._guardTimer = setTimeout(() => this.render(), wait + 5);
        }
        if (this.doneReceived) {
          action.textContent = "Finish";
          action.hidden = false;
          hint.append("Press ", kbd("Enter"), pad ? " or any gamepad button" : "", " to finish.");
        } else if (this.trial) {
          action.textContent = `Start trial ${this.trialNumber(this.trial)}`;
          action.hidden = false;
          hint.append(pad ? "Press any gamepad button, or " : "Press ", kbd("Enter"), " / ", kbd("Space"), " for the next trial.");
        } else {
          body.append(para("Waiting for the server…"));
        }
        break;
      }
      case Screen.DONE:
        title.textContent = "Thank you!";
        body.append(para(p ? `You completed all ${p.total} trials.` : "You completed the study."));
        body.append(para("Your data has been saved. You can close this tab now."));
        this.$("progress").textContent = p ? `All ${p.total} trials complete` : "Complete";
        break;
      case Screen.REFUSED:
        title.textContent = "Cannot continue";
        body.append(para(this.refusal || "The server refused the connection."));
        body.append(para("If this page is open in another tab, close that tab and reload this one. Otherwise contact the experimenter."));
        break;
      default:
        break;
    }
    if (!action.hidden && !action.disabled && !panel.hidden && this.doc.activeElement !== action) {
      action.focus({ preventScroll: true });
    }
  }
}

// The participant page's screen state machine, pure: no DOM, no `document`, no `window`.
//
//   connecting -> welcome -> press -> [calibrate] -> [check] -> instructions -> ready -> countdown -> running
//        ^   \                                                        ^                      |
//        |    elsewhere (link open in another tab: retrying)          +-- feedback <---------+
//        |  (reconnect: hello again, resume at ready)                 |       |
//        |                                                            +-- questionnaire (after a block)
//        +------------------------------------------------------------------ done / refused / screened_out
//   (check: the device and connection check, when the server asks for it; check.js)
//
// What moves it: the server's messages (hello, trial, state, trial_end, questionnaire, done,
// error), the
// participant's presses ("any press" on the press step, "continue" elsewhere), the
// transport's connection status (close codes: docs/protocol.md) and the calibration's end.
// The server owns the protocol position: after a reload or a reconnect it says, in `hello`
// and `trial`, where the participant is, and the flow simply follows.
//
// The page (ui.js) is the flow's `view`: it is told when the screen changes and when the
// screen's content changed, and draws it (one render function per screen, screens.js).
// Importable without a page (tests/web/test_flow.py runs it under node).

import { inputMapping } from "./controls.js";
import { StickCalibration } from "./input.js";
import { ALLOWED, Close, Screen } from "./screen_states.js";

const S = Screen;

/** Error codes whose message is the refusal screen's text, not a status-line problem. */
const REFUSAL_ERRORS = ["already_connected", "unknown_participant", "withdrawn"];
const LOG_SIZE = 400;

/** What the flow tells its page; every hook optional (a test passes none). */
const NO_VIEW = Object.freeze({
  entered() {}, // (prev, next): the screen changed
  render() {}, // the current screen's content changed
  progress() {}, // the progress bar's content changed
  status() {}, // (text): the status line
  describe() {}, // send the device description (meta) now
  tick() {}, // (state msg): a state frame arrived (draw it)
  trialEnded() {}, // a trial ended (clear the HUD)
});

export class ScreenFlow {
  /**
   * @param {{send: (msg: object) => boolean, view?: object, needsCalibration?: () => boolean,
   *          now?: () => number}} deps
   */
  constructor({ send, view = {}, needsCalibration = () => false, now = () => performance.now() }) {
    this.send = send;
    this.view = { ...NO_VIEW, ...view };
    this.needsCalibration = needsCalibration;
    this.now = now;
    this.screen = S.CONNECTING;
    this.hello = null;
    this.task = null; // hello.task: thresholds, trial length, practice count, mapping
    this.controls = inputMapping(); // replaced by the study's at hello
    this.trial = null; // the announced trial not yet started/finished
    this.lastTrialAnnounced = null; // the trial flown last (the feedback names it)
    this.previousCondition = null;
    this.lastTrialEnd = null;
    this.lastState = null;
    this.lastError = null;
    this.states = 0;
    this.doneReceived = false;
    this.finishedBefore = false; // done arrived before any trial on this page: completed earlier
    this.questionnaire = null; // the questionnaire to answer next (the server's `questionnaire`)
    this.completion = null; // done.completion: {code, redirect, redirect_after, text}
    this.device = null; // "gamepad" | "keyboard" once the press step has passed
    this.calibration = null; // a StickCalibration on the calibrate screen
    this.check = null; // the server's device check while it is due: {request, result, measuring} (check.js)
    this.screenedOut = null; // screened_out: {reasons, completion}
    this.readySentAt = null;
    this.retryText = ""; // " (next try in 2 s)" while reconnecting
    this.refusal = null; // {code, message} on the refused screen
    this.showJRatio = false;
    this.showOutcome = true;
    this.log = []; // last LOG_SIZE server messages, newest last (for diagnostics and tests)
  }

  // ---- transitions -----------------------------------------------------------------------

  go(next) {
    if (!ALLOWED[this.screen]?.includes(next)) {
      throw new Error(`page flow: cannot go from "${this.screen}" to "${next}"`);
    }
    const prev = this.screen;
    this.screen = next;
    this.view.entered(prev, next);
    this.view.render();
    this.view.progress();
  }

  /** The participant pressed continue (button, Enter/Space, gamepad button). Returns
   * whether the press did something. */
  advance() {
    switch (this.screen) {
      case S.WELCOME:
        this.go(S.PRESS);
        return true;
      case S.CHECK: // "Try again" after a failed check (check.js measures again)
        if (!this.check?.result || this.check.measuring) return false;
        this.check.result = null;
        this.view.render();
        return true;
      case S.INSTRUCTIONS:
        this.go(this.doneReceived ? S.DONE : this.questionnaire ? S.QUESTIONNAIRE : S.READY);
        return true;
      case S.READY:
        if (!this.trial) return false;
        this.send({ type: "ready" });
        this.readySentAt = this.now();
        this.lastTrialAnnounced = this.trial;
        this.go(S.COUNTDOWN);
        return true;
      case S.FEEDBACK:
        if (this.doneReceived) this.go(S.DONE);
        else if (this.questionnaire) this.go(S.QUESTIONNAIRE);
        else if (this.trial) this.go(S.READY);
        else return false;
        return true;
      default:
        return false; // nothing to continue on this screen
    }
  }

  /** Any key or any gamepad button on the "press any button" step; false elsewhere. */
  anyPress(device) {
    if (this.screen !== S.PRESS) return false;
    this.device = device;
    if (device === "gamepad" && this.needsCalibration()) {
      this.calibration = new StickCalibration();
      this.go(S.CALIBRATE);
    } else {
      this.view.describe();
      this.go(this.check ? S.CHECK : S.INSTRUCTIONS);
    }
    return true;
  }

  /** The participant submitted the questionnaire on show: `answers` item id -> value. */
  submitAnswers(answers) {
    const q = this.questionnaire;
    if (this.screen !== S.QUESTIONNAIRE || !q) throw new Error(`page flow: no questionnaire to answer on "${this.screen}"`);
    this.send({ type: "answers", questionnaire: q.id, block: q.block, answers });
    this.questionnaire = null;
    this.go(S.READY); // "Please wait" until the next trial, questionnaire or done
  }

  /** The stick calibration finished (the page has applied its mapping). */
  calibrated() {
    this.view.describe(); // now with the calibrated mapping
    this.go(this.check ? S.CHECK : S.INSTRUCTIONS);
  }

  // ---- server messages -------------------------------------------------------------------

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
    this.controls = inputMapping({ invertX: Boolean(msg.task.invert_x), levelling: Boolean(msg.task.keyboard_levelling) });
    this.trial = null;
    this.questionnaire = null;
    this.check = null; // asked again by this connection if still due
    this.doneReceived = false;
    // Whether J_ratio / the outcome are shown after a trial are study settings (hello.study).
    this.showJRatio = Boolean(msg.study?.show_j_ratio ?? false);
    this.showOutcome = Boolean(msg.study?.show_outcome ?? true);
    this.view.progress();
    if (this.device) this.view.describe(); // each connection is a new server session: describe it again
    if (this.screen === S.CONNECTING || this.screen === S.ELSEWHERE) {
      this.go(this.device ? S.READY : S.WELCOME); // resume after a reconnect
    } else {
      this.view.render();
    }
  }

  onTrial(msg) {
    this.record(msg);
    this.trial = msg.trial;
    if (msg.trial.show_j_ratio !== undefined) this.showJRatio = Boolean(msg.trial.show_j_ratio);
    this.view.progress();
    // A trial announced while we show a running/countdown trial means the server moved
    // on (e.g. the old one was interrupted): follow it.
    if (this.screen === S.RUNNING || this.screen === S.COUNTDOWN) this.go(S.READY);
    else this.view.render();
  }

  onState(msg) {
    this.states += 1;
    this.lastState = msg;
    this.record(msg);
    if (this.screen === S.COUNTDOWN || this.screen === S.READY) this.go(S.RUNNING);
    this.view.tick(msg);
  }

  onTrialEnd(msg) {
    this.record(msg);
    this.lastTrialEnd = msg.trial;
    this.previousCondition = this.lastTrialAnnounced?.condition ?? msg.trial?.condition ?? null;
    this.trial = null;
    if (msg.trial && msg.trial.show_j_ratio !== undefined) this.showJRatio = Boolean(msg.trial.show_j_ratio);
    if (this.hello && this.hello.progress) {
      const p = msg.trial?.progress;
      this.hello.progress.done = Number.isFinite(p?.done)
        ? p.done
        : Math.min(this.hello.progress.total, (this.hello.progress.done ?? 0) + 1);
    }
    this.view.trialEnded();
    this.go(S.FEEDBACK);
  }

  onQuestionnaire(msg) {
    this.record(msg);
    this.questionnaire = msg.questionnaire;
    // After the block's last feedback (or at the welcome, after a reload) it waits for continue.
    if (this.screen === S.READY) this.go(S.QUESTIONNAIRE);
    else this.view.render();
  }

  onDone(msg) {
    this.record(msg);
    this.doneReceived = true;
    this.completion = msg.completion ?? null;
    this.finishedBefore = this.lastTrialEnd === null;
    this.trial = null;
    if (this.hello && this.hello.progress) this.hello.progress.done = this.hello.progress.total;
    // Let the participant read the last feedback first; anywhere else finish at once.
    if (this.screen === S.FEEDBACK) this.view.render();
    else this.go(S.DONE);
  }

  onError(msg) {
    this.record(msg);
    this.lastError = msg;
    // A refusal's reason is the refusal screen's text; everything else goes to the status line.
    if (!REFUSAL_ERRORS.includes(msg.code)) {
      this.view.status(`Server: ${msg.message || msg.code || "unspecified error"}`);
    }
  }

  /** Connection status from the transport: {state, code?, reason?, delay?}. */
  onConnection(st) {
    if (this.screen === S.SCREENED_OUT) return; // closed for good
    if (st.state === "reconnecting" && this.screen !== S.DONE) {
      this.retryText = ` (next try in ${Math.ceil((st.delay || 0) / 1000)} s)`;
      const next = st.code === Close.ELSEWHERE ? S.ELSEWHERE : S.CONNECTING;
      if (this.screen !== next || next === S.ELSEWHERE) this.go(next);
    } else if (st.state === "refused" && this.screen !== S.DONE) {
      this.refusal = { code: st.code, message: this.lastError?.message || st.reason || "" };
      this.go(S.REFUSED);
    } else if (st.state === "open") {
      this.view.status("");
    }
  }

  /** Whether input should be streamed to the server now. */
  wantsInput() {
    return this.screen === S.COUNTDOWN || this.screen === S.RUNNING;
  }

  /** The plant input for this frame's stick ([right, up]): the study's mapping. */
  inputFor(stick) {
    return this.controls.toInput(stick);
  }

  /** Seconds of the countdown left at `now` (ms, the flow's clock); 0 outside it. */
  countdownLeft(now) {
    if (this.screen !== S.COUNTDOWN) return 0;
    return Math.max(0, Number(this.trial?.countdown ?? 0) - (now - this.readySentAt) / 1000);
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

  /** The progress bar's text: the trial on show, or "All 30 trials complete". */
  progressText() {
    const p = this.hello?.progress;
    if (!p || !Number.isFinite(p.total)) return "Trial – of –";
    if (this.screen === S.QUESTIONNAIRE) return "Questionnaire";
    if (this.doneReceived || p.done >= p.total) return `All ${this.scoredTotal()} trials complete`;
    // On the feedback screen the bar still names the trial just flown.
    const shown = this.screen === S.FEEDBACK ? this.lastTrialAnnounced : this.trial;
    if (shown) return this.trialName(shown);
    return this.trialName({ index: p.done, condition: p.done < this.practiceTotal() ? "practice" : "" });
  }

  /** The condition whose authority indicator is on show (the trial flown, else the announced one). */
  shownCondition() {
    return this.lastTrialAnnounced?.condition ?? this.trial?.condition ?? null;
  }

  /** The final state on show (feedback): x and tilt at touchdown, height when time ran out. */
  lastSeen() {
    const x = this.lastState?.x;
    return x ? { x: x[0], height: x[1], tilt: Math.abs(x[4]) } : {};
  }
}

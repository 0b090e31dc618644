// What each participant screen says: title, text, button and hint (docs/participant.md).
//
// One function per screen; each gets the flow (read-only: its hello, trial, task, device) and
// a `panel` to fill. The flow decides *which* screen; this module decides the words. A hint
// names a key only when the button is enabled, so the key it names always works.

import { conditionEntry } from "./authority.js";
import { renderCheck, renderScreenedOut } from "./check.js";
import { keyNames } from "./demo.js";
import { touchOnly } from "./device_gate.js";
import { landingRule, outcome, scoreLine, wallLine } from "./feedback.js";
import { Close, Screen } from "./screen_states.js";

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  for (const c of children) node.append(c);
  return node;
}

const para = (...children) => el("p", {}, ...children);
const kbd = (text) => el("kbd", {}, text);
const badge = (text, kind) => el("span", { class: `role-badge badge-${kind}` }, text);
export const PRACTICE_LABEL = "Practice — not scored";

function continueHint(f, what) {
  return f.device === "gamepad"
    ? ["Press any button on your gamepad, or ", kbd("Enter"), " / ", kbd("Space"), ` ${what}.`]
    : ["Press ", kbd("Enter"), " or ", kbd("Space"), ` ${what}.`];
}

/** "A gamepad is easier" for keyboard users (it gives finer control than keys). */
function keyboardNote(f, env) {
  if (f.device !== "keyboard") return [];
  const text = env.padInfo
    ? "A gamepad is connected: it is easier to fly with than the keys. Press one of its buttons to use it."
    : "Tip: a gamepad is easier to fly with than the keys. If you have one, connect it and press one of its buttons.";
  return [el("p", { class: "keyboard-note" }, text)];
}

/** Screen -> its render function ``(flow, panel, {padInfo})`` (the flow is read only). */
export const SCREENS = {
  [Screen.CONNECTING](f, out, env) {
    out.title(f.hello ? "Reconnecting…" : "Connecting…");
    out.body(para(f.hello
      ? "The connection to the study server was lost. The page reconnects by itself and continues where you left off."
      : "Connecting to the study server."));
  },

  [Screen.ELSEWHERE](f, out, env) {
    out.title("Open in another tab");
    out.body(
      para("This study link is already open in another tab or window (or the page you just reloaded is still closing)."),
      para("Close the other tab or window. This page connects by itself as soon as the link is free", f.retryText || "", "."),
    );
  },

  [Screen.WELCOME](f, out, env) {
    const p = f.hello?.progress;
    const back = p && p.done > 0;
    out.title(back ? "Welcome back" : "Welcome");
    if (f.isExpert()) out.body(badge("Expert demonstration", "expert"));
    if (back) out.body(para(f.progressSentence()));
    out.body(
      para("Your task: land the quadrotor gently on the landing pad in the middle of the ground."),
      para("You can use a gamepad (easier) or the arrow keys. The next screens show how it flies."),
    );
    if (f.isExpert()) {
      out.body(para("Expert demonstration: you fly every trial on your own, without assistance. Your flights are recorded as demonstrations."));
    } else if ((f.hello?.order || []).some((c) => conditionEntry(c).indicator)) { // an automation takes part
      out.body(para("In some trials the computer takes part in the control; the screen before each trial says how."));
    }
    out.action("Continue", ...continueHint(f, "to continue"));
  },

  [Screen.PRESS](f, out, env) {
    out.title("Connect your controller");
    out.body(para("Press any button on your gamepad, or any key on the keyboard if you have no gamepad."));
    if (touchOnly()) {
      out.body(el("p", { class: "keyboard-note", id: "touch-only" }, "This device seems to have only a touch screen: "
        + "this study needs a keyboard or a gamepad. Please open this link on a computer with a keyboard."));
    }
    out.note("A gamepad only appears to the browser after you press one of its buttons.");
  },

  [Screen.CALIBRATE](f, out, env) {
    const step = f.calibration.step;
    out.title("Check your gamepad");
    out.body(para(`Your gamepad (${env.padInfo?.id || "unknown"}) does not report the standard layout.`));
    const ask = {
      right: "Push the LEFT stick fully to the RIGHT and hold it.",
      center: "Release the stick.",
      up: "Now push the LEFT stick fully UP and hold it.",
      release: "Release the stick.",
    }[step] || "";
    out.body(el("p", { class: "big-instruction" }, el("strong", {}, ask)));
  },

  [Screen.CHECK](f, out, env) {
    renderCheck(f, out, env, continueHint); // check.js: measuring, or why it failed and "Try again"
  },

  [Screen.SCREENED_OUT](f, out, env) {
    renderScreenedOut(f, out, env);
  },

  [Screen.INSTRUCTIONS](f, out, env) {
    const t = f.task;
    const rule = landingRule(t);
    const k = keyNames(f.device, f.controls);
    out.title("How to fly");
    out.body(el("ul", { class: "instructions" },
      el("li", {}, `${cap(k.leanRight)} leans the quadrotor right; leaning makes it drift right, faster and faster.`,
        k.pad ? "" : " (W A S D work too.)"),
      ...deviceTips(f, k).map((tip) => el("li", {}, tip)),
      el("li", {}, `Land on the striped pad (${rule.padWidth} wide) slower than ${rule.fast} (best under ${rule.soft}) `,
        `and within ${rule.tilt} of level, or it crashes. The gauges at the top right show both while you fly.`),
      el("li", {}, `A trial lasts ${t.trial_seconds.toFixed(1)} s.`, {
        0: "", 1: " The first is practice: not scored, so try things out.",
      }[f.practiceTotal()] ?? ` The first ${f.practiceTotal()} are practice: not scored, so try things out.`),
    ));
    out.body(...keyboardNote(f, env));
    out.action("Continue", ...continueHint(f, "to continue"));
  },

  [Screen.READY](f, out, env) {
    if (f.doneReceived) return;
    if (!f.trial) {
      out.title("Please wait");
      out.body(para("Waiting for the next trial from the server…"));
      return;
    }
    const tr = f.trial;
    out.title(f.trialName(tr));
    if (f.isExpert()) out.body(badge("Expert demonstration", "expert"));
    if (f.isPractice(tr)) out.body(badge(PRACTICE_LABEL, "practice"));
    if (f.blockChanged(tr)) out.body(el("p", { class: "new-block" }, el("strong", {}, "A new block begins.")));
    out.body(para(f.isExpert() ? "You fly on your own, without assistance." : conditionEntry(tr.condition).summary));
    out.body(para("Land gently on the pad."), ...keyboardNote(f, env));
    out.action("Start", ...continueHint(f, "to start"));
  },

  [Screen.COUNTDOWN](f, out, env) {
    out.hidePanel(); // the countdown number is drawn over the field
  },

  [Screen.RUNNING](f, out, env) {
    out.hidePanel();
  },

  [Screen.FEEDBACK](f, out, env) {
    const end = f.lastTrialEnd || {};
    const flown = f.lastTrialAnnounced;
    out.title(flown ? `${f.trialName(flown)} finished` : "Trial finished");
    if (flown && f.isPractice(flown)) out.body(badge(PRACTICE_LABEL, "practice"));
    if (f.showOutcome) {
      const o = outcome(end, f.task, f.lastSeen());
      out.body(el("p", { class: `big-result result-${o.kind}`, "data-result": o.kind }, el("strong", {}, o.headline)),
        el("p", { class: "result-detail" }, o.detail));
      const wall = wallLine(env.walls);
      if (wall) out.body(el("p", { class: "result-wall", "data-wall": env.walls.join(" ") }, wall));
    } else {
      out.body(el("p", { class: "big-result result-hidden", "data-result": "hidden" }, el("strong", {}, "Trial complete")));
    }
    const score = f.showJRatio ? scoreLine(end) : null;
    if (score) out.body(el("p", { "data-j-ratio": String(end.j_ratio) }, score.text), el("p", { class: "hint" }, score.explain));
    if (f.doneReceived) out.action("Finish", ...continueHint(f, "to finish"));
    else if (f.questionnaire) out.action("Continue", ...continueHint(f, "to the questions about this block"));
    else if (f.trial) out.action("Continue", ...continueHint(f, "for the next trial"));
    else out.body(para("Waiting for the server…"));
    out.guard(); // no stray press skips this screen (FEEDBACK_GUARD_MS)
  },

  [Screen.QUESTIONNAIRE](f, out, env) {
    const q = f.questionnaire;
    out.title(q.title);
    out.body(el("p", { class: "questionnaire-intro" }, q.block >= 0
      ? "About the block you just finished. Pick a point on each scale."
      : "A few last questions about the study."));
    out.body(el("div", { class: "questionnaire", "data-questionnaire": q.id },
      ...q.items.map((item, n) => questionnaireItem(item, n))));
    out.action("Submit", ...(f.device === "gamepad"
      ? ["Stick up/down: next question; left/right: change the answer; any button: next / submit."]
      : ["Tab / ", kbd("Enter"), ": next question; arrow keys change an answer."]));
  },

  [Screen.DONE](f, out, env) {
    const n = f.scoredTotal();
    if (f.finishedBefore) {
      out.title("Already completed");
      out.body(para(`You have already completed ${n ? `all ${n} trials of ` : ""}this study. Your data are saved.`));
    } else {
      out.title("Thank you!");
      out.body(para(n ? `You completed all ${n} trials.` : "You completed the study."),
        para("Your data have been saved."));
    }
    const c = f.completion;
    if (!c) {
      out.body(para(f.finishedBefore ? "There is nothing more to do: you can close this tab." : "You can close this tab now."));
      return;
    }
    if (c.text) out.body(para(c.text));
    if (c.code) {
      out.body(el("p", {}, "Your completion code:"),
        el("p", { class: "completion-code", id: "completion-code", "data-code": c.code }, c.code));
    }
    if (c.redirect) {
      out.body(para(`You will be taken back to the panel in ${Math.round(c.redirect_after)} s.`),
        el("p", {}, el("a", { class: "completion-link", id: "completion-link", href: c.redirect }, "Go back now")));
    } else if (c.code) {
      out.body(para("Copy this code into the panel's page to confirm that you finished; then you can close this tab."));
    }
  },

  [Screen.REFUSED](f, out, env) {
    const r = REFUSALS[f.refusal?.code] || REFUSALS.other;
    out.title(r.title);
    out.body(...r.text(f.refusal || {}).map((t) => para(t)));
  },
};

const cap = (s) => s.charAt(0).toUpperCase() + s.slice(1);

/** What works on this device (docs/participant.md): the stick's turning goes on after it is
 * centred; keys are taps, and a study's levelling (hello.task.keyboard_levelling) levels a
 * released keyboard. */
function deviceTips(f, k) {
  const down = `${k.pad ? "Push" : "Hold"} ${k.down} to descend: it keeps falling until you ${k.pad ? "push" : "press"} ${k.up}.`;
  if (k.pad) {
    return [
      "Push gently: a small push is a gentle lean. It keeps turning after the stick is back in the middle: push the other way briefly to stop the turning.",
      "To stop drifting, lean the other way for a moment, then level out.",
      `With the stick in the middle it hovers. ${down}`,
    ];
  }
  if (f.controls.levelling) {
    return [
      `Tap, do not hold: a short tap is a small lean. Let go and it levels itself (the keys get this help; it does not steer for you).`,
      `To stop drifting, tap ${k.leanLeft} for a moment.`,
      `With nothing pressed it hovers. ${down}`,
    ];
  }
  return [
    `It keeps turning after you let go: tap ${k.leanLeft} to stop the turning. Short taps work best.`,
    "To stop drifting, lean the other way for a moment, then level out.",
    `With nothing pressed it hovers. ${down}`,
  ];
}

/** One questionnaire item: a 0-100 slider, a Likert scale (radio buttons) or a text box. Every
 * answer control carries data-item; a slider counts as answered once moved (data-touched). */
function questionnaireItem(item, n) {
  const id = `q-${item.id}`;
  const head = el("label", { class: "q-text", for: item.type === "likert" ? `${id}-1` : id },
    item.label ? el("strong", {}, `${item.label}. `) : "", item.text, item.required ? "" : " (optional)");
  const box = el("div", { class: `q-item q-${item.type}`, "data-item": item.id, "data-type": item.type,
    "data-required": String(item.required) }, head);
  if (item.type === "slider") {
    box.append(el("div", { class: "q-anchors q-row" }, el("span", { class: "q-low" }, item.low),
      el("input", { type: "range", id, min: "0", max: "100", step: "5", value: "50",
        "data-touched": "false", "aria-valuetext": "not answered", "data-answer": item.id }),
      el("span", { class: "q-high" }, item.high), el("output", { class: "q-value", for: id }, "–")));
  } else if (item.type === "likert") {
    const row = el("div", { class: "q-scale", role: "radiogroup" });
    for (let v = 1; v <= item.points; v += 1) {
      row.append(el("label", { class: "q-point" },
        el("input", { type: "radio", name: id, id: `${id}-${v}`, value: String(v), "data-answer": item.id }),
        el("span", {}, String(v))));
    }
    box.append(row, el("div", { class: "q-anchors" }, el("span", {}, item.low), el("span", {}, item.high)));
  } else {
    box.append(el("textarea", { id, rows: "3", maxlength: String(item.max_length), "data-answer": item.id }));
  }
  box.dataset.index = String(n);
  return box;
}

/** Each refusal names the true reason and what to do (close codes: docs/protocol.md). */
const REFUSALS = {
  [Close.UNKNOWN]: {
    title: "This link does not work",
    text: () => ["The study server does not know this link: no participant has it.",
      "Check that you opened the whole link you were given (copy it again from your invitation). If it still does not work, contact the experimenter."],
  },
  [Close.WITHDRAWN]: {
    title: "Participation ended",
    text: () => ["The experimenter has withdrawn this participation, so this link no longer runs trials. Your data so far are kept.",
      "If you think this is a mistake, contact the experimenter."],
  },
  other: {
    title: "Cannot continue",
    text: (r) => [`The study server closed the connection: ${r.message || `code ${r.code}`}.`,
      "Reload this page to try again. If the same message comes back, contact the experimenter."],
  },
};

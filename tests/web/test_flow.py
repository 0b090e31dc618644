"""web/flow.js without a page: node imports the module and drives scripted sequences.

The screen state machine is pure (no DOM), so its transitions are checked here without a
browser: the participant's path through a protocol, a reconnect resuming at the trial card,
the refusals' close codes, and that an illegal transition throws.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from tests.support import ROOT

NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None and not os.environ.get("CI"), reason="node is not installed (apt-get install nodejs)")

# Runs `script` (a module body with `flow`, `Screen`, `steps` in scope) and prints `out` as JSON.
HARNESS = """
import { ScreenFlow } from "%(flow)s";
import { ALLOWED, Close, Screen } from "%(states)s";
const sent = [], views = [];
const flow = new ScreenFlow({ send: (m) => { sent.push(m); return true; }, now: () => 1000,
  view: { entered: (a, b) => views.push(`${a}>${b}`) } });
const steps = [];
const note = () => steps.push(flow.screen);
const hello = (extra = {}) => ({ type: "hello", role: "novice", task: { practice_trials: 1, trial_seconds: 5 },
  progress: { done: 0, total: 3 }, order: ["manual"], ...extra });
const trial = (index, condition = "manual") => ({ type: "trial", trial: { id: 10 + index, index, condition, countdown: 3 } });
const end = (index, done) => ({ type: "trial_end", trial: { id: 10 + index, index, progress: { done, total: 3 } } });
const out = {};
%(script)s
console.log(JSON.stringify(out));
"""


def run(script: str) -> dict:
    code = HARNESS % {"flow": (ROOT / "web" / "flow.js").as_uri(),
                      "states": (ROOT / "web" / "screen_states.js").as_uri(), "script": script}
    proc = subprocess.run([NODE, "--input-type=module", "-e", code], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_whole_protocol_from_hello_to_done():
    out = run("""
    note();
    flow.onHello(hello()); note();
    flow.advance(); note();                        // welcome -> press
    out.pressElsewhere = flow.advance();           // continue does nothing on the press step
    flow.anyPress("keyboard"); note();             // -> instructions
    flow.onTrial(trial(0, "practice"));
    flow.advance(); note();                        // -> ready
    out.name = flow.progressText();
    flow.advance(); note();                        // -> countdown, ready sent
    out.countdown = flow.countdownLeft(2000);
    out.wants = flow.wantsInput();
    flow.onState({ type: "state", k: 0, x: [0, 1, 0, 0, 0.1, 0] }); note();   // -> running
    flow.onTrialEnd(end(0, 1)); note();            // -> feedback
    flow.onTrial(trial(1));
    flow.advance(); note();                        // -> ready
    out.scored = flow.trialName(flow.trial);
    flow.advance(); flow.onState({ type: "state", k: 0, x: [0, 1, 0, 0, 0, 0] });
    flow.onTrialEnd(end(1, 2)); flow.onTrial(trial(2)); flow.advance(); flow.advance();
    flow.onState({ type: "state", k: 0, x: [0, 1, 0, 0, 0, 0] });
    flow.onTrialEnd(end(2, 3)); note();
    flow.onDone({ type: "done" }); note();         // the last feedback stays until continue
    flow.advance(); note();                        // -> done
    out.steps = steps; out.sent = sent.map((m) => m.type); out.views = views.slice(0, 3);
    out.progress = flow.progressText(); out.finishedBefore = flow.finishedBefore;
    """)
    assert out["steps"] == ["connecting", "welcome", "press", "instructions", "ready", "countdown", "running",
                            "feedback", "ready", "feedback", "feedback", "done"]
    assert out["pressElsewhere"] is False
    assert out["name"] == "Practice 1 of 1" and out["scored"] == "Trial 1 of 2"
    assert out["countdown"] == 2 and out["wants"] is True
    assert out["sent"] == ["ready", "ready", "ready"]
    assert out["views"] == ["connecting>welcome", "welcome>press", "press>instructions"]
    assert out["progress"] == "All 2 trials complete" and out["finishedBefore"] is False


def test_a_reconnect_resumes_at_the_trial_card_and_done_first_means_completed_before():
    out = run("""
    flow.onHello(hello()); flow.advance(); flow.anyPress("gamepad");   // no calibration needed
    flow.onTrial(trial(0, "practice")); flow.advance(); flow.advance();
    flow.onState({ type: "state", k: 0, x: [0, 1, 0, 0, 0, 0] });
    flow.onConnection({ state: "reconnecting", code: 1006, delay: 1500 }); note();
    out.retry = flow.retryText;
    flow.onConnection({ state: "reconnecting", code: 4409, delay: 500 }); note();
    flow.onHello(hello({ progress: { done: 1, total: 3 } })); note();
    flow.onTrial(trial(1)); note();
    const again = new ScreenFlow({ send: () => true });
    again.onHello(hello({ progress: { done: 3, total: 3 } })); again.onDone({ type: "done" });
    out.again = [again.screen, again.finishedBefore];
    out.steps = steps;
    """)
    assert out["steps"] == ["connecting", "elsewhere", "ready", "ready"]
    assert out["retry"] == " (next try in 2 s)"
    assert out["again"] == ["done", True]


def test_refusals_by_close_code_and_illegal_transitions_throw():
    out = run("""
    flow.onError({ type: "error", code: "withdrawn", message: "withdrawn by the experimenter" });
    flow.onConnection({ state: "refused", code: Close.WITHDRAWN }); note();
    out.refusal = flow.refusal;
    const other = new ScreenFlow({ send: () => true });
    other.onConnection({ state: "refused", code: Close.UNKNOWN, reason: "" });
    out.unknown = [other.screen, other.refusal.code];
    const thrown = [];
    for (const [from, to] of [[Screen.WELCOME, Screen.RUNNING], [Screen.DONE, Screen.READY], [Screen.PRESS, Screen.READY]]) {
      const f = new ScreenFlow({ send: () => true });
      f.screen = from;
      try { f.go(to); thrown.push(null); } catch (e) { thrown.push(e.message); }
    }
    out.thrown = thrown;
    const busy = new ScreenFlow({ send: () => true });
    busy.onHello(hello()); busy.screen = Screen.DONE;
    busy.onConnection({ state: "refused", code: Close.WITHDRAWN });   // nothing after done
    out.doneStays = busy.screen;
    out.everyScreenHasEdges = Object.values(Screen).every((s) => Array.isArray(ALLOWED[s]));
    out.steps = steps;
    """)
    assert out["steps"] == ["refused"]
    assert out["refusal"] == {"code": 4403, "message": "withdrawn by the experimenter"}
    assert out["unknown"] == ["refused", 4404]
    assert out["thrown"] == ['page flow: cannot go from "welcome" to "running"',
                             'page flow: cannot go from "done" to "ready"',
                             'page flow: cannot go from "press" to "ready"']
    assert out["doneStays"] == "done" and out["everyScreenHasEdges"] is True


def test_a_questionnaire_after_a_block_and_the_completion_at_the_end():
    out = run("""
    flow.onHello(hello()); flow.advance(); flow.anyPress("keyboard");
    flow.onTrial(trial(0, "practice")); flow.advance(); flow.advance();
    flow.onState({ type: "state", k: 0, x: [0, 1, 0, 0, 0, 0] });
    flow.onTrialEnd(end(0, 1));
    flow.onQuestionnaire({ type: "questionnaire", questionnaire: { id: "tlx", block: 0, items: [] } }); note();
    flow.advance(); note();                                   // feedback -> questionnaire
    out.bar = flow.progressText();
    flow.submitAnswers({ mental: 40 }); note();               // -> ready ("please wait")
    flow.onTrial(trial(1)); note();
    try { flow.submitAnswers({}); } catch (e) { out.noQuestionnaire = e.message; }
    flow.onQuestionnaire({ type: "questionnaire", questionnaire: { id: "end", block: -1, items: [] } }); note();
    flow.submitAnswers({}); 
    flow.onDone({ type: "done", completion: { code: "C1", redirect: null } }); note();
    out.completion = flow.completion; out.steps = steps; out.sent = sent.filter((m) => m.type === "answers");
    """)
    assert out["steps"] == ["feedback", "questionnaire", "ready", "ready", "questionnaire", "done"]
    assert out["bar"] == "Questionnaire"
    assert out["sent"] == [{"type": "answers", "questionnaire": "tlx", "block": 0, "answers": {"mental": 40}},
                           {"type": "answers", "questionnaire": "end", "block": -1, "answers": {}}]
    assert out["noQuestionnaire"] == 'page flow: no questionnaire to answer on "ready"'
    assert out["completion"] == {"code": "C1", "redirect": None}

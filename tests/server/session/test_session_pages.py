"""The participant protocol's study pages, driven without asyncio: a questionnaire after each
block and at the end (asked, answered, checked, stored, resumed), the completion in ``done``,
the withdrawal of a connected participant."""

from __future__ import annotations

import json
import time
from types import SimpleNamespace

from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from server.session.actions import Close, CompletionShown, SaveAnswers, Send
from server.session.protocol import ParticipantProtocol
from server.session.states import CloseCode, SessionState
from server.settings import Settings
from studies import plan, steps
from studies.protocol import coerce
from studies.study import LoadedStudy

PLANT = PlanarQuadrotor()
TLX = {"mental": 10, "physical": 20, "temporal": 30, "performance": 40, "effort": 50, "frustration": 60}


def make(role: str = "novice") -> ParticipantProtocol:
    protocol = coerce(plan.default_protocol(
        trials_per_condition=2, trial_steps=10, countdown=0.0, conditions=["manual", "mda"], practice_trials=1,
        panel={"params": ["PROLIFIC_PID", "SESSION_ID"], "id_param": "PROLIFIC_PID"},
        completion={"code": "CODE1", "redirect": "https://panel.example/done?p={PROLIFIC_PID}&s={SESSION_ID}"},
        questionnaires=[{"id": "tlx", "preset": "nasa-tlx"},
                        {"id": "end", "after": "end", "items": [{"id": "fun", "type": "likert", "text": "Fun?"},
                                                                 {"id": "note", "type": "text", "text": "Notes"}]}]))
    study = LoadedStudy(3, "pages", protocol, PLANT, ExpertModel.default(PLANT), "v0:test")
    participant = {"id": 7, "study_id": 3, "token": "tok", "role": role, "condition_order": ["mda", "manual"],
                   "seed": 11, "panel": {"PROLIFIC_PID": "a b", "SESSION_ID": "x"}}
    health = SimpleNamespace(ok=True, write_error=None, message=lambda: "")
    return ParticipantProtocol(participant, study, Settings.build(environ={}), health)


def frames(p: ParticipantProtocol) -> list[dict]:
    out, p.actions = p.actions, []
    return [json.loads(a.text) for a in out if type(a) is Send], out


def answers(p, qid: str, block: int, values: dict) -> None:
    p.client_text(json.dumps({"type": "answers", "questionnaire": qid, "block": block, "answers": values}), time.monotonic())


def test_the_steps_place_a_tlx_after_each_scored_block_and_the_end_questionnaire_last():
    p = make()
    order = []
    done, answered = set(), set()
    while (step := steps.next_step(p.plan, p.study.protocol.pages, done, answered)) is not None:
        if isinstance(step, steps.Ask):
            order.append((step.questionnaire.id, step.block, step.condition))
            answered.add(step.key)
        else:
            order.append(step.index)
            done.add(step.index)
    assert order == [0, 1, 2, ("tlx", 0, "mda"), 3, 4, ("tlx", 1, "manual"), ("end", -1, None)]
    # Resuming is the same rule: trials 0-2 done, the block's TLX not yet answered.
    resumed = steps.next_step(p.plan, p.study.protocol.pages, {0, 1, 2}, set())
    assert isinstance(resumed, steps.Ask) and resumed.key == ("tlx", 0)
    assert steps.next_step(p.plan, p.study.protocol.pages, set(range(5)), set(), role="expert") is None


def test_questionnaire_answers_are_checked_stored_and_the_end_shows_the_completion():
    p = make()
    p.loaded([{"idx": i, "status": "completed"} for i in range(3)], 0)
    frames(p)
    ask = p.next_step()
    p.ask(ask)
    (q,), _ = frames(p)
    assert q["type"] == "questionnaire" and p.state is SessionState.AWAITING_ANSWERS
    assert q["questionnaire"]["id"] == "tlx" and q["questionnaire"]["block"] == 0
    assert q["questionnaire"]["condition"] == "mda" and len(q["questionnaire"]["items"]) == 6
    assert q["questionnaire"]["items"][3]["low"] == "Perfect" and q["questionnaire"]["items"][3]["high"] == "Failure"

    answers(p, "tlx", 1, TLX)  # not the block asked
    answers(p, "tlx", 0, {**TLX, "mental": 101})  # out of range
    answers(p, "tlx", 0, {k: v for k, v in TLX.items() if k != "effort"})  # one missing
    answers(p, "tlx", 0, {**TLX, "bogus": 1})  # unknown item
    p.client_text(json.dumps({"type": "answers", "questionnaire": "tlx", "block": 0, "answers": {"mental": [1]}}),
                  time.monotonic())
    sent, _ = frames(p)
    assert [f["code"] for f in sent] == ["unexpected_answers", "bad_answers", "bad_answers", "bad_answers",
                                         "bad_message"]
    assert "0 to 100" in sent[1]["message"] and "'effort' must be answered" in sent[2]["message"]
    assert p.state is SessionState.AWAITING_ANSWERS

    answers(p, "tlx", 0, TLX)
    _, actions = frames(p)
    (save,) = [a for a in actions if type(a) is SaveAnswers]
    assert save.rows[0] == (7, 3, "tlx", 0, "mda", "mental", 10.0, None)
    assert len(save.rows) == 6 and p.state is SessionState.FINISHING and ("tlx", 0) in p.answered
    assert p.next_step().index == 3

    # The end: its questionnaire, then done with the code and the redirect (values URL-encoded).
    p.completed |= {3, 4}
    p.answered.add(("tlx", 1))
    p.ask(p.next_step())
    frames(p)
    answers(p, "end", -1, {"fun": 6, "note": None})
    _, actions = frames(p)
    assert [a.rows for a in actions if type(a) is SaveAnswers] == [[(7, 3, "end", -1, None, "fun", 6.0, None),
                                                                     (7, 3, "end", -1, None, "note", None, None)]]
    assert p.next_step() is None
    p.done()
    sent, actions = frames(p)
    assert sent[-1]["completion"] == {"code": "CODE1", "redirect": "https://panel.example/done?p=a%20b&s=x",
                                      "redirect_after": 5.0, "text": None}
    assert CompletionShown(7) in actions and actions[-1] == Close(CloseCode.NORMAL)


def test_a_connected_participant_withdrawn_is_told_and_closed_with_4403():
    p = make()
    p.loaded([], 0)
    frames(p)
    p.withdrawn()
    sent, actions = frames(p)
    assert sent[-1]["code"] == "withdrawn" and actions[-1] == Close(CloseCode.WITHDRAWN)

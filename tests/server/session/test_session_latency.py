"""The protocol's latency figures and device check, sans I/O (server/session/latency.py,
screening.py): scripted receipt times and deadlines give every figure in closed form."""

from __future__ import annotations

import json
import math
import time

import pytest

from records import ticks
from server.session.actions import Close, Send, StoreCall
from server.session.states import CloseCode, SessionState
from studies import plan
from studies.protocol import coerce

from test_session_protocol import PLANT, T, frames, make, take, tick


def with_requirements(**req):
    """A scripted protocol whose study has ``[requirements]`` (and a ``[screened_out]`` code)."""
    from server.session.protocol import ParticipantProtocol
    from studies.study import LoadedStudy

    p, health = make()
    proto = coerce({**plan.default_protocol(trials_per_condition=1, trial_steps=T, countdown=0.0, conditions=["manual"],
                                            practice_trials=0), "requirements": req,
                    "screened_out": {"code": "SO-1", "text": "Thanks"}})
    study = LoadedStudy(3, "scripted", proto, PLANT, p.study.expert, "v0:test")
    return ParticipantProtocol(p.p, study, p.settings, health)


def test_the_state_acknowledges_the_applied_input_and_the_tick_stores_its_age_and_round_trip():
    t0 = time.monotonic()  # the flood limit's bucket starts full at this clock
    p, _ = make()
    p.loaded([], 0)
    take(p)
    p.announce(p.next_planned(), {"id": 100, "attempt": 1})
    p.client_text('{"type": "ready"}', t0)
    for i in range(3):  # the countdown's ticks (0.1 s)
        tick(p, t0 + 0.033 * i, t0 + 0.033 * i)
    take(p)
    # The page's input 41: sent at its 5000.25 ms, its last round trip 87.5 ms; received at 10.000 s.
    p.client_text('{"type": "input", "u": [0.1, 0.2], "seq": 41, "t": 5000.25, "rtt": 87.5, "fps": 59.8}', t0 + 10.000)
    b = p.begin_tick(t0 + 10.010, t0 + 10.012)  # the deadline 10.010, sampled at 10.012
    from core.batch import step_many
    (row,) = step_many([b[0]], [b[1]]).rows()
    frame, kept = p.end_tick(row, 0.004)  # sent 4 ms after the deadline
    state = json.loads(frame)
    assert (state["seq"], state["echo"]) == (41, 5000.25)
    assert state["held"] == pytest.approx(14.0, abs=1e-6), "receipt -> the state going out"
    assert kept.input_age_ms == pytest.approx(12.0, abs=1e-6) and kept.rtt_ms == 87.5 and kept.lateness == 0.004
    assert p.describe()["rtt_ms"] == 87.5 and p.describe()["fps"] == 59.8
    # A tick with no fresh input (0.5 s later): nothing applied, nothing acknowledged.
    b = p.begin_tick(t0 + 10.6, t0 + 10.6)
    (row,) = step_many([b[0]], [b[1]]).rows()
    frame, kept = p.end_tick(row, 0.001)
    state = json.loads(frame)
    assert state["stale"] and (state["seq"], state["echo"], state["held"]) == (None, None, None)
    assert math.isnan(kept.input_age_ms) and math.isnan(kept.rtt_ms) and kept.stale == 1
    # The stored row carries them (records.ticks): the adapter passes them to encode_batch.
    enc = ticks.encode_batch(step_many([p.run], [(0.0, 0.0)]), [0.0], [0.0], [0], [87.5], [12.0])
    d = ticks.tick_dict(ticks.decode(enc.tobytes())[0].tolist())
    assert (d["rtt_ms"], d["input_age_ms"]) == (87.5, 12.0)


def test_a_client_of_protocol_1_gets_no_acknowledgement_and_a_ping_its_pong():
    t0 = time.monotonic()  # the flood limit's bucket starts full at this clock
    p, _ = make()
    p.loaded([], 0)
    take(p)
    p.client_text('{"type": "ping", "id": 3, "t": 77.5}', t0)
    assert frames(take(p)) == [{"type": "pong", "id": 3, "t": 77.5}]
    p.announce(p.next_planned(), {"id": 100, "attempt": 1})
    p.client_text('{"type": "ready"}', t0 + 0.001)
    for i in range(4):
        tick(p, t0 + 0.033 * i, t0 + 0.033 * i)
    p.client_text('{"type": "input", "u": [0.1, 0.2]}', t0 + 0.14)
    from core.batch import step_many
    b = p.begin_tick(t0 + 0.15, t0 + 0.15)
    (row,) = step_many([b[0]], [b[1]]).rows()
    frame, kept = p.end_tick(row, 0.001)
    state = json.loads(frame)
    assert state["u_h"] == [0.1, 0.2] and state["seq"] is None and state["held"] is None
    assert kept.input_age_ms == pytest.approx(10.0, abs=1e-6) and math.isnan(kept.rtt_ms)


FIGURES = {"input": "gamepad", "gamepad": {"id": "Pad", "mapping": "standard"}, "drift": 0.02,
           "rtt_ms_median": 40.0, "rtt_ms_p95": 60.0, "pings": 29, "fps": 60.0, "width": 1280, "height": 720}


def check_msg(**change) -> str:
    return json.dumps({"type": "device_check", **FIGURES, **change})


def test_the_check_is_the_first_step_a_pass_is_stored_and_the_trials_follow():
    t0 = time.monotonic()  # the flood limit's bucket starts full at this clock
    p = with_requirements(input="gamepad", max_rtt_ms=150)
    p.loaded([], 0)
    take(p)
    step = p.next_step()
    assert type(step).__name__ == "Check" and step.attempt == 1
    p.ask_check()
    (msg,) = frames(take(p))
    assert msg == {"type": "check", "check": {"requirements": p.check.requirements.to_dict(), "attempt": 1,
                                              "attempts": 3}}
    assert p.state is SessionState.AWAITING_CHECK
    p.client_text(check_msg(), t0 + 1.0)
    acts = take(p)
    assert [a for a in acts if type(a) is StoreCall] == [StoreCall("save_screening", (7, 1, [], {
        k: v for k, v in json.loads(check_msg()).items() if k != "type"}), then_next=True)]
    assert frames(acts)[-1]["result"] == {"passed": True, "attempt": 1, "retries_left": 0, "reasons": []}
    assert p.state is SessionState.FINISHING and p.next_step().index == 0
    p.client_text(check_msg(), t0 + 2.0)  # a second check is not taken
    assert [f["code"] for f in frames(take(p))] == ["unexpected_check"]


def test_three_failed_checks_screen_out_and_the_next_connection_only_says_so():
    t0 = time.monotonic()  # the flood limit's bucket starts full at this clock
    p = with_requirements(max_rtt_ms=150, retries=2)
    p.loaded([], 0)
    p.ask_check()
    take(p)
    results = []
    for n in range(2):
        p.client_text(check_msg(rtt_ms_p95=240.0, fps=30.0), t0 + 1.0 + n)
        acts = take(p)
        results.append(frames(acts)[-1]["result"])
        assert p.state is SessionState.AWAITING_CHECK
    assert [(r["passed"], r["attempt"], r["retries_left"]) for r in results] == [(False, 1, 2), (False, 2, 1)]
    assert [x["code"] for x in results[0]["reasons"]] == ["rtt_high", "fps_low"]
    p.client_text(check_msg(rtt_ms_p95=240.0), t0 + 3.0)
    (call,) = take(p)
    assert call.method == "screen_out" and call.args[:2] == (7, 3) and call.then_next
    assert p.quiet and p.state is SessionState.FINISHING
    assert type(p.next_step()).__name__ == "ScreenedOut"
    p.screened_out()
    end = take(p)
    assert frames(end) == [{"type": "screened_out", "screened_out": {"reasons": call.args[2], "completion": {
        "code": "SO-1", "redirect": None, "redirect_after": 5.0, "text": "Thanks"}}}]
    assert end[-1] == Close(CloseCode.NORMAL) and p.state is SessionState.DONE
    p._event("disconnect", {})  # nothing is stored for them any more
    assert take(p) == []
    # Reconnecting: stored as screened out, the same end; and a failure stored earlier counts.
    q = with_requirements(max_rtt_ms=150)
    q = type(q)({**q.p, "screened_out_at": 123.0}, q.study, q.settings, q.health)
    q.loaded([], 0, (), [{"attempt": 1, "passed": 0, "reasons": [{"code": "rtt_high"}]}])
    assert type(q.next_step()).__name__ == "ScreenedOut" and q.check.reasons == [{"code": "rtt_high"}]
    r = with_requirements(max_rtt_ms=150)
    r.loaded([], 0, (), [{"attempt": 1, "passed": 0, "reasons": []}, {"attempt": 2, "passed": 0, "reasons": []}])
    assert r.next_step().attempt == 3

"""The participant protocol driven without asyncio or sockets (server/session/protocol.py): scripted
events - hello, ready, input, ticks, trial end, bad frames, a flood, a disconnect - and the
frames, rows and close codes they produce."""

from __future__ import annotations

import json
import time
from types import SimpleNamespace

import numpy as np
import pytest

from core.batch import step_many
from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from records import ticks
from records.status import TrialStatus
from server.session.actions import (Close, CreateTrial, EventRow, FinishTrial, ReadyWhenOk, Send, TickBlock,
                                    Transition)
from server.session.protocol import ParticipantProtocol
from server.session.states import CloseCode, SessionState
from server.settings import Settings
from studies import plan
from studies.protocol import coerce
from studies.study import LoadedStudy

PLANT = PlanarQuadrotor()
PARTICIPANT = {"id": 7, "study_id": 3, "token": "tok", "role": "novice", "condition_order": ["manual", "mda"],
               "seed": 11}
T = 10


def make(**settings) -> tuple[ParticipantProtocol, SimpleNamespace]:
    protocol = coerce(plan.default_protocol(trials_per_condition=1, trial_steps=T, countdown=0.1, conditions=["manual", "mda"],
                                            practice_trials=0))
    study = LoadedStudy(3, "scripted", protocol, PLANT, ExpertModel.default(PLANT), "v0:test")
    health = SimpleNamespace(ok=True, write_error=None, message=lambda: "the disk is full")
    return ParticipantProtocol(PARTICIPANT, study, Settings.build(environ={}, **settings), health), health


def take(p: ParticipantProtocol) -> list:
    out, p.actions = p.actions, []
    return out


def frames(actions) -> list[dict]:
    return [json.loads(a.text) for a in actions if type(a) is Send]


def errors(actions) -> list[str]:
    return [f["code"] for f in frames(actions) if f["type"] == "error"]


def tick(p: ParticipantProtocol, deadline: float, now: float):
    """One clock tick as the adapter and the clock do it: begin, the batched step, end, store."""
    b = p.begin_tick(deadline, now)
    if b is None:
        return None, None
    run, u_h = b
    batch = step_many([run], [u_h])
    (row,) = batch.rows()
    frame, kept = p.end_tick(row, 0.002)
    p.store_tick(row.k, ticks.encode_batch(batch, *([f] for f in kept)).tobytes())
    return json.loads(frame), row


def start(p: ParticipantProtocol, now: float, trial_id: int) -> list:
    """hello, then the first open trial announced with a stored row ``trial_id``."""
    pt = p.next_planned()
    p.announce(pt, {"id": trial_id, "attempt": 1})
    return take(p)


def test_a_scripted_session_hello_ready_input_ticks_trial_end_bad_frames_flood_disconnect():
    p, _ = make()
    t0 = time.monotonic()  # the flood limit's bucket starts full at this clock
    p.connected("127.0.0.1", "scripted-agent")
    assert take(p) == [EventRow(7, None, "connect", '{"client":"127.0.0.1","user_agent":"scripted-agent"}')]
    p.loaded([], 0)
    (hello,) = frames(take(p))
    assert hello["type"] == "hello" and hello["participant"] == 7 and hello["progress"] == {"done": 0, "total": 2}
    assert hello["order"] == ["manual", "mda"] and hello["task"]["trial_seconds"] == pytest.approx(T * PLANT.dt)

    first = p.next_planned()
    assert p.reusable(first, [{"idx": 0, "status": "interrupted"}]) is None
    assert p.reusable(first, [{"idx": 0, "status": "created", "id": 9}])["id"] == 9
    assert p.create_args(first) == (7, 0, 0, "manual", list(first.x0), first.seed, T, PLANT.dt)
    (trial,) = frames(start(p, t0, 100))
    assert trial["type"] == "trial" and trial["trial"]["id"] == 100 and trial["trial"]["condition"] == "manual"
    assert p.state is SessionState.AWAITING_READY

    # Input is held, not answered; ready starts the countdown (3 ticks at 0.1 s).
    p.client_text('{"type": "input", "u": [0.25, -0.5]}', t0 + 0.01)
    assert take(p) == []
    p.client_text('{"type": "ready"}', t0 + 0.02)
    assert take(p) == [EventRow(7, 100, "ready", None)] and p.state is SessionState.COUNTDOWN
    assert [tick(p, t0 + 0.03 * i, t0 + 0.03 * i)[0] for i in range(3)] == [None] * 3
    state, row = tick(p, t0 + 0.1, t0 + 0.1)
    assert take(p) == [Transition(100, TrialStatus.RUNNING, durable=True)] and p.state is SessionState.RUNNING
    assert state["type"] == "state" and state["k"] == 0 and state["u_h"] == [0.25, -0.5] and not state["stale"]
    assert state["x"] == row.x_next and state["t"] == 0.0

    # Bad frames: each its error (and an error event), the session goes on.
    now = t0 + 0.2
    p.client_text("{not json", now)
    p.client_text('{"type": "input", "u": [3, 0]}', now)
    p.client_text('{"type": "ready"}', now)
    p.binary_frame(now)
    p.client_text('{"type": "meta", "pad": "x" }', now)
    bad = take(p)
    assert errors(bad) == ["invalid_json", "out_of_range", "unexpected_ready", "binary_frame"]
    assert [(a.kind, a.data) for a in bad if type(a) is EventRow] == [
        ("error", '{"code":"invalid_json"}'), ("error", '{"code":"out_of_range"}'),
        ("error", '{"code":"unexpected_ready"}'), ("error", '{"code":"binary_frame"}'), ("meta", '{"pad":"x"}')]

    # Ticks go to the writer in blocks of 4; input older than 0.5 s is stale (zero, flagged).
    states = [tick(p, t0 + 0.1 + 0.033 * k, t0 + 0.1 + 0.033 * k)[0] for k in range(1, 3)]
    states.append(tick(p, t0 + 0.8, t0 + 0.8)[0])
    (block,) = take(p)
    assert type(block) is TickBlock and (block.trial_id, block.participant_id, block.k0, block.n) == (100, 7, 0, 4)
    decoded = [ticks.tick_dict(r) for r in ticks.decode(block.data).tolist()]
    assert [d["k"] for d in decoded] == [0, 1, 2, 3] and [d["stale"] for d in decoded] == [False] * 3 + [True]
    assert states[-1]["stale"] and states[-1]["u_h"] == [0.0, 0.0] and decoded[-1]["u_h"] == [0.0, 0.0]

    # A flood: past the burst, messages are dropped with one error a second.
    for _ in range(250):
        p.client_text('{"type": "input", "u": [0, 0]}', t0 + 0.9)
    flood = take(p)
    assert errors(flood) == ["rate_limited"] and p.suppressed > 100

    # The trial runs to T: the session is finishing, the last block is flushed, the end committed.
    k = 4
    while p.state is SessionState.RUNNING:
        tick(p, t0 + 1 + 0.033 * k, t0 + 1 + 0.033 * k)
        k += 1
    assert k == T and p.state is SessionState.FINISHING
    *blocks, finish = take(p)  # the last state out, the trial's end follows (off the tick)
    assert all(type(b) is TickBlock for b in blocks) and [(b.k0, b.n) for b in blocks] == [(4, 4), (8, 2)]
    assert finish == FinishTrial()
    end = p.trial_over()
    assert end.complete.trial_id == 100 and end.complete.status is TrialStatus.COMPLETED
    assert end.complete.reason == "time" and end.complete.metrics["steps"] == T
    assert end.complete.metrics["stale_ticks"] == 1 and end.complete.metrics["expert_model"] == "v0:test"
    assert end.next.index == 1 and end.next.condition == "mda" and take(p) == []
    assert end.create == p.create_args(end.next), "the next trial's insert goes with the completion"
    p.saved(end)
    (trial_end, create) = take(p)
    trial_end = json.loads(trial_end.text)
    assert trial_end["type"] == "trial_end" and trial_end["trial"]["id"] == 100
    assert trial_end["trial"]["progress"] == {"done": 1, "total": 2} and trial_end["trial"]["steps"] == T
    assert create == CreateTrial(end.next, end.create, queued=True), "the queued insert's row is announced"

    # The next trial; a disconnect while it runs keeps its ticks and marks it interrupted.
    p.announce(end.next, {"id": 101, "attempt": 1})
    assert frames(take(p))[0]["trial"]["id"] == 101
    p.client_text('{"type": "ready"}', t0 + 2)
    for i in range(6):  # 3 of countdown, then ticks 0 .. 2: less than a block
        tick(p, t0 + 2 + 0.033 * i, t0 + 2 + 0.033 * i)
    assert take(p) == [EventRow(7, 101, "ready", None), Transition(101, TrialStatus.RUNNING, durable=True)]
    interrupted = p.closed()
    assert interrupted == Transition(101, TrialStatus.INTERRUPTED, "disconnected", durable=True)
    (flushed,) = take(p)  # queued before the interruption
    assert type(flushed) is TickBlock and (flushed.trial_id, flushed.k0, flushed.n) == (101, 0, 3)
    assert p.state is SessionState.CLOSED
    p.disconnected(dropped_states=2)
    (bye,) = take(p)
    assert bye.kind == "disconnect" and json.loads(bye.data) == {
        "state": "running", "dropped_states": 2, "suppressed_messages": p.suppressed, "events_dropped": 0}


def test_done_closes_with_1000_and_failures_with_1011():
    p, _ = make()
    p.loaded([{"idx": 0, "status": "completed"}, {"idx": 1, "status": "completed"}], 0)
    (hello,) = frames(take(p))
    assert hello["progress"] == {"done": 2, "total": 2} and p.next_planned() is None
    p.done()
    acts = take(p)
    assert frames(acts) == [{"type": "done", "progress": {"done": 2, "total": 2}}] and acts[-1] == Close(CloseCode.NORMAL)

    p, _ = make()
    p.loaded([], 0)
    start(p, 0.0, 5)
    p.failed()  # the step raised
    acts = take(p)
    assert errors(acts) == ["internal_error"] and acts[-1] == Close(CloseCode.INTERNAL_ERROR)
    p.not_saved()  # the end could not be saved for save_retry_seconds
    acts = take(p)
    assert errors(acts) == ["saving_failed"] and acts[-1] == Close(CloseCode.INTERNAL_ERROR)
    assert p.closed() is None and take(p) == []  # nothing was running: nothing to interrupt
    p.not_saved()
    assert take(p) == []  # the participant is gone: nothing to say


def test_no_trial_starts_while_the_store_is_degraded():
    p, health = make()
    p.loaded([], 0)
    start(p, 0.0, 5)
    health.ok = False
    p.client_text('{"type": "ready"}', time.monotonic())
    assert take(p) == [ReadyWhenOk()] and p.state is SessionState.AWAITING_READY
    assert p.begin_tick(0.0, 0.0) is None
    health.ok = True
    p.ready()  # what the adapter does once the store is ok
    assert take(p) == [EventRow(7, 5, "ready", None)] and p.state is SessionState.COUNTDOWN


def test_the_event_quota_is_said_once_and_nothing_more_is_stored():
    p, _ = make(event_quota_bytes=300)
    p.loaded([], 100)  # 100 bytes of stored events already count
    now = time.monotonic()
    for i in range(5):
        p.client_text(json.dumps({"type": "meta", "i": i, "pad": "x" * 20}), now)
    acts = take(p)
    stored = [a for a in acts if type(a) is EventRow]
    assert len(stored) == 2 and errors(acts) == ["quota_exceeded"] and p.events_dropped == 3
    assert sum(ticks_cost(a) for a in stored) <= 200


def ticks_cost(row: EventRow) -> int:
    from records.trials import EVENT_ROW_BYTES

    return EVENT_ROW_BYTES + len(row.data.encode())


def test_an_oversized_frame_is_refused_by_its_length():
    p, _ = make(max_message_bytes=64)
    p.client_text(json.dumps({"type": "meta", "pad": "x" * 100}), time.monotonic())
    assert errors(take(p)) == ["too_large"]


def test_a_stored_never_started_attempt_is_announced_again():
    p, _ = make()
    stored = [{"idx": 0, "status": "completed", "id": 1, "attempt": 1}, {"idx": 1, "status": "created", "id": 2, "attempt": 1}]
    p.loaded(stored, 0)
    pt = p.next_planned()
    row = p.reusable(pt, stored)
    p.announce(pt, row)
    (hello, trial) = frames(take(p))
    assert hello["progress"]["done"] == 1 and trial["trial"]["id"] == 2 and trial["trial"]["index"] == 1
    assert np.allclose(p.run.x0, pt.x0)

"""One participant's protocol, sans I/O: events in, actions out (docs/protocol.md).

:class:`ParticipantProtocol` is the session's state machine, its flood and storage-quota
rules, the trial lifecycle and the tick rows. It reads no clock, touches no socket and awaits
nothing: every method takes what it needs (``now`` in monotonic seconds, a stored row, a
tick's row) and either returns a value or appends *actions* to :attr:`~ParticipantProtocol.actions`,
which the asyncio adapter (:mod:`server.session.adapter`) carries out in order (the action
types are in :mod:`server.session.actions`):

* :class:`Send` - a control frame (queued in order; the state frames go out at once);
* :class:`Close` - close with a code once everything queued before it is sent;
* :class:`EventRow`, :class:`TickBlock`, :class:`Transition` - writes for the store's writer;
* :class:`ReadyWhenOk` - the store is degraded: call :meth:`~ParticipantProtocol.ready` again
  once it is ok (the participant has been told).

Events in, in the order of a session: :meth:`connected`, :meth:`loaded` (the stored trials),
:meth:`announce` (a trial's row, created or reused), :meth:`client_text` /
:meth:`binary_frame` (client messages; the device check's and the latency messages' halves are
:mod:`server.session.screening` and :mod:`server.session.latency`), :meth:`begin_tick` / :meth:`end_tick` /
:meth:`store_tick` (the clock), :meth:`trial_over` then :meth:`saved` or :meth:`not_saved`
(the trial's commit), :meth:`done`, :meth:`failed`, :meth:`closed` / :meth:`disconnected`.

Stale rule: a tick uses the newest input if it arrived within ``stale_after`` seconds (counted
from the later of its arrival and the trial start) and the tab is not hidden; otherwise it holds
``u_h = [0, 0]`` and the tick is stored with ``stale = 1``. Resume rule: see docs/protocol.md.
"""

from __future__ import annotations

import json
import logging
import math

import numpy as np

from core.trial import TrialRun, expert_reference, trial_metrics
from records.status import TrialStatus
from records.store import CONNECT_EVENT
from records.trials import EVENT_ROW_BYTES
from studies import plan, steps, texts
from studies.ordering import FLOW_ROLES
from studies.requirements import Check, ScreenedOut  # noqa: F401 (the steps next_step returns)
from studies.study import LoadedStudy

from .. import keyboard
from ..throttle import TokenBucket
from .actions import (Close, CompletionShown, EventRow, ReadyWhenOk, SaveAnswers, Send, TickBlock, TrialEnd,
                      Transition)
from .latency import PATH_MESSAGES, ZERO, InputHolder, LatencyMessages
from .messages import PROTOCOL_VERSION, BadMessage, dumps, dumps_state, error, parse_client
from .screening import CheckSteps, DeviceCheck
from .states import CloseCode, SessionState, check_session_transition

log = logging.getLogger("hsc.session")
#: Events a client's messages cause; they count against the participant's storage quota.
CLIENT_EVENTS = ("meta", "visibility", "error")


class ParticipantProtocol(CheckSteps, LatencyMessages):
    """The protocol of one connection of ``participant`` in ``study``.

    ``settings``: the limits (:class:`server.settings.Settings`); ``health``: whether the
    store takes new trials (``ok``, ``message()``, ``write_error``), read only.
    """

    def __init__(self, participant: dict, study: LoadedStudy, settings, health) -> None:
        self.p, self.study, self.settings, self.health = participant, study, settings, health
        self.pid = participant["id"]
        self.state = SessionState.CONNECTED
        self.actions: list = []
        self.plan = plan.participant_plan(study.plant, study.protocol, participant)
        self.completed: set[int] = set()
        self.answered: set[tuple[str, int]] = set()  # (questionnaire, block) stored
        self.asking: steps.Ask | None = None  # the questionnaire on show
        self.bucket = TokenBucket(settings.rate_limit, settings.rate_burst)
        self._limit = settings.max_message_bytes
        self._stale_after = settings.stale_after
        self._block = settings.tick_block
        self._levelling = keyboard.levelling(plan.keyboard_levelled(study.protocol, participant["role"]))
        # The current trial.
        self.planned: plan.PlannedTrial | None = None
        self.trial_row: dict | None = None
        self.run: TrialRun | None = None
        self.reference = None  # expert trajectory from the same x0 (J_ratio denominator)
        self.monitor_label = ""
        self.countdown_left = 0
        self.t_start = 0.0
        self.theta = None
        self.stale_ticks = 0
        self._ticks: list[bytes] = []  # this trial's stored tick rows not yet handed to the writer
        self._ticks_k0 = 0
        self.tick_t, self.tick_late, self.tick_stale, self.tick_levelled = 0.0, 0.0, 0, 0  # the current tick
        self.tick_age = self.tick_rtt = math.nan  # its input's age and the page's round trip, ms
        self._deadline, self._fresh = 0.0, False
        self.input = InputHolder()  # client messages write it, the tick reads it
        self.hidden = False
        # The device and connection check (studies.requirements); a screened-out participant's
        # sessions store no events. The trial whose latency summary the page may send.
        self.check = DeviceCheck(study.protocol.requirements, participant)
        self.quiet = self.check.screened_out
        self.latency_for: int | None = None
        # Flood and quota accounting.
        self.suppressed = 0
        self._last_limit_error = -math.inf
        self._event_budget = settings.event_quota_bytes  # set from the store by loaded()
        self.events_dropped = 0
        self.closed_from: SessionState | None = None

    # -- state machine -------------------------------------------------------------------------
    def _to(self, new: SessionState) -> None:
        check_session_transition(self.state, new)
        log.debug("participant %s: %s -> %s", self.pid, self.state.value, new.value)
        self.state = new

    def describe(self) -> dict:
        """Live view (GET /api/sessions; the adapter adds its send counters)."""
        pt = self.planned
        return {"participant_id": self.pid, "study_id": self.p["study_id"], "role": self.p["role"],
                "state": self.state.value, "trial_index": pt.index if pt else None,
                "total": len(self.plan), "condition": pt.condition if pt else None,
                "k": self.run.k if self.run else None, "theta": self.theta, "stale": self.stale_ticks,
                "rtt_ms": self.input.rtt, "fps": self.input.fps}

    def _progress(self) -> dict:
        return {"done": len(self.completed), "total": len(self.plan)}

    def _event(self, kind: str, data: dict | None = None) -> None:
        if self.quiet:
            return
        tid = self.trial_row["id"] if self.trial_row else None
        text = None if data is None else json.dumps(data, ensure_ascii=False, separators=(",", ":"))
        if kind in CLIENT_EVENTS:
            cost = EVENT_ROW_BYTES + (0 if text is None else len(text.encode()))
            if cost > self._event_budget:
                self.events_dropped += 1
                if self.events_dropped == 1:  # said once; this error is not stored
                    self.actions.append(Send(error(
                        "quota_exceeded", f"this participant's messages have filled their storage quota "
                        f"({self.settings.event_quota_bytes // 1024} KiB of events); meta, visibility and "
                        "error events are no longer stored")))
                return
            self._event_budget -= cost
        self.actions.append(EventRow(self.pid, tid, kind, text))

    def tell(self, code: str, message: str) -> None:
        """An error frame for the participant, stored as an event (its code)."""
        self.actions.append(Send(error(code, message)))
        self._event("error", {"code": code})

    # -- connection ------------------------------------------------------------------------------
    def connected(self, client: str | None, user_agent: str | None) -> None:
        self._event(CONNECT_EVENT, {"client": client, "user_agent": (user_agent or "")[:512] or None})

    def loaded(self, trials: list[dict], event_bytes: int, answered=(), screenings=()) -> None:
        """The participant's stored trials, the bytes its messages' events use, the
        questionnaires answered (``(id, block)``) and the device checks: hello."""
        self.check.load(list(screenings))
        self._event_budget = self.settings.event_quota_bytes - event_bytes
        self.completed = {t["idx"] for t in trials if t["status"] == TrialStatus.COMPLETED.value}
        self.answered = set(answered)
        st, fb = self.study, self.study.protocol.feedback
        self.actions.append(Send(dumps({
            "type": "hello", "protocol": PROTOCOL_VERSION, "participant": self.pid, "role": self.p["role"],
            "study": {"id": st.id, "name": st.name, "show_j_ratio": fb.show_j_ratio, "show_outcome": fb.show_outcome},
            "order": self.p["condition_order"], "task": plan.task_description(st.plant, st.protocol, self.p["role"]),
            "progress": self._progress()})))

    def next_planned(self, finishing: int | None = None) -> plan.PlannedTrial | None:
        """The first planned trial not completed (nor ``finishing``, the trial being committed)."""
        return next((t for t in self.plan if t.index not in self.completed and t.index != finishing), None)

    def next_step(self, finishing: int | None = None) -> "plan.PlannedTrial | steps.Ask | Check | ScreenedOut | None":
        """The next trial, questionnaire, device check, screened-out end or None (done),
        ``finishing`` counted as completed."""
        if (first := self.check.step()) is not None:  # the device check while it is due, or screened out
            return first
        done = self.completed if finishing is None else self.completed | {finishing}
        return steps.next_step(self.plan, self.study.protocol.pages, done, self.answered, self.p["role"])

    def ask(self, ask: steps.Ask) -> None:
        """Send the questionnaire ``ask`` and wait for its answers."""
        self._to(SessionState.AWAITING_ANSWERS)
        self.asking = ask
        self.planned = self.trial_row = None
        self.actions.append(Send(dumps({"type": "questionnaire", "questionnaire": {
            **ask.questionnaire.describe(), "block": ask.block, "condition": ask.condition}})))

    def answers(self, data: dict) -> None:
        """The participant's answers to the questionnaire on show: stored, then the next step."""
        ask = self.asking
        if self.state is not SessionState.AWAITING_ANSWERS or ask is None \
                or (data["questionnaire"], data["block"]) != ask.key:
            self.tell("unexpected_answers", "\"answers\" are only accepted for the questionnaire on show "
                      f"({ask.key if ask else 'none'}); the session is {self.state.value}")
            return
        try:
            rows = steps.answer_rows(ask, data["answers"], self.pid, self.p["study_id"])
        except ValueError as exc:
            self.tell("bad_answers", str(exc)[:300])
            return
        self._to(SessionState.FINISHING)
        self.answered.add(ask.key)
        self.asking = None
        self._event("answers", {"questionnaire": ask.questionnaire.id, "block": ask.block})
        self.actions.append(SaveAnswers(rows))

    @staticmethod
    def reusable(pt: plan.PlannedTrial, trials: list[dict] | None) -> dict | None:
        """The stored attempt of ``pt`` to announce again: its last one, if it never started."""
        attempts = [t for t in (trials or []) if t["idx"] == pt.index]
        return attempts[-1] if attempts and attempts[-1]["status"] == TrialStatus.CREATED.value else None

    def create_args(self, pt: plan.PlannedTrial) -> tuple:
        """The arguments of ``Store.create_trial`` for a new attempt of ``pt``."""
        return (self.pid, pt.index, pt.block, pt.condition, list(pt.x0), pt.seed, self.study.protocol.trial_steps,
                self.study.plant.dt)

    def announce(self, pt: plan.PlannedTrial, row: dict) -> None:
        """Trial ``pt`` has its stored attempt ``row``: prepare it and send ``trial``.

        The arbiter and the expert reference are computed here, between ticks: ~0.3 ms.
        """
        st, proto = self.study, self.study.protocol
        x0 = np.array(pt.x0)
        self.run = TrialRun(st.plant, plan.make_arbiter(pt.condition, st.plant, st.expert, proto), x0,
                            proto.trial_steps)
        self.reference = expert_reference(st.plant, st.expert, x0, proto.trial_steps)
        self.planned, self.trial_row = pt, row
        self.monitor_label = f"P{self.pid} · trial {pt.index + 1}/{len(self.plan)} · {pt.condition}"
        self.theta, self.stale_ticks = None, 0
        self.input.reset()  # no input carries over from the last trial
        self._to(SessionState.AWAITING_READY)
        self.actions.append(Send(dumps({"type": "trial", "trial": {
            "id": row["id"], "index": pt.index, "total": len(self.plan), "attempt": row["attempt"],
            "block": pt.block, "condition": pt.condition, "x0": list(pt.x0), "T": proto.trial_steps,
            "dt": st.plant.dt, "countdown": proto.countdown, "show_j_ratio": proto.feedback.show_j_ratio}})))

    def done(self) -> None:
        """No step is left: ``done`` (with the completion code or redirect, if the protocol has
        one; that it was shown is stored), then close with 1000."""
        self._to(SessionState.DONE)
        msg = {"type": "done", "progress": self._progress()}
        completion = texts.pages(self.study.protocol).completion.for_participant(self.p.get("panel"))
        if completion is not None and self.p["role"] in FLOW_ROLES:  # a pilot previews the end screen too
            msg["completion"] = completion
            self._event("completion", {"code": completion["code"] is not None,
                                       "redirect": completion["redirect"] is not None})
        self.actions.append(CompletionShown(self.pid))  # the end screen went out: completed
        self.actions.append(Send(dumps(msg)))
        self.actions.append(Close(CloseCode.NORMAL))

    # -- client messages ---------------------------------------------------------------------------
    def _allow(self, now: float) -> bool:
        """The flood limit: False (and an error at most once a second) past the rate."""
        if self.bucket.allow(now):
            return True
        self.suppressed += 1
        if now - self._last_limit_error >= 1.0:
            self._last_limit_error = now
            self.tell("rate_limited", f"more than {self.settings.rate_limit:g} messages/s; "
                      "messages are being dropped: send input at most once per frame")
        return False

    def client_text(self, text: str, now: float) -> None:
        """A text frame from the client, received at ``now``."""
        if not self._allow(now):
            return
        if len(text) > self._limit:
            self.tell("too_large", f"message of {len(text)} bytes exceeds {self._limit}")
            return
        try:
            m = parse_client(text)
        except BadMessage as exc:
            self.tell(exc.code, exc.message)
            return
        if m.type == "input":
            self.input.receive(m, now)
        elif m.type in PATH_MESSAGES:  # ping, latency (.latency), device_check (.screening)
            getattr(self, m.type)(m.data)
        elif m.type == "ready":
            self.ready()
        elif m.type == "visibility":
            self.hidden = m.hidden
            self._event("visibility", {"hidden": m.hidden, **(m.data or {})})
        elif m.type == "meta":
            self._event("meta", m.data)
        elif m.type == "answers":
            self.answers(m.data)

    def binary_frame(self, now: float) -> None:
        if self._allow(now):
            self.tell("binary_frame", "binary frames are not accepted; send JSON text frames")

    def ready(self) -> None:
        """The client is ready for the announced trial (or the store is ok again after a ``ready``)."""
        if self.state is not SessionState.AWAITING_READY:
            self.tell("unexpected_ready", f"\"ready\" is only accepted after a \"trial\" message; "
                                          f"the session is {self.state.value}")
            return
        if not self.health.ok:  # no trial starts while the store is degraded: it starts by itself later
            self.actions.append(ReadyWhenOk())
            return
        self._to(SessionState.COUNTDOWN)
        self.countdown_left = int(round(self.study.protocol.countdown / self.study.plant.dt))
        self._event("ready")

    # -- ticks -------------------------------------------------------------------------------------
    def begin_tick(self, deadline: float, now: float):
        """The input half of a tick: ``(TrialRun, u_h)`` to step now, or None (no trial running)."""
        if self.state is SessionState.COUNTDOWN:
            if self.countdown_left > 0:
                self.countdown_left -= 1
                return None
            self._to(SessionState.RUNNING)
            self.t_start = deadline
            # Durable: if its batch fails it is kept and written before the trial's ticks and end.
            self.actions.append(Transition(self.trial_row["id"], TrialStatus.RUNNING, durable=True))
        elif self.state is not SessionState.RUNNING:
            return None
        inp = self.input
        self._fresh = fresh = inp.fresh(now, self.t_start, self._stale_after, self.hidden)
        self.tick_t, self.tick_stale = now - self.t_start, 0 if fresh else 1  # t: when the input was sampled
        self.tick_age, self.tick_rtt = inp.tick_figures(now, fresh)
        self._deadline = deadline
        u, self.tick_levelled = keyboard.tick_input(self._levelling, inp.u if fresh else ZERO,
                                                    fresh and inp.level, self.run.x)
        return self.run, u

    def end_tick(self, row, late: float) -> bytes:
        """The output half, ``late`` s after the deadline: the ``state`` frame (UTF-8 JSON).

        After the trial's last tick the session is finishing (see :meth:`trial_over`).
        """
        self.tick_late = late
        self.theta = theta = row.theta
        stale = self.tick_stale
        self.stale_ticks += stale
        seq, echo, held = self.input.ack(self._fresh, self._deadline + late)
        payload = dumps_state({"type": "state", "k": row.k, "t": round(self.tick_t, 5), "x": row.x_next, "u": row.u,
                               "u_h": row.u_h, "u_a": row.u_a, "theta": theta, "mode": row.mode, "stale": stale == 1,
                               "seq": seq, "echo": echo, "held": held, "last": self.run.done})
        if self.run.done:
            self._to(SessionState.FINISHING)
            self.latency_for = self.trial_row["id"]  # the page's summary comes after this last state
        return payload

    def store_tick(self, k: int, record: bytes) -> None:
        """Keep the tick's stored row (:mod:`records.ticks`); a block goes to the writer every
        ``tick_block`` ticks and at the trial's end (always before its status change)."""
        if not self._ticks:
            self._ticks_k0 = k
        self._ticks.append(record)
        if len(self._ticks) >= self._block or self.state is not SessionState.RUNNING:
            self._flush_ticks()

    def _flush_ticks(self) -> None:
        if self._ticks:
            self.actions.append(TickBlock(self.trial_row["id"], self.pid, self._ticks_k0, len(self._ticks),
                                          b"".join(self._ticks)))
            self._ticks = []

    # -- a trial's end -------------------------------------------------------------------------------
    def trial_over(self) -> TrialEnd:
        """The finished trial's metrics (~0.1 ms) as its completion, and the next planned trial."""
        run, row, pt = self.run, self.trial_row, self.planned
        metrics = trial_metrics(run, self.study.expert, self.reference, self.stale_ticks, self.study.expert_label)
        complete = Transition(row["id"], TrialStatus.COMPLETED, "touchdown" if run.touchdown else "time", metrics)
        return TrialEnd(complete, self.next_step(finishing=pt.index))

    def saving_failed_message(self) -> str:
        return (f"trial {self.planned.index + 1} is over but could not be saved yet "
                f"({self.health.write_error or 'the store failed'}); please wait: the server keeps trying, "
                "and the trial counts as soon as it is saved")

    def saved(self, end: TrialEnd) -> None:
        """The completion is committed: ``trial_end`` (the next trial or ``done`` follows)."""
        pt, metrics = self.planned, end.complete.metrics
        self.completed.add(pt.index)
        self.actions.append(Send(dumps({"type": "trial_end", "trial": {
            "id": self.trial_row["id"], "index": pt.index, "total": len(self.plan), "condition": pt.condition,
            **metrics, "progress": self._progress()}})))

    def not_saved(self) -> None:
        """The completion could not be committed for ``save_retry_seconds``: it stays queued; the
        participant (if still here) is told to come back later, and the connection closes (1011)."""
        if self.state is SessionState.CLOSED:
            return
        what = f"trial {self.planned.index + 1}" if self.planned else "your answers"
        self.actions.append(Send(error(
            "saving_failed", f"{what} could not be saved for "
            f"{self.settings.save_retry_seconds:g} s; it will be saved when the server recovers. Please close "
            "this page and come back later with the same link")))
        self.actions.append(Close(CloseCode.INTERNAL_ERROR))

    def withdrawn(self, moved: bool = False) -> None:
        """The experimenter withdrew (or deleted) this participant while connected: said, closed
        (4403). ``moved``: the session's lease is another connection's now: said, closed (1012)."""
        if self.state is SessionState.CLOSED:
            return
        self.actions.append(Send(error("session_moved", "this connection lost its place to another one of this link "
                                       "(the server reconnected to its database meanwhile); reconnecting") if moved
                                 else error("withdrawn", "the experimenter has ended this participation, so this "
                                            "link no longer runs trials. Contact the experimenter if this is a mistake")))
        self.actions.append(Close(CloseCode.RESUME if moved else CloseCode.WITHDRAWN))

    def failed(self) -> None:
        """This session's step raised (a bug): close with 1011; the trial is kept as interrupted."""
        self.actions.append(Send(error("internal_error", "the server could not step this trial (an internal error, "
                                       "logged); the trial is kept as interrupted: reconnect to resume")))
        self.actions.append(Close(CloseCode.INTERNAL_ERROR))

    # -- the end of the connection -----------------------------------------------------------------------
    def closed(self) -> Transition | None:
        """The connection is gone. A trial counting down or running keeps every tick so far (the
        block is flushed) and is to be marked interrupted: that write is returned."""
        old = self.closed_from = self.state
        if old is not SessionState.CLOSED:
            self._to(SessionState.CLOSED)
        if old in (SessionState.COUNTDOWN, SessionState.RUNNING) and self.trial_row:
            self._flush_ticks()  # ordered before the interruption: the trial keeps them all
            return Transition(self.trial_row["id"], TrialStatus.INTERRUPTED, "disconnected", durable=True)
        return None

    def disconnected(self, dropped_states: int) -> None:
        """The last event of a connection (after everything it started has ended)."""
        self._event("disconnect", {"state": self.closed_from.value, "dropped_states": dropped_states,
                                   "suppressed_messages": self.suppressed, "events_dropped": self.events_dropped})

"""One participant's protocol, sans I/O: events in, actions out (docs/protocol.md).

:class:`ParticipantProtocol` is the session's state machine, its flood and storage-quota
rules, its flow (which step comes next, what is committed in which order) and the trial
lifecycle. It reads no clock, touches no socket and awaits nothing: every method takes what it
needs (``now`` in monotonic seconds, a stored row, a tick's row) and either returns a value or
appends *actions* to :attr:`~ParticipantProtocol.actions`, which the asyncio adapter
(:mod:`server.session.adapter`) carries out in order (the action types are in
:mod:`server.session.actions`, the frames are built in :mod:`server.session.messages`).

Events in, in the order of a session: :meth:`connected`, :meth:`loaded` (the stored trials),
:meth:`advance` (the next step), :meth:`announce` (a trial's row, created or reused),
:meth:`client_text` / :meth:`binary_frame` (client messages), the ticks
(:mod:`~server.session.ticking`), :meth:`trial_over` then :meth:`saved` or ``not_saved``,
:meth:`committed` (answers or a check stored), :meth:`done`, the ends
(:mod:`~server.session.endings`). The device check's, the questionnaires' and the latency
messages' halves are :mod:`~server.session.screening`, :mod:`~server.session.questionnaires`
and :mod:`~server.session.latency`. Resume rule: see docs/protocol.md.
"""

from __future__ import annotations

import json
import logging
import math

import numpy as np

from core.trial import TrialRun, trial_metrics
from records.status import TrialStatus
from records.trials import CONNECT_EVENT, EVENT_ROW_BYTES
from studies import plan, steps, texts
from studies.ordering import FLOW_ROLES
from studies.requirements import Check, ScreenedOut  # noqa: F401 (the steps next_step returns)
from studies.study import LoadedStudy

from .. import keyboard
from ..throttle import TokenBucket
from . import messages
from .actions import After, Close, CompletionShown, CreateTrial, EventRow, ReadyWhenOk, Send, TrialEnd, Transition
from .endings import Endings
from .latency import PATH_MESSAGES, InputHolder, LatencyMessages
from .messages import BadMessage, error, parse_client
from .questionnaires import QuestionnaireSteps
from .references import ReferenceCosts
from .screening import CheckSteps, DeviceCheck
from .states import CloseCode, SessionState, check_session_transition
from .ticking import TickSteps

log = logging.getLogger("hsc.session")
#: Events a client's messages cause; they count against the participant's storage quota.
CLIENT_EVENTS = ("meta", "visibility", "error")
#: How long ``done`` waits for the page's latency summary of the last trial (docs/protocol.md).
LATENCY_GRACE = 2.0


class ParticipantProtocol(CheckSteps, QuestionnaireSteps, LatencyMessages, TickSteps, Endings):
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
        self.references = ReferenceCosts(study, self.plan)  # the J_ratio denominators, ahead
        self.reference: float | None = None  # this trial's
        self.monitor_label = ""
        self.countdown_left = 0
        self.t_start = 0.0
        self.theta = None
        self.stale_ticks = 0
        self._ticks: list[bytes] = []  # this trial's stored tick rows not yet handed to the writer
        self._ticks_k0 = 0
        # The tick between begin_tick and end_tick (server.session.ticking): its TickFields' parts.
        self._t, self._stale, self._levelled, self._age, self._rtt = 0.0, 0, 0, math.nan, math.nan
        self._deadline, self._fresh = 0.0, False
        self.input = InputHolder()  # client messages write it, the tick reads it
        self.hidden = False
        # The device and connection check (studies.requirements); a screened-out participant's
        # sessions store no events. The trial whose latency summary the page may send.
        self.check = DeviceCheck(study.protocol.requirements, participant)
        self.quiet = self.check.screened_out
        self.latency_for: int | None = None
        self._awaiting_summary = False  # done waits for the last trial's summary (advance)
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
        self.actions.append(Send(messages.hello(
            self.pid, self.p["role"],
            {"id": st.id, "name": st.name, "show_j_ratio": fb.show_j_ratio, "show_outcome": fb.show_outcome},
            self.p["condition_order"], plan.task_description(st.plant, st.protocol, self.p["role"]), self._progress())))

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

    def advance(self, step=None, trials: list[dict] | None = None, queued: bool = False) -> None:
        """Take the next step: ``step`` (else the first not done, :meth:`next_step`).

        A trial is announced with a stored attempt that never started (among ``trials``, at
        hello), else its insert is asked for (:class:`CreateTrial`; ``queued``: it went with the
        last trial's completion); a questionnaire, the device check or the screened-out end is
        sent; with none left the session is done, once the page's latency summary of the last
        trial is in (or :data:`LATENCY_GRACE` s have passed: :meth:`summary_overdue`).
        """
        if self.state is SessionState.CLOSED:
            return
        step = step or self.next_step()
        if step is None:
            if self.latency_for is not None and self.input.seq is not None:  # a page that sends summaries
                self._awaiting_summary = True
                self.actions.append(After(LATENCY_GRACE, "summary_overdue"))
            else:
                self.done()
        elif not isinstance(step, plan.PlannedTrial):  # a questionnaire, the device check, screened out
            self.take_step(step)
        elif (row := self.reusable(step, trials)) is not None:
            self.announce(step, row)
        else:
            self.actions.append(CreateTrial(step, self.create_args(step), queued))

    def summary_in(self) -> None:
        """The last trial's latency summary is stored, or :data:`LATENCY_GRACE` s passed without
        it (``summary_overdue``): done, if ``done`` waited for it."""
        if self._awaiting_summary and self.state is not SessionState.CLOSED:
            self._awaiting_summary = False
            self.done()

    summary_overdue = summary_in

    def committed(self) -> None:
        """A write the next step waited for (a questionnaire's answers, a device check) is committed."""
        if self.state is SessionState.FINISHING:
            self.advance()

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

        The arbiter is built here, between ticks; the expert reference's cost comes from
        :class:`~server.session.references.ReferenceCosts` (computed ten trials at a time).
        """
        if self.state is SessionState.CLOSED:
            return
        st, proto = self.study, self.study.protocol
        x0 = np.array(pt.x0)
        self.run = TrialRun(st.plant, plan.make_arbiter(pt.condition, st.plant, st.expert, proto), x0,
                            proto.trial_steps)
        self.reference = self.references.cost(pt)
        self.planned, self.trial_row = pt, row
        self.monitor_label = f"P{self.pid} · trial {pt.index + 1}/{len(self.plan)} · {pt.condition}"
        self.theta, self.stale_ticks = None, 0
        self.input.reset()  # no input carries over from the last trial
        self._to(SessionState.AWAITING_READY)
        self.actions.append(Send(messages.trial({
            "id": row["id"], "index": pt.index, "total": len(self.plan), "attempt": row["attempt"],
            "block": pt.block, "condition": pt.condition, "x0": list(pt.x0), "T": proto.trial_steps,
            "dt": st.plant.dt, "countdown": proto.countdown, "show_j_ratio": proto.feedback.show_j_ratio})))

    def done(self) -> None:
        """No step is left: ``done`` (with the completion code or redirect, if the protocol has
        one; that it was shown is stored), then close with 1000."""
        self._to(SessionState.DONE)
        completion = texts.pages(self.study.protocol).completion.for_participant(self.p.get("panel"))
        if completion is not None and self.p["role"] in FLOW_ROLES:  # a pilot previews the end screen too
            self._event("completion", {"code": completion["code"] is not None,
                                       "redirect": completion["redirect"] is not None})
        else:
            completion = None
        self.actions.append(CompletionShown(self.pid))  # the end screen went out: completed
        self.actions.append(Send(messages.done(self._progress(), completion)))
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

    def store_ok(self) -> None:
        """The store is ok again after :class:`ReadyWhenOk`: the trial starts, if still awaited."""
        if self.state is SessionState.AWAITING_READY:
            self.ready()

    # -- a trial's end -------------------------------------------------------------------------------
    def trial_over(self) -> TrialEnd:
        """The finished trial's metrics (~0.1 ms) as its completion, and the next planned trial."""
        run, row, pt = self.run, self.trial_row, self.planned
        metrics = trial_metrics(run, self.study.expert, self.reference, self.stale_ticks, self.study.expert_label)
        complete = Transition(row["id"], TrialStatus.COMPLETED, "touchdown" if run.touchdown else "time", metrics)
        step = self.next_step(finishing=pt.index)
        # The next trial's insert goes with the completion (one writer transaction), unless the
        # store is degraded: it is then created once the completion is saved and the store is ok.
        create = self.create_args(step) if isinstance(step, plan.PlannedTrial) and self.health.ok else None
        return TrialEnd(complete, step, create)

    def saved(self, end: TrialEnd) -> None:
        """The completion is committed: ``trial_end``, then the next step (:meth:`advance`)."""
        pt, metrics = self.planned, end.complete.metrics
        self.completed.add(pt.index)
        self.actions.append(Send(messages.trial_end({"id": self.trial_row["id"], "index": pt.index,
                                                     "total": len(self.plan), "condition": pt.condition},
                                                    metrics, self._progress())))
        if self.state is SessionState.FINISHING:
            self.advance(end.next, queued=end.create is not None)

"""One participant's live connection: protocol state machine, input holder, tick, outbox.

Three concurrent parts per connection, none awaiting another session:

* the receive task parses frames and only *stores* the newest input (with arrival time);
* the clock ticks it at each deadline with its phase group: :meth:`begin_tick` (read input),
  one batched step of the group (arbiter, plant), :meth:`end_tick` (state frame to the
  outbox), :meth:`store_tick` (the tick's row, handed to the writer in blocks);
* the send task drains the outbox; when a client falls behind, the oldest state frames are
  dropped (counted), control messages never.

Stale rule: a tick uses the newest input if it arrived within ``stale_after`` seconds (counted
from the later of its arrival and the trial start) and the tab is not hidden; otherwise it holds
``u_h = [0, 0]`` and the tick is stored with ``stale = 1``. Resume rule: see docs/protocol.md.

Storage failures (docs/protocol.md, *When the server cannot save*): a trial's end is
announced only after its commit. When a commit fails the participant gets one error
(``saving_failed``) and the session retries with back-off; after ``save_retry_seconds`` it
gives up, closes with 1011 and leaves the completion queued (durable) for when the store
recovers. While the store is degraded no new trial is created or started: the participant
gets ``storage_unavailable`` once, and the session goes on by itself when the store is ok.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections import deque

import numpy as np
from starlette.websockets import WebSocket, WebSocketDisconnect

from core.batch import TickRow
from core.trial import TrialRun, expert_reference
from records.status import TrialStatus
from records.store import CONNECT_EVENT
from records.trials import EVENT_ROW_BYTES
from studies import plan
from studies.study import LoadedStudy

from .messages import BadMessage, dumps, dumps_state, error, parse_client
from .runtime import Runtime
from .settings import PROTOCOL_VERSION
from .socket_protocol import SessionSocketProtocol
from .states import CloseCode, SessionState, check_session_transition
from .throttle import TokenBucket
from .writer import MAX_BACKOFF, StoreUnavailable

log = logging.getLogger("hsc.session")
ZERO = (0.0, 0.0)
CLOSE_NORMAL = "\x00close"  # outbox sentinels (compared by identity)
CLOSE_INTERNAL = "\x00close-internal"
#: Events a client's messages cause; they count against the participant's storage quota.
CLIENT_EVENTS = ("meta", "visibility", "error")


class Outbox:
    """Per-connection send buffer: control frames always kept, at most ``max_states`` states."""

    def __init__(self, max_states: int) -> None:
        self.max_states = max_states
        self._items: deque[tuple[bool, str]] = deque()
        self._states = 0
        self._waiter: asyncio.Future | None = None  # the send task, when it waits for a frame
        self.dropped_states = 0

    def put(self, text: str, state: bool = False) -> None:
        if state:
            if self._states >= self.max_states:
                for i, (is_state, _) in enumerate(self._items):
                    if is_state:
                        del self._items[i]
                        break
                self._states -= 1
                self.dropped_states += 1
            self._states += 1
        self._items.append((state, text))
        w = self._waiter
        if w is not None:
            self._waiter = None
            if not w.done():
                w.set_result(None)

    async def get(self) -> str:
        while not self._items:
            self._waiter = w = asyncio.get_running_loop().create_future()
            try:
                await w
            finally:
                if self._waiter is w:
                    self._waiter = None
        is_state, text = self._items.popleft()
        if is_state:
            self._states -= 1
        return text

    def __len__(self) -> int:
        return len(self._items)


class _Resume:
    """A send that began in :meth:`ParticipantSession._send_state` and had to wait (the
    transport paused writing): the send task finishes it, exactly as a task would run it."""

    __slots__ = ("coro", "waiting")

    def __init__(self, coro, waiting) -> None:
        self.coro, self.waiting = coro, waiting

    async def finish(self) -> None:
        coro, waiting = self.coro, self.waiting
        try:
            while True:
                try:
                    if waiting is None:  # a bare yield
                        await asyncio.sleep(0)
                    else:  # a future: wait for it as a task would (which clears the flag first)
                        waiting._asyncio_future_blocking = False
                        await waiting
                except BaseException as exc:  # cancellation or failure: into the send, as a task would
                    waiting = coro.throw(exc)
                    continue
                waiting = coro.send(None)
        except StopIteration:
            return


class ParticipantSession:
    def __init__(self, rt: Runtime, ws: WebSocket, participant: dict, receive, send) -> None:
        self.rt, self.ws, self.p = rt, ws, participant
        # The 30 Hz path uses the server's own ASGI callables (see ParticipantSockets).
        self._receive, self._send = receive, send
        self._socket = SessionSocketProtocol.of(send)  # the fast paths, under the platform's uvicorn config
        self.token = participant["token"]
        s = rt.settings
        self.state = SessionState.CONNECTED
        self.outbox = Outbox(s.send_queue_states)
        self._sending = False  # the send task is in the middle of a send
        self._send_failed = False  # the connection refused a send: stop sending
        self.bucket = TokenBucket(s.rate_limit, s.rate_burst)
        self._limit = s.max_message_bytes
        self.study: LoadedStudy = rt.study(participant["study_id"])
        self.plan = plan.participant_plan(self.study.plant, self.study.protocol, participant)
        self.completed: set[int] = set()
        # Current trial.
        self.planned: plan.PlannedTrial | None = None
        self.trial_row: dict | None = None
        self.run: TrialRun | None = None
        self.reference = None  # expert trajectory from the same x0 (J_ratio denominator)
        self.countdown_left = 0
        self.t_start = 0.0
        self.theta = None
        self.stale_ticks = 0
        self._ticks: list[bytes] = []  # this trial's stored tick rows not yet handed to the writer
        self._ticks_k0 = 0
        self.tick_t, self.tick_late, self.tick_stale = 0.0, 0.0, 0  # the current tick (see clock)
        self._block = s.tick_block
        # Input holder (written by the receive task, read by the tick).
        self.u_latest = ZERO
        self.u_at = -math.inf
        self.hidden = False
        # Flood accounting.
        self.suppressed = 0
        self._last_limit_error = -math.inf
        self._finishing: asyncio.Task | None = None
        self._announcing: asyncio.Task | None = None
        self._ready_waiter: asyncio.Task | None = None
        self._gone = asyncio.Event()  # set when the connection closes: every wait ends
        # Storage quota for the events a client's messages cause (set from the store in serve()).
        self._event_budget = s.event_quota_bytes
        self.events_dropped = 0

    # -- state machine -------------------------------------------------------------------------
    def _to(self, new: SessionState) -> None:
        check_session_transition(self.state, new)
        log.debug("participant %s: %s -> %s", self.p["id"], self.state.value, new.value)
        self.state = new

    def describe(self) -> dict:
        """Live view for GET /api/sessions."""
        pt = self.planned
        return {"participant_id": self.p["id"], "study_id": self.p["study_id"], "role": self.p["role"],
                "state": self.state.value, "trial_index": pt.index if pt else None,
                "total": len(self.plan), "condition": pt.condition if pt else None,
                "k": self.run.k if self.run else None, "theta": self.theta,
                "stale": self.stale_ticks, "dropped_states": self.outbox.dropped_states}

    def _event(self, kind: str, data: dict | None = None) -> None:
        tid = self.trial_row["id"] if self.trial_row else None
        text = None if data is None else json.dumps(data, ensure_ascii=False, separators=(",", ":"))
        if kind in CLIENT_EVENTS:
            cost = EVENT_ROW_BYTES + (0 if text is None else len(text.encode()))
            if cost > self._event_budget:
                self.events_dropped += 1
                if self.events_dropped == 1:  # said once; this error is not stored
                    self.outbox.put(error("quota_exceeded", f"this participant's messages have filled their storage "
                                          f"quota ({self.rt.settings.event_quota_bytes // 1024} KiB of events); "
                                          "meta, visibility and error events are no longer stored"))
                return
            self._event_budget -= cost
        self.rt.writer.event((self.p["id"], tid, time.time(), kind, text))

    # -- connection lifecycle ------------------------------------------------------------------
    async def serve(self) -> None:
        """Run the protocol until the client leaves or the protocol is done."""
        ws = self.ws
        self._event(CONNECT_EVENT, {"client": ws.client.host if ws.client else None,
                                "user_agent": (ws.headers.get("user-agent") or "")[:512] or None})
        trials, used = await asyncio.to_thread(self._stored)
        self._event_budget = self.rt.settings.event_quota_bytes - used
        self.completed = {t["idx"] for t in trials if t["status"] == TrialStatus.COMPLETED.value}
        self.outbox.put(dumps({"type": "hello", "protocol": PROTOCOL_VERSION, "participant": self.p["id"],
                               "role": self.p["role"], "study": {"id": self.study.id, "name": self.study.name,
                                         "show_j_ratio": self.study.protocol.feedback.show_j_ratio,
                                         "show_outcome": self.study.protocol.feedback.show_outcome},
                               "order": self.p["condition_order"],
                               "task": plan.task_description(self.study.plant, self.study.protocol),
                               "progress": {"done": len(self.completed), "total": len(self.plan)}}))
        sender = asyncio.create_task(self._send_loop())
        self.rt.clock.add(self)
        try:
            # Announced while frames are received: the wait for a degraded store ends on a disconnect.
            self._announcing = asyncio.get_running_loop().create_task(self._next_or_done(trials))
            await self._receive_loop()
        finally:
            await self._close(sender)

    def _stored(self) -> tuple[list[dict], int]:
        """(worker thread) This participant's trials, and the bytes of events its messages stored."""
        store = self.rt.store
        return store.list_trials(participant_id=self.p["id"]), store.event_bytes(self.p["id"], CLIENT_EVENTS)

    async def _close(self, sender: asyncio.Task) -> None:
        self._gone.set()
        self.rt.clock.discard(self)
        for task in (self._announcing, self._ready_waiter):
            if task is not None and not task.done():
                task.cancel()
        if self.rt.monitor is not None:
            self.rt.monitor.end(self.p["id"])
        old = self.state
        if old is not SessionState.CLOSED:
            self._to(SessionState.CLOSED)
        if old in (SessionState.COUNTDOWN, SessionState.RUNNING) and self.trial_row:
            # Ordered after every tick already queued: the interrupted trial keeps them all.
            # Durable: written when the store takes writes again, if it does not now.
            self._flush_ticks()
            fut = self.rt.writer.call(self.rt.store.transition_trial, self.trial_row["id"],
                                      TrialStatus.INTERRUPTED, reason="disconnected", durable=True)
            fut.add_done_callback(_log_failure)
            if self.rt.health.ok:
                await asyncio.wait({fut}, timeout=5.0)
        for task in (self._announcing, self._ready_waiter, self._finishing):
            if task is not None:
                await asyncio.gather(task, return_exceptions=True)
        self._event("disconnect", {"state": old.value, "dropped_states": self.outbox.dropped_states,
                                   "suppressed_messages": self.suppressed, "events_dropped": self.events_dropped})
        sender.cancel()
        await asyncio.gather(sender, return_exceptions=True)
        if self.rt.sessions.get(self.token) is self:
            del self.rt.sessions[self.token]

    async def shutdown(self) -> None:
        """Server stopping: close the socket (the serve() finally block records the rest)."""
        try:
            await self.ws.close(CloseCode.GOING_AWAY)
        except Exception:
            pass

    async def _send_loop(self) -> None:
        get, send = self.outbox.get, self._send
        try:
            while True:
                text = await get()
                self._sending = True
                try:
                    if type(text) is _Resume:
                        await text.finish()
                    elif text is CLOSE_NORMAL or text is CLOSE_INTERNAL:
                        code = CloseCode.NORMAL if text is CLOSE_NORMAL else CloseCode.INTERNAL_ERROR
                        await send({"type": "websocket.close", "code": int(code), "reason": ""})
                        return
                    else:
                        await send({"type": "websocket.send", "text": text})
                finally:
                    self._sending = False
        except (WebSocketDisconnect, RuntimeError, OSError):
            self._send_failed = True  # the receive loop sees the disconnect and cleans up

    def _send_state(self, payload: bytes) -> None:
        """Send a state frame (UTF-8 JSON) at once when nothing is queued or being sent, else queue it.

        The frame is normally written straight to the socket
        (:meth:`server.socket_protocol.SessionSocketProtocol.write_text`: no send task, no ASGI
        send). Where that declines, the ASGI send is run right here, and when it has to wait
        (the client is not reading and the transport paused writing) the send task finishes
        it and later states queue in the bounded outbox behind it, the oldest dropped first.
        """
        if self._sending or len(self.outbox) or self._send_failed:
            if not self._send_failed:
                self.outbox.put(payload.decode(), state=True)
            return
        if self._socket is not None and self._socket.write_text(payload):
            return
        coro = self._send({"type": "websocket.send", "text": payload.decode()})
        try:
            waiting = coro.send(None)
        except StopIteration:
            return
        except (WebSocketDisconnect, RuntimeError, OSError):
            self._send_failed = True
            return
        self._sending = True  # until the send task has finished this send
        self.outbox.put(_Resume(coro, waiting))

    # -- protocol ------------------------------------------------------------------------------
    def _next_planned(self, finishing: int | None = None) -> plan.PlannedTrial | None:
        """The first planned trial not completed (nor ``finishing``, the trial being committed)."""
        return next((t for t in self.plan if t.index not in self.completed and t.index != finishing), None)

    def _create_row(self, pt: plan.PlannedTrial) -> asyncio.Future:
        """Queue the insert of a new attempt of ``pt`` (through the writer: no second thread
        contending for the database)."""
        st, proto = self.study, self.study.protocol
        return self.rt.writer.call(self.rt.store.create_trial, self.p["id"], pt.index, pt.block, pt.condition,
                                   list(pt.x0), pt.seed, proto.trial_steps, st.plant.dt)

    async def _next_or_done(self, trials: list[dict] | None = None) -> None:
        nxt = self._next_planned()
        if nxt is None:
            self._to(SessionState.DONE)
            self.outbox.put(dumps({"type": "done", "progress": {"done": len(self.completed), "total": len(self.plan)}}))
            self._close_when_sent()
            return
        await self._announce(nxt, trials)

    async def _announce(self, pt: plan.PlannedTrial, trials: list[dict] | None,
                        created: asyncio.Future | None = None) -> None:
        """Create (or reuse a never-started) attempt of trial ``pt`` and send ``trial``;
        ``created``: the insert of its row, already queued (see :meth:`_finish`).

        The arbiter and the expert reference are computed here, on the loop, between ticks:
        ~0.3 ms, less than a worker thread would cost the ticks by holding the GIL.
        """
        attempts = [t for t in (trials or []) if t["idx"] == pt.index]
        reuse = attempts[-1] if attempts and attempts[-1]["status"] == TrialStatus.CREATED.value else None
        proto = self.study.protocol
        row = reuse
        if row is None and created is not None:
            try:
                row = await created
            except StoreUnavailable:
                pass
        try:
            while row is None:  # no new trial while the store is degraded; retried until it is created
                if not await self._until_ok():
                    return
                row = await self._commit(self._create_row(pt), lambda: self._create_row(pt), "storage_unavailable",
                                         self.rt.health.message, limit=math.inf)
        except StoreUnavailable:  # the connection closed while retrying
            return
        if self.state is SessionState.CLOSED:
            return
        run, ref = self._prepare(pt)
        self.planned, self.trial_row, self.run, self.reference = pt, row, run, ref
        self._monitor_label = f"P{self.p['id']} · trial {pt.index + 1}/{len(self.plan)} · {pt.condition}"
        self.theta, self.stale_ticks = None, 0
        self.u_latest, self.u_at = ZERO, -math.inf  # no input carries over from the last trial
        self._to(SessionState.AWAITING_READY)
        self.outbox.put(dumps({"type": "trial", "trial": {
            "id": row["id"], "index": pt.index, "total": len(self.plan), "attempt": row["attempt"],
            "block": pt.block, "condition": pt.condition, "x0": list(pt.x0), "T": proto.trial_steps,
            "dt": self.study.plant.dt, "countdown": proto.countdown,
            "show_j_ratio": proto.feedback.show_j_ratio}}))

    def _prepare(self, pt: plan.PlannedTrial):
        """The trial's arbiter and run, and the expert reference from its x0 (J_ratio)."""
        st, proto = self.study, self.study.protocol
        arbiter = plan.make_arbiter(pt.condition, st.plant, st.expert, proto)
        x0 = np.array(pt.x0)
        run = TrialRun(st.plant, arbiter, x0, proto.trial_steps)
        return run, expert_reference(st.plant, st.expert, x0, proto.trial_steps)

    def _ready(self) -> None:
        if self.state is not SessionState.AWAITING_READY:
            self._send_error("unexpected_ready", f"\"ready\" is only accepted after a \"trial\" message; "
                                                 f"the session is {self.state.value}")
            return
        if not self.rt.health.ok:  # no trial starts while the store is degraded: it starts by itself later
            if self._ready_waiter is None:
                self._ready_waiter = asyncio.get_running_loop().create_task(self._ready_when_ok())
            return
        self._to(SessionState.COUNTDOWN)
        self.countdown_left = int(round(self.study.protocol.countdown / self.study.plant.dt))
        self._event("ready")

    async def _ready_when_ok(self) -> None:
        try:
            ok = await self._until_ok()
        finally:
            self._ready_waiter = None
        if ok and self.state is SessionState.AWAITING_READY:
            self._ready()

    # -- storage failures --------------------------------------------------------------------------
    async def _until_ok(self) -> bool:
        """Wait until the store is ok (True) or the connection is gone (False); the participant is
        told why (``storage_unavailable``) when it has to wait."""
        health = self.rt.health
        if health.ok:
            return self.state is not SessionState.CLOSED
        self._send_error("storage_unavailable", health.message())
        waits = {asyncio.ensure_future(health.wait_ok()), asyncio.ensure_future(self._gone.wait())}
        try:
            await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for w in waits:
                w.cancel()
        return self.state is not SessionState.CLOSED and health.ok

    async def _commit(self, fut: asyncio.Future, again, code: str, message, limit: float):
        """The result of the writer call ``fut`` once it commits. After a failed batch the call is
        queued again (``again()``) with back-off, 0.25 s doubling to 2 s; the participant is told
        once (error ``code``, ``message()``). Raises StoreUnavailable after ``limit`` seconds,
        or at once when the connection is gone."""
        delay, told, give_up = 0.25, False, time.monotonic() + limit
        while True:
            try:
                return await fut
            except StoreUnavailable:
                if self.state is SessionState.CLOSED or time.monotonic() + delay > give_up:
                    raise
                if not told:
                    told = True
                    self._send_error(code, message())
            try:  # sleep, unless the connection goes
                await asyncio.wait_for(self._gone.wait(), delay)
            except TimeoutError:
                pass
            delay = min(2 * delay, MAX_BACKOFF)
            fut = again()

    def tick_failed(self) -> None:
        """This session's step raised (a bug): stop ticking it and close with 1011.

        The receive loop then sees the close, and the running trial is stored as interrupted
        with every tick so far; reconnecting resumes the protocol as after any disconnect.
        """
        self.rt.clock.discard(self)
        self.outbox.put(error("internal_error", "the server could not step this trial (an internal error, "
                              "logged); the trial is kept as interrupted: reconnect to resume"))
        self.outbox.put(CLOSE_INTERNAL)

    def begin_tick(self, deadline: float):
        """The input half of a tick: ``(TrialRun, u_h)`` to step now, or None (no trial running).

        The shared clock steps the runs of a whole phase group together
        (:func:`core.batch.step_many`) and then calls :meth:`end_tick` with each row.
        """
        if self.state is SessionState.COUNTDOWN:
            if self.countdown_left > 0:
                self.countdown_left -= 1
                return
            self._to(SessionState.RUNNING)
            self.t_start = deadline
            # Durable: if its batch fails it is kept and written before the trial's ticks and end.
            fut = self.rt.writer.call(self.rt.store.transition_trial, self.trial_row["id"], TrialStatus.RUNNING,
                                      durable=True)
            fut.add_done_callback(_log_failure)
        elif self.state is not SessionState.RUNNING:
            return None
        now = time.monotonic()
        fresh = (not self.hidden) and now - max(self.u_at, self.t_start) <= self.rt.settings.stale_after
        self.tick_t, self.tick_stale = now - self.t_start, 0 if fresh else 1  # t: when the input was sampled
        return self.run, (self.u_latest if fresh else ZERO)

    def end_tick(self, row: TickRow, deadline: float) -> None:
        """The output half: stream the tick (the clock then stores it with :meth:`store_tick`)."""
        self.tick_late = time.monotonic() - deadline  # when the state is out, after the (batched) step
        self.rt.lateness.add(self.tick_late)
        self.theta = theta = row.theta
        stale = self.tick_stale
        self.stale_ticks += stale
        k, xn = row.k, row.x_next
        if (mon := self.rt.monitor) is not None:  # O(1): stores the newest sample only
            mon.publish(self.p["id"], self._monitor_label, xn, theta, k)
        self._send_state(dumps_state({"type": "state", "k": k, "t": round(self.tick_t, 5), "x": xn, "u": row.u,
                                      "u_h": row.u_h, "u_a": row.u_a, "theta": theta, "mode": row.mode,
                                      "stale": stale == 1}))
        if self.run.done:
            self._to(SessionState.FINISHING)
            self._finishing = asyncio.get_running_loop().create_task(self._finish())

    def store_tick(self, k: int, record: bytes) -> None:
        """Keep the tick's stored row; hand a block to the writer every ``tick_block`` ticks and
        at the trial's end (always before the trial's status change is queued)."""
        if not self._ticks:
            self._ticks_k0 = k
        self._ticks.append(record)
        if len(self._ticks) >= self._block or self.state is not SessionState.RUNNING:
            self._flush_ticks()

    def _flush_ticks(self) -> None:
        if self._ticks:
            self.rt.writer.ticks(self.trial_row["id"], self.p["id"], self._ticks_k0, len(self._ticks),
                                 b"".join(self._ticks))
            self._ticks = []

    async def _finish(self) -> None:
        """Trial over: metrics, commit (after all its ticks), trial_end, then the next trial.

        The next trial's row is queued with the commit, so both are written in one writer
        transaction: one round trip between trials instead of two (the pause between trials
        was 0.1-0.2 s at p99 with 400 sessions, each round trip waiting on the writer).
        If the commit fails, neither is written; the end is retried (see :meth:`_commit`) and
        the next trial created once it is saved and the store is ok.
        """
        run, row, pt = self.run, self.trial_row, self.planned
        summary = run.summary(self.study.expert, self.reference)  # ~0.1 ms, on the loop (see _announce)
        metrics = summary.to_record()
        metrics["stale_ticks"] = self.stale_ticks
        metrics["expert_model"] = self.study.expert_label
        reason = "touchdown" if run.touchdown else "time"

        def complete(durable: bool = False) -> asyncio.Future:
            return self.rt.writer.call(self.rt.store.transition_trial, row["id"], TrialStatus.COMPLETED,
                                       reason=reason, metrics=metrics, durable=durable)

        completed = complete()
        nxt = self._next_planned(finishing=pt.index)
        created = self._create_row(nxt) if nxt is not None and self.rt.health.ok else None
        try:
            await self._commit(completed, complete, "saving_failed", lambda: (
                f"trial {pt.index + 1} is over but could not be saved yet "
                f"({self.rt.health.write_error or 'the store failed'}); please wait: the server keeps trying, "
                "and the trial counts as soon as it is saved"), limit=self.rt.settings.save_retry_seconds)
        except StoreUnavailable:
            # Given up (or the participant left): the end stays queued and is written when the store
            # recovers; the participant is not told it ended, and resumes after it when reconnecting.
            complete(durable=True).add_done_callback(_log_failure)
            if self.state is not SessionState.CLOSED:
                self.outbox.put(error("saving_failed", f"trial {pt.index + 1} could not be saved for "
                                      f"{self.rt.settings.save_retry_seconds:g} s; it will be saved when the server "
                                      "recovers. Please close this page and come back later with the same link"))
                self.outbox.put(CLOSE_INTERNAL)
            return
        except Exception:  # a bug (e.g. an illegal transition): said, logged, closed; the trial is kept
            log.exception("could not store the end of trial %s", row["id"])
            self.tick_failed()
            return
        finally:
            if created is not None:
                created.add_done_callback(_log_failure)
        self.completed.add(pt.index)
        self.outbox.put(dumps({"type": "trial_end", "trial": {
            "id": row["id"], "index": pt.index, "total": len(self.plan), "condition": pt.condition,
            **metrics, "progress": {"done": len(self.completed), "total": len(self.plan)}}}))
        if self.state is SessionState.FINISHING:
            await (self._announce(nxt, None, created) if nxt is not None else self._next_or_done())

    def _close_when_sent(self) -> None:
        """Close with 1000 after everything queued so far has been sent (ordered via the outbox)."""
        if self.rt.sessions.get(self.token) is self:  # a reconnect after done must not see us
            del self.rt.sessions[self.token]
        self.outbox.put(CLOSE_NORMAL)

    # -- receiving -----------------------------------------------------------------------------
    async def _receive_loop(self) -> None:
        """Until the client leaves: each text frame to :meth:`_on_text`.

        Under the platform's uvicorn config the frames are tapped as they are parsed
        (:meth:`~server.socket_protocol.SessionSocketProtocol.tap_text`) once nothing waits in
        the ASGI queue; ``receive`` then only brings what uvicorn keeps for itself (binary
        frames, the disconnect).
        """
        receive, sock, tapped = self._receive, self._socket, False
        while True:
            if sock is not None and not tapped:
                tapped = sock.tap_text(self._on_text_tapped)
            msg = await receive()
            if msg["type"] == "websocket.disconnect":
                return
            text = msg.get("text")
            if text is None:
                if self._allow(time.monotonic()):
                    self._send_error("binary_frame", "binary frames are not accepted; send JSON text frames")
                continue
            self._on_text(text)

    def _on_text_tapped(self, text: str) -> None:
        try:
            self._on_text(text)
        except Exception:  # inside the protocol's data_received: log, never raise
            log.exception("participant %s: a message could not be handled", self.p["id"])

    def _allow(self, now: float) -> bool:
        """The flood limit: False (and an error at most once a second) past the rate."""
        if self.bucket.allow(now):
            return True
        self.suppressed += 1
        if now - self._last_limit_error >= 1.0:
            self._last_limit_error = now
            self._send_error("rate_limited", f"more than {self.rt.settings.rate_limit:g} messages/s; "
                             "messages are being dropped: send input at most once per frame")
        return False

    def _on_text(self, text: str) -> None:
        self.rt.clock.poll()  # due ticks first (see SharedClock.poll)
        now = time.monotonic()
        if not self._allow(now):
            return
        if len(text) > self._limit:
            self._send_error("too_large", f"message of {len(text)} bytes exceeds {self._limit}")
            return
        try:
            self._handle(parse_client(text), now)
        except BadMessage as exc:
            self._send_error(exc.code, exc.message)

    def _handle(self, m, now: float) -> None:
        if m.type == "input":
            self.u_latest, self.u_at = m.u, now
        elif m.type == "ready":
            self._ready()
        elif m.type == "visibility":
            self.hidden = m.hidden
            self._event("visibility", {"hidden": m.hidden, **(m.data or {})})
        elif m.type == "meta":
            self._event("meta", m.data)

    def _send_error(self, code: str, message: str) -> None:
        self.outbox.put(error(code, message))
        self._event("error", {"code": code})


def _log_failure(fut: asyncio.Future) -> None:
    """For writes nobody awaits: a bug is logged (a failed batch is logged by the writer)."""
    if not fut.cancelled() and fut.exception() is not None and not isinstance(fut.exception(), StoreUnavailable):
        log.error("trial transition failed: %s", fut.exception())


async def refuse(ws: WebSocket, code: str, message: str, close_code: CloseCode) -> None:
    """Accept only to say why, then close (a browser cannot read an HTTP rejection)."""
    await ws.accept()
    await ws.send_text(error(code, message))
    await ws.close(close_code)


async def participant_endpoint(ws: WebSocket, token: str, receive, send) -> None:
    rt: Runtime = ws.app.state.runtime
    origin = ws.headers.get("origin")
    if origin is not None and origin not in rt.settings.participant_origins:
        # A page of another site (a browser always sends Origin; the bot and scripts send none):
        # refused in the handshake (HTTP 403), before the token is even looked up.
        if len(rt.refused_origins) < 100 and origin not in rt.refused_origins:  # said once per origin
            rt.refused_origins.add(origin)
            log.warning("refused a participant WebSocket from a page of %r (allowed origins: %s; add one with "
                        "--allow-origin)", origin[:200], ", ".join(sorted(rt.settings.participant_origins)))
        await ws.close(code=1008)
        return
    participant = await asyncio.to_thread(rt.store.participant_by_token, token)
    if participant is None:
        await refuse(ws, "unknown_participant", "no participant has this token; check the link you were given",
                     CloseCode.UNKNOWN_PARTICIPANT)
        return
    if participant.get("withdrawn_at") is not None:
        await refuse(ws, "withdrawn", "the experimenter has withdrawn this participation, so this link no longer "
                     "runs trials; your data so far are kept. Contact the experimenter if this is a mistake",
                     CloseCode.WITHDRAWN)
        return
    if token in rt.sessions:
        await refuse(ws, "already_connected", "this participant is already connected in another tab or window; "
                     "close it first, then reload", CloseCode.ALREADY_CONNECTED)
        return
    session = ParticipantSession(rt, ws, participant, receive, send)
    rt.sessions[token] = session  # claimed before the first await below: no double claim
    try:
        await ws.accept()
        await session.serve()
    except WebSocketDisconnect:
        pass
    finally:
        if rt.sessions.get(token) is session:
            del rt.sessions[token]


class ParticipantSockets:
    """ASGI middleware: ``/ws/participant/{token}`` goes straight to :func:`participant_endpoint`.

    The session then exchanges its 30 Hz frames with the server's own ``receive``/``send``,
    without the routing and exception-handling wrappers every frame would otherwise pass
    through (about 3 µs a frame). Every other request goes on to the app.
    """

    PREFIX = "/ws/participant/"

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "websocket":
            path, root = scope["path"], scope.get("root_path", "")
            if root and path.startswith(root):
                path = path[len(root):]
            token = path[len(self.PREFIX):] if path.startswith(self.PREFIX) else ""
            if token and "/" not in token:
                await participant_endpoint(WebSocket(scope, receive, send), token, receive, send)
                return
        await self.app(scope, receive, send)

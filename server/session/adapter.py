"""One participant's live connection: the asyncio adapter around :class:`ParticipantProtocol`.

Three concurrent parts per connection, none awaiting another session:

* the receive loop hands each frame to the protocol (which only *stores* the newest input);
* the clock ticks the session at each deadline with its phase group: :meth:`begin_tick`
  (read input), one batched step of the group (arbiter, plant), :meth:`end_tick` (the state
  frame), then :func:`record_ticks` (the tick's stored row, handed to the writer in blocks);
* the send task (:class:`FrameSender`) drains the control frames.

The protocol decides (which step comes next, what is committed in which order); this adapter
carries its actions out (frames, writes, close, timers) and owns time: the worker-thread read
at the start, the writes' futures, retries and waits (:mod:`server.session.commits`).

Storage failures (docs/protocol.md, *When the server cannot save*): a trial's end is
announced only after its commit. When a commit fails the participant gets one error
(``saving_failed``) and the session retries with back-off; after ``save_retry_seconds`` it
gives up, closes with 1011 and leaves the completion queued (durable) for when the store
recovers. While the store is degraded no new trial is created or started: the participant
gets ``storage_unavailable`` once, and the session goes on by itself when the store is ok.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

from records import ticks

from .actions import (After, Close, CompletionShown, CreateTrial, EventRow, FinishTrial, ReadyWhenOk, SaveAnswers,
                      Send, StoreCall, TickBlock, TickFields, Transition)
from .context import SessionContext
from .frames import FrameSender
from .protocol import CLIENT_EVENTS, ParticipantProtocol
from .states import CloseCode
from .commits import Commits, log_failure

log = logging.getLogger("hsc.session")


class ParticipantSession(Commits):
    def __init__(self, ctx: SessionContext, ws, participant: dict, receive, send) -> None:
        self.ctx, self.ws, self.token = ctx, ws, participant["token"]
        self._receive = receive  # the server's own ASGI callables (see endpoint.ParticipantSockets)
        self.frames = FrameSender(send, ctx.settings.send_queue_states)
        self.protocol = ParticipantProtocol(participant, ctx.study(participant["study_id"]), ctx.settings, ctx.health)
        self._writer, self._clock, self._lateness, self._monitor = ctx.writer, ctx.clock, ctx.lateness, ctx.monitor
        self._key = participant["id"]  # the session's key in the monitor
        self._finishing: asyncio.Task | None = None
        self._announcing: asyncio.Task | None = None
        self._ready_waiter: asyncio.Task | None = None
        self._saving: asyncio.Task | None = None  # a questionnaire's answers being stored
        self._timer: asyncio.Task | None = None  # an After action
        self._queued: asyncio.Future | None = None  # the next trial's insert, queued with a completion
        self._gone = asyncio.Event()  # set when the connection closes: every wait ends
        self.ended = asyncio.Event()  # set when everything the connection started has been handed to the writer
        self.withdrawn = False  # ended by a withdrawal or a deletion (end_participation)

    def describe(self) -> dict:
        """Live view for GET /api/sessions."""
        return {**self.protocol.describe(), "dropped_states": self.frames.outbox.dropped_states}

    # -- the protocol's actions ------------------------------------------------------------------
    def _act(self) -> None:
        """Carry out the protocol's actions, in order."""
        actions, self.protocol.actions = self.protocol.actions, []
        for a in actions:
            kind = type(a)
            if kind is Send:
                self.frames.put(a.text)
            elif kind is TickBlock:
                self._writer.ticks(*a)
            elif kind is EventRow:
                self._writer.event((a.participant_id, a.trial_id, time.time(), a.kind, a.data))
            elif kind is Transition:
                self._write(a).add_done_callback(log_failure)
            elif kind is Close:
                if a.code is CloseCode.NORMAL:  # done: a reconnect must not see this session
                    self.ctx.live.release(self.token, self)
                self.frames.close(a.code)
            elif kind is FinishTrial:
                self._finishing = self._task(self._finish())
            elif kind is CreateTrial:
                self._announcing = self._task(self._create_then_announce(a))
            elif kind is SaveAnswers:
                save = lambda durable=False, rows=a.rows: self._writer.call(  # noqa: E731
                    self.ctx.store.save_answers, rows, durable=durable)
                self._saving = self._task(self._save_then_next(save, "your answers"))
            elif kind is CompletionShown:
                self._writer.call(self.ctx.store.mark_completion_shown, a.participant_id,
                                  durable=True).add_done_callback(log_failure)
            elif kind is StoreCall:  # then_next: committed (retried), then the next step
                call = lambda durable=False, a=a: self._writer.call(  # noqa: E731
                    getattr(self.ctx.store, a.method), *a.args, durable=durable)
                if a.then_next:
                    self._saving = self._task(self._save_then_next(call, "your check"))
                else:  # kept and retried if its batch fails
                    call(durable=True).add_done_callback(log_failure)
            elif kind is ReadyWhenOk:
                if self._ready_waiter is None:
                    self._ready_waiter = self._task(self._ready_when_ok())
            elif kind is After:
                self._timer = self._task(self._after(a))
            else:
                raise TypeError(f"unknown session action {a!r}")

    def _task(self, coro) -> asyncio.Task:
        """A task of this session's; if it raises (a bug), the error is logged with its traceback
        and the session ends as after a failed step (1011; a reconnect resumes), never silently."""
        task = asyncio.get_running_loop().create_task(coro)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task) -> None:
        if task.cancelled() or task.exception() is None:
            return
        log.error("participant %s: a session task failed", self.protocol.pid, exc_info=task.exception())
        self.tick_failed()

    def _write(self, t: Transition, durable: bool | None = None) -> asyncio.Future:
        return self._writer.call(self.ctx.store.transition_trial, t.trial_id, t.status, reason=t.reason,
                                 metrics=t.metrics, durable=t.durable if durable is None else durable)

    def _insert(self, args: tuple) -> asyncio.Future:
        """Queue the insert of a new trial attempt (through the writer: no second thread
        contending for the database)."""
        return self._writer.call(self.ctx.store.create_trial, *args)

    # -- connection lifecycle ------------------------------------------------------------------
    async def serve(self) -> None:
        """Run the protocol until the client leaves or the protocol is done."""
        ws, p = self.ws, self.protocol
        p.connected(ws.client.host if ws.client else None, ws.headers.get("user-agent"))
        self._act()
        trials, used, answered, screenings = await asyncio.to_thread(self._stored)
        p.loaded(trials, used, answered, screenings)
        self._act()
        sender = asyncio.create_task(self.frames.run())
        self._clock.add(self)
        try:
            # A trial to create is created while frames are received: a wait for a degraded store
            # ends on a disconnect.
            p.advance(trials=trials)
            self._act()
            await self._receive_loop()
        finally:
            await self._close(sender)

    def _stored(self) -> tuple[list[dict], int, set, list[dict]]:
        """(worker thread) This participant's trials, the bytes of events its messages stored,
        the questionnaires answered, the device checks."""
        store, pid = self.ctx.store, self.protocol.pid
        return (store.list_trials(participant_id=pid), store.event_bytes(pid, CLIENT_EVENTS), store.answered(pid),
                store.screenings(pid))

    async def _close(self, sender: asyncio.Task) -> None:
        self._gone.set()
        self._clock.discard(self)
        for task in (self._announcing, self._ready_waiter, self._timer):
            if task is not None and not task.done():
                task.cancel()
        if self._monitor is not None:
            self._monitor.end(self._key)
        interrupted = self.protocol.closed()
        self._act()  # the running trial's last ticks, before its interruption
        if interrupted is not None:
            # Durable: written when the store takes writes again, if it does not now.
            fut = self._write(interrupted)
            fut.add_done_callback(log_failure)
            if self.ctx.health.ok:
                await asyncio.wait({fut}, timeout=5.0)
        for task in (self._announcing, self._ready_waiter, self._timer, self._finishing, self._saving):
            if task is not None:
                await asyncio.gather(task, return_exceptions=True)
        self.protocol.disconnected(self.frames.outbox.dropped_states)
        self._act()
        sender.cancel()
        await asyncio.gather(sender, return_exceptions=True)
        self.ctx.live.release(self.token, self)
        self.ended.set()

    async def end_participation(self, timeout: float = 10.0, moved: bool = False) -> None:
        """Withdrawn or deleted while connected: tell the page (close 4403) and wait for the end
        (``moved``: the lease is another connection's, close 1012 and the page reconnects)."""
        self.withdrawn = not moved  # the endpoint then waits for its writes before freeing the lease
        self.protocol.withdrawn(moved)
        self._act()
        try:
            await asyncio.wait_for(self.ended.wait(), timeout)
        except TimeoutError:
            await self.shutdown()
            await asyncio.wait_for(self.ended.wait(), timeout)

    async def shutdown(self) -> None:
        """Server stopping: close the socket (the serve() finally block records the rest)."""
        try:
            await self.ws.close(CloseCode.GOING_AWAY)
        except Exception:
            pass

    # -- timers (the commits the protocol waits for: server.session.commits) ------------------------
    async def _after(self, a: After) -> None:
        try:  # sleep, unless the connection goes
            await asyncio.wait_for(self._gone.wait(), a.seconds)
        except TimeoutError:
            getattr(self.protocol, a.event)()
            self._act()

    async def _ready_when_ok(self) -> None:
        try:
            ok = await self._until_ok()
        finally:
            self._ready_waiter = None
        if ok:
            self.protocol.store_ok()
            self._act()

    # -- ticks (the clock: server.clock.Tickable) --------------------------------------------------
    def begin_tick(self, deadline: float):
        """The input half of a tick: ``(TrialRun, u_h)`` to step now, or None (no trial running).

        The shared clock steps the runs of a whole phase group together
        (:func:`core.batch.step_many`) and then calls :meth:`end_tick` with each row.
        """
        p = self.protocol
        b = p.begin_tick(deadline, time.monotonic())
        if p.actions:
            self._act()
        return b

    def end_tick(self, row, deadline: float) -> TickFields:
        """The output half: stream the tick; what its stored row adds goes to the clock's record
        hook (:func:`record_ticks`)."""
        late = time.monotonic() - deadline  # when the state is out, after the (batched) step
        self._lateness.add(late)
        p = self.protocol
        frame, kept = p.end_tick(row, late)
        if (mon := self._monitor) is not None:  # O(1): stores the newest sample only
            mon.publish(self._key, p.monitor_label, row.x_next, row.theta, row.k)
        self.frames.state(frame)
        return kept

    def store_tick(self, k: int, record: bytes) -> None:
        p = self.protocol
        p.store_tick(k, record)
        if p.actions:
            self._act()

    def tick_failed(self) -> None:
        """This session's step raised (a bug): stop ticking it and close with 1011.

        The receive loop then sees the close, and the running trial is stored as interrupted
        with every tick so far; reconnecting resumes the protocol as after any disconnect.
        """
        self._clock.discard(self)
        self.protocol.failed()
        self._act()

    # -- receiving -----------------------------------------------------------------------------
    async def _receive_loop(self) -> None:
        """Until the client leaves: each text frame to :meth:`_on_text`.

        Under the platform's uvicorn config the frames are tapped as they are parsed
        (:meth:`~server.session.socket_protocol.SessionSocketProtocol.tap_text`) once nothing
        waits in the ASGI queue; ``receive`` then only brings what uvicorn keeps for itself
        (binary frames, the disconnect).
        """
        receive, sock, tapped = self._receive, self.frames.socket, False
        while True:
            if sock is not None and not tapped:
                tapped = sock.tap_text(self._on_text_tapped)
            msg = await receive()
            if msg["type"] == "websocket.disconnect":
                return
            text = msg.get("text")
            if text is None:
                self.protocol.binary_frame(time.monotonic())
                self._act()
                continue
            self._on_text(text)

    def _on_text_tapped(self, text: str) -> None:
        try:
            self._on_text(text)
        except Exception:  # inside the protocol's data_received: log, never raise
            log.exception("participant %s: a message could not be handled", self.protocol.pid)

    def _on_text(self, text: str) -> None:
        self._clock.poll()  # due ticks first (see SharedClock.poll)
        p = self.protocol
        p.client_text(text, time.monotonic())
        if p.actions:
            self._act()


#: The fields of a session whose end_tick raised (its row is not stored; the batch is encoded whole).
MISSING = TickFields(math.nan, math.nan, 0, math.nan, math.nan, 0)


def record_ticks(sessions: list[ParticipantSession], batch, rows, kept: list[TickFields | None]) -> None:
    """Each session's stored row of a batched tick: the group encoded at once (:mod:`records.ticks`)
    with what each session's ``end_tick`` returned (``kept``; None: it raised, nothing is stored),
    a slice each (the clock's ``record`` hook)."""
    fields = [k if k is not None else MISSING for k in kept]
    stored = ticks.encode_batch(batch, *map(list, zip(*fields))).tobytes()
    width = ticks.BYTES
    for i, (s, row) in enumerate(zip(sessions, rows)):
        if kept[i] is None:
            continue
        try:
            s.store_tick(row.k, stored[i * width:(i + 1) * width])
        except Exception:
            log.exception("session tick could not be stored")


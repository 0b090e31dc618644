"""The tick's half of the participant protocol, sans I/O: input in, state frame and stored row out.

Mixed into :class:`server.session.protocol.ParticipantProtocol`. The clock calls, per tick,
:meth:`TickSteps.begin_tick` (the input to apply), steps the phase group's runs at once, then
:meth:`TickSteps.end_tick` (the ``state`` frame and the tick's :class:`TickFields`) and, through
the record hook, :meth:`TickSteps.store_tick` (the stored row, handed to the writer in blocks;
after the last one, :class:`FinishTrial`).

Stale rule: a tick uses the newest input if it arrived within ``stale_after`` seconds (counted
from the later of its arrival and the trial start) and the tab is not hidden; otherwise it holds
``u_h = [0, 0]`` and the tick is stored with ``stale = 1``.
"""

from __future__ import annotations

from records.status import TrialStatus

from .. import keyboard
from . import messages
from .actions import FinishTrial, TickBlock, TickFields, Transition
from .latency import ZERO
from .states import SessionState

_fields = tuple.__new__  # TickFields(...) builds through keywords: ~0.7 µs, this ~0.14 µs, 30 times a second a session


class TickSteps:
    """The ticks of a running trial (mixed in: the protocol's ``state``, ``_to``, ``actions``,
    ``run``, ``input``, ``hidden``, ``trial_row``, ``pid`` and the tick settings)."""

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
        self._t, self._stale = now - self.t_start, 0 if fresh else 1  # t: when the input was sampled
        self._age, self._rtt = inp.tick_figures(now, fresh)
        self._deadline = deadline
        u, self._levelled = keyboard.tick_input(self._levelling, inp.u if fresh else ZERO,
                                                fresh and inp.level, self.run.x)
        return self.run, u

    def end_tick(self, row, late: float) -> tuple[bytes, TickFields]:
        """The output half, ``late`` s after the deadline: the ``state`` frame (UTF-8 JSON) and
        what the tick's stored row carries besides the step (:class:`TickFields`).

        After the trial's last tick the session is finishing (its row, stored next, ends it).
        """
        self.theta = row.theta
        stale = self._stale
        self.stale_ticks += stale
        ack = self.input.ack(self._fresh, self._deadline + late)
        last = self.run.done
        frame = messages.state(row.k, self._t, row, stale == 1, ack, last)
        if last:
            self._to(SessionState.FINISHING)
            self.latency_for = self.trial_row["id"]  # the page's summary comes after this last state
        return frame, _fields(TickFields, (self._t, late, stale, self._rtt, self._age, self._levelled))

    def store_tick(self, k: int, record: bytes) -> None:
        """Keep the tick's stored row (:mod:`records.ticks`); a block goes to the writer every
        ``tick_block`` ticks and at the trial's end, then :class:`FinishTrial` (the completion
        always after the trial's last block)."""
        if not self._ticks:
            self._ticks_k0 = k
        self._ticks.append(record)
        if len(self._ticks) >= self._block or self.state is not SessionState.RUNNING:
            self._flush_ticks()
        if self.state is SessionState.FINISHING:  # the trial's last tick
            self.actions.append(FinishTrial())

    def _flush_ticks(self) -> None:
        if self._ticks:
            self.actions.append(TickBlock(self.trial_row["id"], self.pid, self._ticks_k0, len(self._ticks),
                                          b"".join(self._ticks)))
            self._ticks = []

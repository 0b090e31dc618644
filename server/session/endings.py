"""How a participant's connection ends other than ``done``, sans I/O (docs/protocol.md).

Mixed into :class:`server.session.protocol.ParticipantProtocol`: a commit given up
(:meth:`Endings.not_saved`), a withdrawal or a lost lease (:meth:`Endings.withdrawn`), a step
that raised (:meth:`Endings.failed`), and the connection gone (:meth:`Endings.closed`, then
:meth:`Endings.disconnected`, the connection's last event). Each says why in an ``error`` frame
and closes with its code; a trial cut short keeps every tick so far and is marked interrupted.
"""

from __future__ import annotations

from records.status import TrialStatus

from .actions import Close, Send, Transition
from .messages import error
from .states import CloseCode, SessionState


class Endings:
    """Mixed in: the protocol's ``state``, ``_to``, ``actions``, ``_event``, ``_flush_ticks``,
    ``planned``, ``trial_row``, ``settings``, ``health`` and its flood and quota counters."""

    def saving_failed_message(self) -> str:
        return (f"trial {self.planned.index + 1} is over but could not be saved yet "
                f"({self.health.write_error or 'the store failed'}); please wait: the server keeps trying, "
                "and the trial counts as soon as it is saved")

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

"""The two state machines of the server: a stored trial and a live participant session.

Every transition is checked against an explicit table; an illegal one raises
:class:`IllegalTransition` (a bug, never user input).
"""

from __future__ import annotations

import enum


class IllegalTransition(RuntimeError):
    pass


class TrialStatus(str, enum.Enum):
    """Stored run state of one trial attempt."""

    CREATED = "created"  # announced to the participant, not started
    RUNNING = "running"  # ticking (or counting down)
    INTERRUPTED = "interrupted"  # connection lost or server stopped mid-trial; ticks kept
    COMPLETED = "completed"  # T steps or touchdown, metrics stored
    ABORTED = "aborted"  # given up on by the server or the experimenter


TRIAL_TRANSITIONS: dict[TrialStatus, frozenset[TrialStatus]] = {
    TrialStatus.CREATED: frozenset({TrialStatus.RUNNING, TrialStatus.INTERRUPTED, TrialStatus.ABORTED}),
    TrialStatus.RUNNING: frozenset({TrialStatus.COMPLETED, TrialStatus.INTERRUPTED, TrialStatus.ABORTED}),
    TrialStatus.INTERRUPTED: frozenset({TrialStatus.ABORTED}),
    TrialStatus.COMPLETED: frozenset(),
    TrialStatus.ABORTED: frozenset(),
}


def sources_of(target: TrialStatus) -> tuple[str, ...]:
    """Statuses from which ``target`` may be reached (for a guarded SQL UPDATE)."""
    return tuple(s.value for s, ok in TRIAL_TRANSITIONS.items() if target in ok)


class SessionState(enum.Enum):
    """Where a live participant connection is in the protocol."""

    CONNECTED = "connected"  # accepted, hello not yet sent
    AWAITING_READY = "awaiting_ready"  # trial announced, waiting for {"type": "ready"}
    COUNTDOWN = "countdown"  # ready received, counting down on the clock
    RUNNING = "running"  # ticking at 30 Hz
    FINISHING = "finishing"  # trial over: flushing ticks, storing metrics, announcing the next
    DONE = "done"  # protocol complete
    CLOSED = "closed"  # connection gone (terminal)


SESSION_TRANSITIONS: dict[SessionState, frozenset[SessionState]] = {
    SessionState.CONNECTED: frozenset({SessionState.AWAITING_READY, SessionState.DONE, SessionState.CLOSED}),
    SessionState.AWAITING_READY: frozenset({SessionState.COUNTDOWN, SessionState.CLOSED}),
    SessionState.COUNTDOWN: frozenset({SessionState.RUNNING, SessionState.CLOSED}),
    SessionState.RUNNING: frozenset({SessionState.FINISHING, SessionState.CLOSED}),
    SessionState.FINISHING: frozenset({SessionState.AWAITING_READY, SessionState.DONE, SessionState.CLOSED}),
    SessionState.DONE: frozenset({SessionState.CLOSED}),
    SessionState.CLOSED: frozenset(),
}


def check_session_transition(old: SessionState, new: SessionState) -> None:
    if new not in SESSION_TRANSITIONS[old]:
        raise IllegalTransition(f"session cannot go from {old.value} to {new.value}")


class CloseCode(enum.IntEnum):
    """WebSocket close codes the server uses (docs/protocol.md)."""

    NORMAL = 1000  # protocol complete
    GOING_AWAY = 1001  # server shutting down
    TOO_BIG = 1009  # frame larger than the limit (sent by the WebSocket layer)
    INTERNAL_ERROR = 1011  # the server failed to step the session (a bug; the data are kept)
    WITHDRAWN = 4403  # the experimenter withdrew the participant: no more trials with this link
    UNKNOWN_PARTICIPANT = 4404
    ALREADY_CONNECTED = 4409

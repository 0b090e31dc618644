"""The live participant session's state machine and the WebSocket close codes it uses.

Every transition is checked against an explicit table; an illegal one raises
:class:`records.status.IllegalTransition` (a bug, never user input).
"""

from __future__ import annotations

import enum

from records.status import IllegalTransition


class SessionState(enum.Enum):
    """Where a live participant connection is in the protocol."""

    CONNECTED = "connected"  # accepted, hello not yet sent
    AWAITING_READY = "awaiting_ready"  # trial announced, waiting for {"type": "ready"}
    AWAITING_ANSWERS = "awaiting_answers"  # questionnaire sent, waiting for {"type": "answers"}
    AWAITING_CHECK = "awaiting_check"  # device check sent, waiting for {"type": "device_check"}
    COUNTDOWN = "countdown"  # ready received, counting down on the clock
    RUNNING = "running"  # ticking at 30 Hz
    FINISHING = "finishing"  # trial over (or answers in): storing them, then the next step
    DONE = "done"  # protocol complete
    CLOSED = "closed"  # connection gone (terminal)


SESSION_TRANSITIONS: dict[SessionState, frozenset[SessionState]] = {
    SessionState.CONNECTED: frozenset({SessionState.AWAITING_READY, SessionState.AWAITING_ANSWERS, SessionState.DONE,
                                       SessionState.AWAITING_CHECK, SessionState.CLOSED}),
    SessionState.AWAITING_CHECK: frozenset({SessionState.FINISHING, SessionState.CLOSED}),
    SessionState.AWAITING_ANSWERS: frozenset({SessionState.FINISHING, SessionState.CLOSED}),
    SessionState.AWAITING_READY: frozenset({SessionState.COUNTDOWN, SessionState.CLOSED}),
    SessionState.COUNTDOWN: frozenset({SessionState.RUNNING, SessionState.CLOSED}),
    SessionState.RUNNING: frozenset({SessionState.FINISHING, SessionState.CLOSED}),
    SessionState.FINISHING: frozenset({SessionState.AWAITING_READY, SessionState.AWAITING_ANSWERS, SessionState.DONE,
                                       SessionState.CLOSED}),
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
    RESUME = 1012  # the session's lease went to another connection (after a store reconnect): reconnect
    TRY_LATER = 1013  # the store cannot be reached to open a session now: reconnect after a while
    WITHDRAWN = 4403  # the experimenter withdrew the participant: no more trials with this link
    UNKNOWN_PARTICIPANT = 4404
    ALREADY_CONNECTED = 4409

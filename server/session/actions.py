"""What the participant protocol asks its adapter to do (:mod:`server.session.protocol`).

The protocol appends these to ``ParticipantProtocol.actions``; the asyncio adapter
(:mod:`server.session.adapter`) carries them out in order: frames to send, a close, rows for
the store's writer, a wait for the store, a trial's insert or end to commit, a timer. Every
decision (which step comes next, what is committed in which order) is the protocol's; an
action says what to do and which protocol event to call when it is done.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from records.status import TrialStatus

from .states import CloseCode

if TYPE_CHECKING:
    from studies import plan, steps


class Send(NamedTuple):
    text: str


class Close(NamedTuple):
    code: CloseCode


class EventRow(NamedTuple):
    participant_id: int
    trial_id: int | None
    kind: str
    data: str | None  # JSON text


class TickBlock(NamedTuple):
    trial_id: int
    participant_id: int
    k0: int
    n: int
    data: bytes


class Transition(NamedTuple):
    trial_id: int
    status: TrialStatus
    reason: str | None = None
    metrics: dict | None = None
    durable: bool = False  # kept and retried until written, whatever the store's health


class ReadyWhenOk(NamedTuple):
    pass


class SaveAnswers(NamedTuple):
    """A questionnaire's answers to store (``records.online.ANSWER_COLUMNS`` rows without the time,
    which the store adds); the next step follows."""

    rows: list


class CompletionShown(NamedTuple):
    """The end screen (with the completion code or redirect) went out: store when."""

    participant_id: int


class TrialEnd(NamedTuple):
    """A trial just over (:meth:`~server.session.protocol.ParticipantProtocol.trial_over`): its
    completion to commit, and the step that comes next (or None).

    The commit order: ``complete`` first, then (``create`` not None) the next trial's insert
    ``Store.create_trial(*create)`` in the same writer transaction, one round trip between
    trials. Once ``complete`` is committed: ``saved(end)``; given up: ``not_saved()``.
    """

    complete: Transition
    next: "plan.PlannedTrial | steps.Ask | None"
    create: tuple | None = None


class FinishTrial(NamedTuple):
    """The trial's last state is out: off the tick, call ``trial_over()`` and commit its :class:`TrialEnd`."""


class CreateTrial(NamedTuple):
    """Trial ``step`` needs a stored attempt: ``Store.create_trial(*args)`` (retried while the store
    is degraded, the participant told), then ``announce(step, row)``. ``queued``: the insert went
    with the last trial's completion (:attr:`TrialEnd.create`): its result is used if it committed."""

    step: "plan.PlannedTrial"
    args: tuple
    queued: bool = False


class After(NamedTuple):
    """Call the protocol's ``event()`` after ``seconds``, unless the connection is gone first."""

    seconds: float
    event: str


class TickFields(NamedTuple):
    """What the protocol adds to a tick's stored row (:func:`records.ticks.encode_batch`'s session
    fields, in its order): returned by ``end_tick`` for the clock's ``record`` hook."""

    t: float  # s since the trial start, when the input was sampled
    lateness: float  # s after the deadline, when the state went out
    stale: int
    rtt_ms: float
    input_age_ms: float
    levelled: int


class StoreCall(NamedTuple):
    """A store method to run in the writer's order: ``Store.<method>(*args)``; ``then_next``: once
    it is committed (retried like a trial's end) the next step follows."""

    method: str
    args: tuple
    then_next: bool = False

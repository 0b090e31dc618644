"""What the participant protocol asks its adapter to do (:mod:`server.session.protocol`).

The protocol appends these to ``ParticipantProtocol.actions``; the asyncio adapter
(:mod:`server.session.adapter`) carries them out in order: frames to send, a close, rows for
the store's writer, a wait for the store.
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
    """A trial just over: its completion to commit, and the trial that comes next (or None)."""

    complete: Transition
    next: "plan.PlannedTrial | steps.Ask | None"


class StoreCall(NamedTuple):
    """A store method to run in the writer's order: ``Store.<method>(*args)``; ``then_next``: once
    it is committed (retried like a trial's end) the next step follows."""

    method: str
    args: tuple
    then_next: bool = False

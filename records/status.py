"""The stored state machine of a trial attempt: its statuses and their transition table.

Every transition is checked against the table (the store's guarded UPDATE uses
:func:`sources_of`); an illegal one raises :class:`IllegalTransition` (a bug, never user input).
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


class Role(enum.StrEnum):
    """A participant's role, stored as its value (``participants.role``)."""

    NOVICE = "novice"  # the study's subject: balanced, analysed
    EXPERT = "expert"  # demonstrations for the expert model: no hybrid arbitration, no pages
    PILOT = "pilot"  # the experimenter previewing the flow: kept out of counters and analysis


class ParticipantStatus(enum.StrEnum):
    """A participant's status, derived from the stored rows by ``studies.lifecycle.status``
    (docs/studies.md, *Participant lifecycle*); its value is what the API and exports show."""

    ENROLLED = "enrolled"
    CONSENTED = "consented"
    IN_PROGRESS = "in progress"
    COMPLETED = "completed"
    WITHDRAWN = "withdrawn"
    ABANDONED = "abandoned"
    DECLINED = "declined"
    #: failed the protocol's device and connection check (``participants.screened_out_at``; out of
    #: the balancing, runs no trial).
    SCREENED_OUT = "screened_out"


"""A participant's status (docs/studies.md, *Participant lifecycle*), from the stored rows.

``withdrawn`` (the experimenter withdrew them), ``completed`` (the end screen went out - to a
novice, a pilot previewing the flow or an expert - or every planned trial is completed and no
questionnaire is asked of the role), ``in progress``
(connected or a trial exists), ``abandoned`` (enrolled longer than the protocol's
``abandon_after`` and never started: the balancing rule of :mod:`studies.ordering`),
``consented`` (agreed at the public link, not started yet), ``enrolled`` otherwise.
``declined``: a participant enrolled by hand who declined the consent page (also withdrawn: out of
the balancing). ``screened_out``: failed the protocol's device and connection check
(:mod:`studies.requirements`; out of the balancing, no trial ran). A visitor of the public link who declines is not a participant: the decline
stores one row of its own (``records.online``), counted per study.
"""

from __future__ import annotations

import time

from records.status import ParticipantStatus, Role, TrialStatus
from records.store import Store
from records.trials import CONNECT_EVENT

from .ordering import FLOW_ROLES
from .protocol import Protocol, coerce

STATUSES = tuple(ParticipantStatus)


def planned_trials(protocol: Protocol, role: str) -> int:
    if role == Role.EXPERT:
        return protocol.expert_trials
    return protocol.practice_trials + len(protocol.conditions) * protocol.trials_per_condition


def status(p: dict, protocol: Protocol, completed: int, started: bool, now: float) -> ParticipantStatus:
    if p.get("declined_at") is not None:
        return ParticipantStatus.DECLINED
    if p.get("screened_out_at") is not None:
        return ParticipantStatus.SCREENED_OUT
    if p.get("withdrawn_at") is not None:
        return ParticipantStatus.WITHDRAWN
    pages = protocol.pages
    asked = pages.questionnaires and p["role"] in FLOW_ROLES
    if p.get("completion_shown_at") is not None or (completed >= planned_trials(protocol, p["role"]) and not asked):
        return ParticipantStatus.COMPLETED
    if started:
        return ParticipantStatus.IN_PROGRESS
    if p["created_at"] < now - protocol.abandon_after:
        return ParticipantStatus.ABANDONED
    return ParticipantStatus.CONSENTED if p.get("consented_at") is not None else ParticipantStatus.ENROLLED


def participants(store: Store, study_id: int, now: float | None = None) -> list[dict]:
    """The study's participants, each with ``status``, ``completed_trials`` and ``planned_trials``."""
    protocol = coerce(store.get_study(study_id)["protocol"])
    progress = store.participant_progress(study_id, TrialStatus.COMPLETED.value, CONNECT_EVENT)
    now = time.time() if now is None else now
    out = []
    for p in store.list_participants(study_id):
        done, started = progress.get(p["id"], (0, False))
        out.append({**p, "status": status(p, protocol, done, started, now), "completed_trials": done,
                    "planned_trials": planned_trials(protocol, p["role"])})
    return out


def needs_consent(p: dict, protocol: Protocol) -> bool:
    """Whether the participant must answer the protocol's consent page before anything runs:
    a novice or pilot who has not (the public link asks before enrolling; a link made by hand asks first)."""
    return (protocol.pages.consent is not None and p["role"] in FLOW_ROLES and p.get("consented_at") is None
            and p.get("declined_at") is None)

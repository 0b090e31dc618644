"""The store's rows as types: what ``Store.get_study``, ``get_participant`` and ``get_trial``
return (and the lists of them), one key per column of ``records.schema.SCHEMA``, JSON columns
decoded. They are plain dicts at run time (``typing.TypedDict``); the types say which keys a row
has and what each holds, for readers and type checkers.
"""

from __future__ import annotations

from typing import Any, TypedDict


class StudyRow(TypedDict):
    id: int
    name: str
    protocol: dict[str, Any]  # the stored protocol (studies.protocol.Protocol.to_dict)
    expert: dict[str, Any] | None  # core.expert.ExpertModel.to_dict, None: the shipped fit
    seed: int
    is_default: int  # 0 or 1
    created_at: float  # Unix time, s
    slug: str | None  # the public link's path, None: no link
    link_open: int  # 0 or 1


class ParticipantRow(TypedDict):
    id: int
    study_id: int
    token: str
    role: str  # records.status.Role
    enrollment_index: int  # per study and role, from 0
    condition_order: list[str]  # condition names in the order of the participant's blocks
    seed: int
    created_at: float
    withdrawn_at: float | None
    withdrawn_reason: str | None
    external_id: str | None  # the panel's participant id
    panel: dict[str, Any] | None  # the panel's URL parameters
    consented_at: float | None
    consent_digest: str | None
    declined_at: float | None
    completion_shown_at: float | None
    screened_out_at: float | None  # failed the device and connection check (studies.requirements)
    screened_out_reason: str | None


class TrialRow(TypedDict):
    id: int
    participant_id: int
    study_id: int
    idx: int  # position in the participant's plan, from 0 (studies.plan.PlannedTrial.index)
    attempt: int  # 1, 2, ... for the same idx
    block: int
    condition: str
    status: str  # records.status.TrialStatus
    x0: list[float]  # initial state, 6 values
    seed: int
    T: int  # trial_steps: the trial's length in ticks
    dt: float  # s
    created_at: float
    started_at: float | None
    ended_at: float | None
    end_reason: str | None
    metrics: dict[str, Any] | None  # core.trial.trial_metrics, once completed
    latency: dict[str, Any] | None  # the page's latency summary (docs/protocol.md)
    dropped_ticks: int

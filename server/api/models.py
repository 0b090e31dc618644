"""What the REST routes send, as typed models for ``/openapi.json`` (``server.http.openapi.returns``).

The routes build plain dicts (``participants._participant_out`` and the like); these models
document them and are checked against real responses by schemathesis
(``tests/server/api/test_schemathesis.py``). Each allows keys it does not list, so a field a
route adds later is sent as before until it is listed here.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class _Out(BaseModel):
    model_config = ConfigDict(extra="allow")


class StoreState(_Out):
    state: str = Field(description="ok or degraded")
    reasons: list[str]
    free_mb: float | None = Field(description="free space of the data folder; null on a shared store")
    min_free_mb: float


class Health(_Out):
    status: str = Field(description="ok or degraded (the store's state)")
    protocol: int = Field(description="the participant WebSocket's protocol version")
    sessions: int = Field(description="live sessions on this worker")
    store: StoreState


class Link(_Out):
    study_id: int
    slug: str | None = Field(description="null until the link is opened the first time")
    open: bool
    url: str | None


class Study(_Out):
    id: int
    name: str
    protocol: dict[str, Any]
    seed: int
    is_default: int | bool
    created_at: float


class StudyListed(Study):
    link: Link
    declines: int = Field(description="visitors of the public link who declined consent")


class Participant(_Out):
    id: int
    study_id: int
    token: str = Field(description="the participant's link token (/p/{token})")
    role: str = Field(description="novice, expert or pilot")
    enrollment_index: int
    order: list[str] = Field(description="the condition order assigned at enrollment")
    seed: int
    url: str
    created_at: float
    withdrawn_at: float | None
    status: str = Field(description="enrolled, consented, in progress, completed, withdrawn, abandoned or declined")
    external_id: str | None
    panel: dict[str, Any] | None
    consented_at: float | None
    completion_shown_at: float | None
    completed_trials: int | None
    planned_trials: int | None


class Trial(_Out):
    id: int
    participant_id: int
    study_id: int
    condition: str
    index: int
    attempt: int
    block: int
    status: str = Field(description="created, running, completed, interrupted or aborted")
    j_ratio: float | None
    theta_avg: float | None
    landed: bool | None
    crashed: bool | None
    steps: int | None
    seed: int
    x0: list[float]
    T: int
    end_reason: str | None
    created_at: float
    started_at: float | None
    ended_at: float | None
    metrics: dict[str, Any] | None


class Event(_Out):
    id: int
    participant_id: int
    trial_id: int | None
    t_wall: float
    kind: str = Field(description="connect, meta, visibility, error, ...")
    data: Any = Field(description="as the session stored it")


class Withdrawn(_Out):
    id: int
    withdrawn_at: float
    withdrawn_reason: str | None


class Audit(_Out):
    id: int
    t_wall: float
    action: str = Field(description="delete_participant or delete_study")
    study_id: int | None
    participant_id: int | None
    detail: dict[str, Any] = Field(description="the rows erased, by table, and the reason given")


class Expert(_Out):
    current: dict[str, Any] | None
    versions: list[dict[str, Any]]


class Enrolled(_Out):
    url: str = Field(description="the participant's page, /p/{token}")
    resumed: bool = Field(description="true: this browser or panel ID was enrolled already")


class StudyInfo(_Out):
    name: str
    description: str | None
    open: bool | None = Field(default=None, description="the public link's: whether it takes new visitors")
    panel: list[str] = Field(description="the panel's URL parameters the page forwards")
    consent: dict[str, Any] | None

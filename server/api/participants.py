"""The participants (Bearer token): enroll, list, withdraw, delete; a participant's events.

Enrolling assigns the condition order (:mod:`studies.enrollment`); withdrawing keeps the data
and closes a live session; deleting erases every row of the participant and leaves an audit
row. Registered on the ``/api`` router by :func:`server.api.experimenter.build_router`.
"""

from __future__ import annotations

import orjson

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from records.status import ParticipantStatus, Role
from studies import lifecycle

from ..http.openapi import returns
from ..runtime import Runtime
from . import models
from .common import runtime


class ParticipantIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    role: str = Field(default=Role.NOVICE.value, description="novice, expert or pilot (pilot: kept out of counters)")


class WithdrawIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str | None = Field(default=None, max_length=500)


class DeleteIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str | None = Field(default=None, max_length=500, description="kept in the audit row")


def _participant_out(rt: Runtime, p: dict, request: Request) -> dict:
    base = str(request.base_url).rstrip("/")
    return {"id": p["id"], "study_id": p["study_id"], "token": p["token"], "role": p["role"],
            "enrollment_index": p["enrollment_index"], "order": p["condition_order"], "seed": p["seed"],
            "url": rt.participant_url(p["token"], rt.settings.public_url or base), "created_at": p["created_at"],
            "withdrawn_at": p.get("withdrawn_at"), "status": p.get("status", ParticipantStatus.ENROLLED),
            "external_id": p.get("external_id"), "panel": p.get("panel"), "consented_at": p.get("consented_at"),
            "completion_shown_at": p.get("completion_shown_at"), "completed_trials": p.get("completed_trials"),
            "planned_trials": p.get("planned_trials"),
            "screened_out_at": p.get("screened_out_at"), "screened_out_reason": p.get("screened_out_reason")}


def events_json(rows) -> bytes:
    """Stored events as a JSON array, each ``data`` copied as stored (no parse): what the REST
    route sends, whatever a client once managed to store."""
    parts = []
    for eid, pid, tid, t, kind, data in rows:
        head = orjson.dumps({"id": eid, "participant_id": pid, "trial_id": tid, "t_wall": t, "kind": kind})
        parts.append(head[:-1] + b',"data":' + (data.encode() if data is not None else b"null") + b"}")
    return b"[" + b",".join(parts) + b"]"


def add_participant_routes(r: APIRouter, admin: list) -> None:
    @r.post("/studies/{study_id}/participants", dependencies=admin, status_code=201,
            **returns(models.Participant, 404, 422, status=201))
    def enroll(study_id: int, request: Request, body: ParticipantIn | None = None) -> dict:
        rt = runtime(request)
        try:
            p = rt.enroll(study_id, (body or ParticipantIn()).role)
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        return _participant_out(rt, p, request)

    @r.get("/studies/{study_id}/participants", dependencies=admin, **returns(list[models.Participant], 404))
    def participants(study_id: int, request: Request) -> list[dict]:
        rt = runtime(request)
        return [_participant_out(rt, p, request) for p in lifecycle.participants(rt.store, study_id)]

    @r.post("/participants/{participant_id}/withdraw", dependencies=admin,
            summary="Mark a participant withdrawn: data kept, out of the balancing counts, the link runs no more",
            **returns(models.Withdrawn, 404))
    async def withdraw(participant_id: int, request: Request, body: WithdrawIn | None = None) -> dict:
        p = await runtime(request).withdraw(participant_id, (body or WithdrawIn()).reason)
        return {"id": p["id"], "withdrawn_at": p["withdrawn_at"], "withdrawn_reason": p["withdrawn_reason"]}

    @r.delete("/participants/{participant_id}", dependencies=admin,
              summary="Erase a participant: ticks, trials, answers, events; leaves an audit row (no personal data)",
              **returns(models.Audit, 404))
    async def delete_participant(participant_id: int, request: Request, body: DeleteIn | None = None) -> dict:
        return await runtime(request).delete_participant(participant_id, (body or DeleteIn()).reason)

    @r.get("/participants/{participant_id}/events", dependencies=admin,
           summary="A participant's session events: connects, gamepad/browser meta, visibility, errors",
           **returns(list[models.Event], 404))
    def events(participant_id: int, request: Request) -> Response:
        store = runtime(request).store
        store.get_participant(participant_id)
        return Response(events_json(store.event_rows(participant_id)), media_type="application/json")

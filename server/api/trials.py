"""The trials (Bearer token): a study's trials, one trial, a trial's ticks (NDJSON, streamed).

Each trial carries its ``number`` as the participant saw it (scored trials from 1, practice on
its own: :func:`studies.ordering.trial_number`). Registered on the ``/api`` router by
:func:`server.api.experimenter.build_router`.
"""

from __future__ import annotations

import json

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse

from records import ticks as ticks_
from records.status import Role
from studies.ordering import PRACTICE, trial_number
from studies.protocol import coerce

from ..http.errors import TEXT
from ..http.openapi import returns
from . import models
from .common import runtime


def _trial_out(t: dict, practice_trials: int = 0) -> dict:
    """A trial for the dashboard; ``number`` as the participant saw it (``practice_trials``: theirs)."""
    m = t.get("metrics") or {}
    return {"id": t["id"], "participant_id": t["participant_id"], "study_id": t["study_id"],
            "condition": t["condition"], "index": t["idx"], "attempt": t["attempt"], "block": t["block"],
            "practice": t["condition"] == PRACTICE, "number": trial_number(t["idx"], t["condition"], practice_trials),
            "status": t["status"], "j_ratio": m.get("j_ratio"), "theta_avg": m.get("theta_avg"),
            "landed": m.get("landed"), "crashed": m.get("crashed"), "steps": m.get("steps"),
            "seed": t["seed"], "x0": t["x0"], "T": t["T"], "end_reason": t["end_reason"],
            "dropped_ticks": t.get("dropped_ticks", 0),
            "created_at": t["created_at"], "started_at": t["started_at"], "ended_at": t["ended_at"],
            "metrics": t.get("metrics"), "latency": t.get("latency")}


def _practice_trials(store, study_id: int) -> dict[int, int]:
    """participant id -> the practice trials they had (none for an expert)."""
    n = coerce(store.get_study(study_id)["protocol"]).practice_trials
    return {p["id"]: 0 if p["role"] == Role.EXPERT else n for p in store.list_participants(study_id)}


def add_trial_routes(r: APIRouter, admin: list) -> None:
    @r.get("/studies/{study_id}/trials", dependencies=admin, **returns(list[models.Trial], 404))
    def trials(study_id: int, request: Request) -> list[dict]:
        store = runtime(request).store
        practice = _practice_trials(store, study_id)
        return [_trial_out(t, practice.get(t["participant_id"], 0)) for t in store.list_trials(study_id=study_id)]

    @r.get("/trials/{trial_id}", dependencies=admin, **returns(models.Trial, 404))
    def trial(trial_id: int, request: Request) -> dict:
        store = runtime(request).store
        t = store.get_trial(trial_id)
        return _trial_out(t, _practice_trials(store, t["study_id"]).get(t["participant_id"], 0))

    @r.get("/trials/{trial_id}/ticks", dependencies=admin,
           summary="Ticks of a trial, streamed as NDJSON (one JSON object per line, k order)",
           **returns(None, 404, content={"application/x-ndjson": TEXT}))
    def ticks(trial_id: int, request: Request) -> StreamingResponse:
        store = runtime(request).store
        store.get_trial(trial_id)
        lines = (json.dumps(ticks_.json_tick(t)) + "\n" for t in store.iter_ticks(trial_id))
        return StreamingResponse(lines, media_type="application/x-ndjson")

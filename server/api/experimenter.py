"""Experimenter REST API under /api (Bearer token; OpenAPI at /docs).

Every route except ``GET /api/health`` depends on :func:`require_admin`; the participant
token never opens these routes (it is not the experimenter token).
"""

from __future__ import annotations

import json
import unicodedata

import orjson

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field, field_validator

from records import ticks as ticks_
from records.status import IllegalTransition
from studies import lifecycle
from studies.ordering import PRACTICE, trial_number
from studies.protocol import coerce

from ..http.errors import TEXT
from ..http.openapi import returns, store_free
from ..runtime import Runtime
from ..session.messages import PROTOCOL_VERSION
from .checks import add_check_routes
from . import models
from .common import require_admin, runtime
from .studies import add_study_routes, link_out

class StudyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200)
    protocol: str | dict = Field(default="paper", description="a shipped protocol name (studies/NAME.toml, "
                                 "default paper) or an object of overrides on the paper's protocol")
    ordering: str | None = Field(default=None, description="blocked-random, balanced or interleaved")
    overrides: dict | None = Field(default=None, description="protocol keys (docs/studies.md) to override")
    copy_of: int | None = Field(default=None, description="make it from study N's stored protocol (with the "
                                "overrides, e.g. edited texts) instead of a protocol file; protocol is then ignored")
    seed: int | None = Field(default=None, ge=0, lt=2**62)
    expert: dict | None = Field(default=None, description="ExpertModel.to_dict(); default: the shipped fit")

    @field_validator("name")
    @classmethod
    def _printable(cls, v: str) -> str:
        bad = sorted({f"U+{ord(c):04X}" for c in v if unicodedata.category(c) == "Cc"})
        if bad:
            raise ValueError(f"a study name cannot contain control characters (found {', '.join(bad)})")
        return v


class ParticipantIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    role: str = Field(default="novice", description="novice, expert or pilot (pilot: kept out of counters)")


def _participant_out(rt: Runtime, p: dict, request: Request) -> dict:
    base = str(request.base_url).rstrip("/")
    return {"id": p["id"], "study_id": p["study_id"], "token": p["token"], "role": p["role"],
            "enrollment_index": p["enrollment_index"], "order": p["condition_order"], "seed": p["seed"],
            "url": rt.participant_url(p["token"], rt.settings.public_url or base), "created_at": p["created_at"],
            "withdrawn_at": p.get("withdrawn_at"), "status": p.get("status", "enrolled"),
            "external_id": p.get("external_id"), "panel": p.get("panel"), "consented_at": p.get("consented_at"),
            "completion_shown_at": p.get("completion_shown_at"), "completed_trials": p.get("completed_trials"),
            "planned_trials": p.get("planned_trials"),
            "screened_out_at": p.get("screened_out_at"), "screened_out_reason": p.get("screened_out_reason")}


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
    return {p["id"]: 0 if p["role"] == "expert" else n for p in store.list_participants(study_id)}


def events_json(rows) -> bytes:
    """Stored events as a JSON array, each ``data`` copied as stored (no parse): what the REST
    route sends, whatever a client once managed to store."""
    parts = []
    for eid, pid, tid, t, kind, data in rows:
        head = orjson.dumps({"id": eid, "participant_id": pid, "trial_id": tid, "t_wall": t, "kind": kind})
        parts.append(head[:-1] + b',"data":' + (data.encode() if data is not None else b"null") + b"}")
    return b"[" + b",".join(parts) + b"]"


def build_router() -> APIRouter:
    r = APIRouter(prefix="/api", tags=["experimenter"])
    admin = [Depends(require_admin)]

    @r.get("/health", summary="Liveness and the store's state, ok or degraded (no auth)", **returns(models.Health))
    @store_free
    def health(request: Request) -> dict:
        rt = runtime(request)
        store = rt.health.describe()
        return {"status": store["state"], "protocol": PROTOCOL_VERSION, "sessions": len(rt.sessions),
                "store": store}

    @r.get("/studies", dependencies=admin, **returns(list[models.StudyListed]))
    def list_studies(request: Request) -> list[dict]:
        rt = runtime(request)
        return [{**{k: s[k] for k in ("id", "name", "protocol", "seed", "is_default", "created_at")},
                 "link": link_out(rt, s, request), "declines": rt.store.count_declines(s["id"])}
                for s in rt.store.list_studies()]

    @r.post("/studies", dependencies=admin, status_code=201, **returns(models.Study, 404, 422, status=201))
    def create_study(body: StudyIn, request: Request) -> dict:
        try:
            base = body.protocol if isinstance(body.protocol, str) else "paper"
            if body.copy_of is not None:
                base = runtime(request).store.get_study(body.copy_of)["protocol"]
            elif base not in runtime(request).protocol_names():
                raise ValueError(f"unknown protocol {base!r}; protocols: {runtime(request).protocol_names()}")
            overrides = {**({} if isinstance(body.protocol, str) else body.protocol), **(body.overrides or {})}
            if body.ordering is not None:
                overrides["ordering"] = body.ordering
            s = runtime(request).create_study(body.name, overrides, body.seed, body.expert, base=base)
        except (ValueError, KeyError) as exc:
            raise HTTPException(422, str(exc)) from None
        return {k: s[k] for k in ("id", "name", "protocol", "seed", "is_default", "created_at")}

    @r.get("/studies/{study_id}", dependencies=admin, **returns(models.Study, 404))
    def get_study(study_id: int, request: Request) -> dict:
        return runtime(request).store.get_study(study_id)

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

    @r.get("/participants/{participant_id}/events", dependencies=admin,
           summary="A participant's session events: connects, gamepad/browser meta, visibility, errors",
           **returns(list[models.Event], 404))
    def events(participant_id: int, request: Request) -> Response:
        store = runtime(request).store
        store.get_participant(participant_id)
        return Response(events_json(store.event_rows(participant_id)), media_type="application/json")

    @r.get("/sessions", dependencies=admin, summary="Live participant sessions", **returns(list[dict]))
    def sessions(request: Request) -> list[dict]:
        return runtime(request).live_sessions()  # every worker's, on a shared store

    @r.get("/monitor", dependencies=admin, summary="URL of the viser 3D monitor (live sessions, replay); "
           "on a shared store also every worker's (each worker's monitor shows its own sessions)",
           **returns(dict, 404))
    def monitor(request: Request) -> dict:
        rt = runtime(request)
        if rt.monitor is None:
            raise HTTPException(404, "the 3D monitor is off: start the server without --no-monitor "
                                     "(hsc serve starts it by default)")
        out = rt.monitor.describe()
        if rt.peers is not None:
            out["workers"] = rt.peers.monitor_links(out)
        return out

    @r.get("/stats", dependencies=admin, summary="Tick lateness since the last call, writer and collector counters",
           **returns(dict))
    def stats(request: Request) -> dict:
        rt = runtime(request)
        pacing = getattr(rt.clock, "pacing", None)
        w = rt.writer
        return {"lateness": rt.lateness.take(), "sessions": len(rt.sessions),
                "rows_written": w.rows_written, "commits": w.commits, "failed_batches": w.failed_batches,
                "retained": w.retained, "refused_blocks": w.refused_blocks, "dropped_ticks": w.dropped_ticks,
                "gc": pacing.stats() if pacing is not None else None}

    add_study_routes(r, admin)
    add_check_routes(r, admin)
    return r


__all__ = ["build_router", "require_admin", "IllegalTransition"]

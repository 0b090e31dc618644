"""The study's self-checks (Bearer token): the preflight before the public link opens, a
protocol's preflight before a study is made from it, and the progress towards the target.

``GET /api/studies/{id}/preflight`` and ``POST /api/preflight`` (:mod:`studies.preflight`);
``GET /api/studies/{id}/progress`` (:mod:`studies.progress`). Opening the public link while
the preflight finds a problem is refused in :mod:`server.api.studies` (409 with them).
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, ConfigDict, Field

from studies import plan, preflight, progress
from studies.protocol import coerce

from ..http.errors import Problem, errors
from .common import runtime


Item = Problem  # a preflight finding: one model for the report and the refusal


class PreflightOut(BaseModel):
    problems: list[Item] = Field(description="each keeps the public link closed")
    warnings: list[Item] = Field(description="shown; the link may open")
    numbers: dict[str, int] = Field(description="the plan's values of the text placeholders ({trials}, {minutes}, ...)")
    texts: dict = Field(description="the consent page and the end screen as participants see them")


class ProtocolIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    protocol: str = Field(default="paper", description="a shipped protocol name (studies/NAME.toml)")
    copy_of: int | None = Field(default=None, description="study N's stored protocol instead of a protocol file")
    ordering: str | None = Field(default=None, description="blocked-random, balanced or interleaved")
    overrides: dict | None = Field(default=None, description="protocol keys (docs/studies.md) to override, "
                                   "e.g. edited texts: {\"consent\": {...}, \"completion\": {...}}")


NOT_FOUND = errors(404)
#: What ``POST /api/studies/{id}/link`` answers when the preflight finds problems (``Error.problems``).
REFUSED = errors(409)


def add_check_routes(r: APIRouter, admin: list) -> None:
    @r.get("/studies/{study_id}/preflight", dependencies=admin, response_model=PreflightOut, responses=NOT_FOUND,
           summary="Problems (keep the public link closed) and warnings of the study, with its texts as shown")
    def study_preflight(study_id: int, request: Request) -> dict:
        study = runtime(request).store.get_study(study_id)
        return preflight.check(coerce(study["protocol"]), study)

    @r.post("/preflight", dependencies=admin, response_model=PreflightOut,
            responses=errors(404, 422),
            summary="The preflight of a protocol with overrides (e.g. edited texts) before a study is made from it")
    def protocol_preflight(body: ProtocolIn, request: Request) -> dict:
        rt = runtime(request)
        overrides = dict(body.overrides or {})
        if body.ordering is not None:
            overrides["ordering"] = body.ordering
        try:
            base = rt.store.get_study(body.copy_of)["protocol"] if body.copy_of is not None else body.protocol
            if body.copy_of is None and body.protocol not in rt.protocol_names():
                raise ValueError(f"unknown protocol {body.protocol!r}; protocols: {rt.protocol_names()}")
            stored = plan.validate_protocol(overrides, base, rt.settings.protocols_dir)
        except (ValueError, KeyError, TypeError) as exc:  # as POST /api/studies: a protocol that cannot be used
            raise HTTPException(422, str(exc)) from None
        return preflight.check(coerce(stored))

    @r.get("/studies/{study_id}/progress", dependencies=admin, responses=NOT_FOUND,
           summary="Novices by status and by block order against the target, and the next order the balancing gives")
    def study_progress(study_id: int, request: Request) -> dict:
        return progress.progress(runtime(request).store, study_id)

"""The studies (Bearer token): list, create, read, delete; the shipped protocol files; the
public link.

``POST /api/studies`` makes a study from a shipped protocol (or a stored one: ``copy_of``) with
overrides; ``DELETE /api/studies/{id}`` erases it with all its participants (not the default
study); ``POST /api/studies/{id}/link`` opens the public link only while the preflight finds no
problem (:mod:`server.api.checks`). Registered on the ``/api`` router by
:func:`server.api.experimenter.build_router`.
"""

from __future__ import annotations

import unicodedata

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, field_validator

from studies import preflight
from studies import protocol as protocols

from ..http.openapi import returns
from . import models
from .checks import REFUSED
from .common import runtime
from .participants import DeleteIn

#: The public link's route: the link, or 404, or 409 with the preflight's problems.
LINK_DOCS = returns(models.Link, 404)
LINK_DOCS["responses"].update(REFUSED)


class StudyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200)
    protocol: str = Field(default="paper", description="a protocol file's name (studies/NAME.toml, default "
                          "paper); its keys to change go in overrides")
    ordering: str | None = Field(default=None, description="blocked-random, balanced or interleaved")
    overrides: dict | None = Field(default=None, description="protocol keys (docs/studies.md) to override")
    copy_of: int | None = Field(default=None, description="make it from study N's stored protocol (with the "
                                "overrides, e.g. edited texts) instead of a protocol file; protocol is then ignored")
    seed: int | None = Field(default=None, ge=0, lt=2**62)
    expert: dict | None = Field(default=None, description="ExpertModel.to_dict(); default: the shipped fit")

    @field_validator("protocol", mode="before")
    @classmethod
    def _a_name(cls, v):
        if isinstance(v, dict):
            raise ValueError("protocol names a protocol file (e.g. \"paper\"); put the protocol keys to change in "
                             "\"overrides\": {\"protocol\": \"paper\", \"overrides\": {...}}")
        return v

    @field_validator("name")
    @classmethod
    def _printable(cls, v: str) -> str:
        bad = sorted({f"U+{ord(c):04X}" for c in v if unicodedata.category(c) == "Cc"})
        if bad:
            raise ValueError(f"a study name cannot contain control characters (found {', '.join(bad)})")
        return v


class LinkIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    open: bool = Field(default=True, description="true (default): the public link enrolls new visitors; "
                                                 "false: only returning ones")


def link_out(rt, s: dict, request: Request) -> dict:
    base = rt.settings.public_url or str(request.base_url).rstrip("/")
    return {"study_id": s["id"], "slug": s.get("slug"), "open": bool(s.get("link_open")),
            "url": rt.link_url(s.get("slug"), base)}


def add_study_routes(r: APIRouter, admin: list) -> None:
    @r.get("/protocols", dependencies=admin,
           summary="Protocol files (studies/*.toml): each good one's protocol, each bad one with its error",
           **returns(list[dict]))
    def list_protocols(request: Request) -> list[dict]:
        return protocols.listing(runtime(request).settings.protocols_dir)

    @r.get("/studies", dependencies=admin, **returns(list[models.StudyListed]))
    def list_studies(request: Request) -> list[dict]:
        rt = runtime(request)
        return [{**{k: s[k] for k in ("id", "name", "protocol", "seed", "is_default", "created_at")},
                 "link": link_out(rt, s, request), "declines": rt.store.count_declines(s["id"])}
                for s in rt.store.list_studies()]

    @r.post("/studies", dependencies=admin, status_code=201, **returns(models.Study, 404, 422, status=201))
    def create_study(body: StudyIn, request: Request) -> dict:
        try:
            base = body.protocol
            if body.copy_of is not None:
                base = runtime(request).store.get_study(body.copy_of)["protocol"]
            elif base not in runtime(request).protocol_names():
                raise ValueError(f"unknown protocol {base!r}; protocols: {runtime(request).protocol_names()}")
            overrides = dict(body.overrides or {})
            if body.ordering is not None:
                overrides["ordering"] = body.ordering
            s = runtime(request).create_study(body.name, overrides, body.seed, body.expert, base=base)
        except (ValueError, KeyError) as exc:
            raise HTTPException(422, str(exc)) from None
        return {k: s[k] for k in ("id", "name", "protocol", "seed", "is_default", "created_at")}

    @r.get("/studies/{study_id}", dependencies=admin, **returns(models.Study, 404))
    def get_study(study_id: int, request: Request) -> dict:
        return runtime(request).store.get_study(study_id)

    @r.delete("/studies/{study_id}", dependencies=admin,
              summary="Erase a study and all its participants' data; leaves an audit row",
              **returns(models.Audit, 404, 409))
    async def delete_study(study_id: int, request: Request, body: DeleteIn | None = None) -> dict:
        try:
            return await runtime(request).delete_study(study_id, (body or DeleteIn()).reason)
        except ValueError as exc:
            raise HTTPException(409, str(exc)) from None

    @r.post("/studies/{study_id}/link", dependencies=admin,
            summary="Open or close the study's public link /s/{slug} (one link for a participant panel); it "
                    "does not open while the preflight finds a problem",
            **LINK_DOCS)
    def link(study_id: int, request: Request, body: LinkIn | None = None) -> dict:
        rt = runtime(request)
        want = (body or LinkIn()).open
        if want:
            study = rt.store.get_study(study_id)
            check = preflight.check(protocols.coerce(study["protocol"]), study)
            if check["problems"]:
                return JSONResponse({"detail": preflight.refusal(check), "problems": check["problems"]}, status_code=409)
        s = rt.set_link(study_id, want)
        return link_out(rt, s, request)

"""Study-manager routes (Bearer token): protocols, the public link, withdrawal and deletion,
export, analysis, figures, expert fit.

Registered on the same ``/api`` router by :func:`server.api.experimenter.build_router` (so the auth test
that enumerates the OpenAPI schema covers them).
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from studies import expert_phase, preflight, report, results, tables
from studies import protocol as protocols

from ..http.errors import BINARY, TEXT
from ..http.headers import content_disposition
from ..http.openapi import returns
from . import models
from .checks import REFUSED
from .common import runtime

MEDIA = {"csv": "text/csv; charset=utf-8", "json": "application/json"}
IMAGE = {"png": "image/png", "svg": "image/svg+xml"}
TABLE_JSON = {"type": "array", "items": {"type": "object"}}  # format=json: an array of row objects
#: The public link's route: the link, or 404, or 409 with the preflight's problems.
LINK_DOCS = returns(models.Link, 404)
LINK_DOCS["responses"].update(REFUSED)


class WithdrawIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str | None = Field(default=None, max_length=500)


class LinkIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    open: bool = Field(default=True, description="true (default): the public link enrolls new visitors; "
                                                 "false: only returning ones")


class DeleteIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str | None = Field(default=None, max_length=500, description="kept in the audit row")


class FitIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    method: str = Field(default="inverse-lqr", description="inverse-lqr (robust) or kkt (the paper)")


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

    @r.delete("/studies/{study_id}", dependencies=admin,
              summary="Erase a study and all its participants' data; leaves an audit row",
              **returns(models.Audit, 404, 409))
    async def delete_study(study_id: int, request: Request, body: DeleteIn | None = None) -> dict:
        try:
            return await runtime(request).delete_study(study_id, (body or DeleteIn()).reason)
        except ValueError as exc:
            raise HTTPException(409, str(exc)) from None

    @r.get("/audit", dependencies=admin, summary="Deletions so far (what was erased, when; no personal data)",
           **returns(list[models.Audit]))
    def audit(request: Request) -> list[dict]:
        return runtime(request).store.list_audit()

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

    @r.get("/studies/{study_id}/export", dependencies=admin,
           summary="A table of the study streamed as CSV or JSON: trials (default), ticks, questionnaires, "
                   "participants", **returns(None, 404, content={MEDIA["csv"]: TEXT, MEDIA["json"]: TABLE_JSON}))
    def export(study_id: int, request: Request, format: str = Query("csv", pattern="^(csv|json)$"),
               ticks: bool = False, table: str | None = Query(None, pattern=f"^({'|'.join(results.TABLES)})$")
               ) -> StreamingResponse:
        rt = runtime(request)
        study = rt.store.get_study(study_id)
        table = table or ("ticks" if ticks else "trials")
        chunks = results.export(rt.store, study_id, format, table=table)
        fname = f"study{study_id}-{study['name']}-{table}.{format}"
        return StreamingResponse(chunks, media_type=MEDIA[format],
                                 headers={"Content-Disposition": content_disposition(fname)})

    @r.get("/codebook", dependencies=admin,
           summary="Every exported table's columns: name, type, unit and meaning (studies/tables.py)")
    def codebook() -> dict:
        return tables.codebook()

    @r.get("/studies/{study_id}/analysis", dependencies=admin,
           summary="one-way and repeated-measures ANOVA, pairwise tests, authority vs skill, order effect",
           **returns(dict, 404))
    def analysis(study_id: int, request: Request) -> dict:
        rt = runtime(request)
        rt.store.get_study(study_id)
        res = results.analyze_study(rt.store, study_id)
        return {**res, "sentences": report.sentences(res)}

    @r.get("/studies/{study_id}/figures/{name}.{fmt}", dependencies=admin,
           summary="The paper's Fig. 5 or Fig. 6 (name fig5|fig6, fmt png|svg); Fig. 5's bottom panel shows "
                   "one hybrid trial's mode losses under theta (?trial=ID, default: the one of most mode switches)",
           **returns(None, 404, 409, content={IMAGE["png"]: BINARY, IMAGE["svg"]: TEXT}))
    def figure(study_id: int, name: str, fmt: str, request: Request,
               trial: int | None = Query(None, description="fig5: the trial of the losses panel")) -> Response:
        rt = runtime(request)
        rt.store.get_study(study_id)
        if fmt not in IMAGE or name not in ("fig5", "fig6"):
            raise HTTPException(404, f"unknown figure {name}.{fmt}; use fig5 or fig6 with png or svg")
        if not rt.store.list_trials(study_id=study_id):
            raise HTTPException(409, "the study has no trials yet: nothing to plot")
        try:
            return Response(results.figure(rt.store, study_id, name, fmt, trial), media_type=IMAGE[fmt])
        except ValueError as exc:  # a trial of another study
            raise HTTPException(404, str(exc)) from None

    @r.post("/studies/{study_id}/expert/fit", dependencies=admin, status_code=201,
            summary="Fit the expert model from the study's completed expert trials; attach it (new version)",
            **returns(dict, 404, 422, status=201))
    def fit(study_id: int, request: Request, body: FitIn | None = None) -> dict:
        rt = runtime(request)
        rt.store.get_study(study_id)
        try:
            row = expert_phase.fit_expert(rt.store, study_id, (body or FitIn()).method)
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        rt.forget_study(study_id)  # sessions created from now on load the new model
        return row

    @r.get("/studies/{study_id}/expert", dependencies=admin,
           summary="The study's current expert model and every fitted version", **returns(models.Expert, 404))
    def expert(study_id: int, request: Request) -> dict:
        rt = runtime(request)
        study = rt.store.get_study(study_id)
        return {"current": study["expert"], "versions": rt.store.list_expert_models(study_id)}

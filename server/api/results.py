"""A study's results (Bearer token): the exported tables and the codebook, the analysis, the
paper's figures, the expert model and its fits.

Registered on the ``/api`` router by :func:`server.api.experimenter.build_router`.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from studies import expert_phase, report, results, tables

from ..http.errors import BINARY, TEXT
from ..http.headers import content_disposition
from ..http.openapi import returns
from . import models
from .common import runtime

MEDIA = {"csv": "text/csv; charset=utf-8", "json": "application/json"}
IMAGE = {"png": "image/png", "svg": "image/svg+xml"}
TABLE_JSON = {"type": "array", "items": {"type": "object"}}  # format=json: an array of row objects


class FitIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    method: str = Field(default="inverse-lqr", description="inverse-lqr (robust) or kkt (the paper)")


def add_result_routes(r: APIRouter, admin: list) -> None:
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

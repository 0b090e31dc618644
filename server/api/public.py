"""The public study link, ``/s/{slug}`` (no token: whoever has the link), and its study page.

* ``GET /s/{slug}`` - a visitor: resumed when their cookie (``hsc_p{study id}``: the
  participant's token) or the panel's external ID (the protocol's ``[panel] id_param``) names a
  participant of the study (303 to ``/p/{token}``); else the information / consent page
  (``web/study.html``), or a page saying the link is closed.
* ``GET /s/{slug}/info`` - what that page shows: the consent text and its digest, the panel
  parameters it forwards.
* ``POST /s/{slug}/enroll`` - consent given: a new participant in the study's ordering (the
  balanced count in the enrollment's transaction), its panel IDs and consent stored; the
  cookie is set and the page goes on to ``/p/{token}``.
* ``POST /s/{slug}/decline`` - consent refused: one ``declines`` row, nothing else.

A participant enrolled by hand (a lab link ``/p/{token}``) in a study with a consent page gets
the same page first (:func:`consent_gate`): ``GET /p/{token}/consent`` and
``POST /p/{token}/consent {"agree": true|false, "consent_digest"}``; declining marks the
participant declined (and withdrawn), agreeing stores the consent, and the page goes on.

Every request here counts against the client address's visit budget (``link_burst`` at once,
then ``link_per_s``; past it 429 with Retry-After), before the store is read.
"""

from __future__ import annotations

import asyncio
import html
import unicodedata

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse
from pydantic import BaseModel, ConfigDict, Field

from studies.lifecycle import needs_consent
from studies.protocol import coerce
from studies.texts import description as describe, pages as shown  # as participants see them: {trials} filled

from ..http.errors import TEXT
from ..http.headers import PAGE_HEADERS
from ..http.openapi import answers, returns
from ..throttle import retry_header
from . import models
from .common import runtime

COOKIE_DAYS = 30
MAX_PANEL_VALUE = 200


class EnrollIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    consent_digest: str | None = Field(default=None, max_length=64)
    panel: dict[str, str] = Field(default_factory=dict, max_length=10)


class ConsentIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    agree: bool
    consent_digest: str = Field(max_length=64)


class DeclineIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    consent_digest: str = Field(max_length=64)


def cookie_name(study_id: int) -> str:
    return f"hsc_p{study_id}"


@answers(429)
async def count_visit(request: Request) -> None:
    """The visit budget of the request's client address (a dependency of every route here, run
    before the route): in memory on the event loop, or on a shared store a transaction in a thread."""
    rt = runtime(request)
    address = request.client.host if request.client else "?"
    visits = rt.visits
    wait = await asyncio.to_thread(visits.allow, address) if visits.in_store else visits.allow(address)
    if wait > 0:
        raise HTTPException(429, f"too many requests to study links from {address}; retry in {wait:.0f} s",
                            headers={"Retry-After": retry_header(wait)})


def _message_page(title: str, text: str, status: int) -> HTMLResponse:
    """A page of one message (the link is closed, unknown, or busy), under the pages' CSP."""
    body = (f'<!doctype html><html lang="en"><head><meta charset="utf-8"><meta name="viewport" '
            f'content="width=device-width, initial-scale=1"><title>{html.escape(title)}</title>'
            '<link rel="icon" href="/static/favicon.svg" type="image/svg+xml">'
            '<link rel="stylesheet" href="/static/style.css"></head><body class="study-page">'
            f'<main class="study-box" data-page="message"><h1>{html.escape(title)}</h1><p>{html.escape(text)}</p>'
            '</main></body></html>')
    return HTMLResponse(body, status_code=status, headers=PAGE_HEADERS)


def _study(rt, slug: str) -> dict | None:
    if len(slug) > 64:
        return None
    return rt.store.study_by_slug(slug)


def _set_cookie(response, request: Request, study: dict, token: str) -> None:
    response.set_cookie(cookie_name(study["id"]), token, max_age=COOKIE_DAYS * 86400, path="/s/",
                        httponly=True, samesite="lax", secure=request.url.scheme == "https")


def _panel_values(protocol, given: dict[str, str]) -> dict[str, str]:
    """The visit's values of the protocol's panel parameters (others ignored), capped, printable."""
    out = {}
    for name in protocol.pages.panel.params:
        v = given.get(name)
        if v is None or v == "":
            continue
        if len(v) > MAX_PANEL_VALUE or any(unicodedata.category(c) in ("Cc", "Cs") for c in v):
            raise HTTPException(422, f"{name} must be at most {MAX_PANEL_VALUE} printable characters")
        out[name] = v
    return out


def _consent_out(protocol) -> dict | None:
    c = shown(protocol).consent
    return None if c is None else {"title": c.title, "text": c.text, "checkbox": c.checkbox, "agree": c.agree,
                                   "decline": c.decline, "digest": c.digest}


def consent_gate(rt, token: str, web):
    """The page for ``/p/{token}`` instead of the participant page, or None: the consent page for
    a participant who must answer it first, a message for one who declined it."""
    p = rt.store.participant_by_token(token) if len(token) < 100 else None
    if p is None:
        return None
    protocol = rt.study(p["study_id"]).protocol
    if p.get("declined_at") is not None:
        return _message_page("You declined", shown(protocol).consent.declined_text if protocol.pages.consent
                             else "You declined to take part.", 403)
    if needs_consent(p, protocol):
        return FileResponse(web / "study.html", media_type="text/html", headers=PAGE_HEADERS)
    return None


def add_public_routes(app, web) -> None:
    r = APIRouter(prefix="/s", tags=["public study link"], dependencies=[Depends(count_visit)])

    @r.get("/{slug}", summary="The study's page, or on to a returning visitor's own page",
           **returns(None, page_errors=(403, 404), content={"text/html": TEXT},
                     description="the information and consent page (web/study.html)",
                     redirect="a returning visitor (cookie or panel ID): on to their /p/{token}"))
    def visit(slug: str, request: Request):
        rt = runtime(request)
        study = _study(rt, slug)
        if study is None:
            return _message_page("This link does not work", "No study has this link. Check that you opened the "
                                 "whole link you were given.", 404)
        protocol = coerce(study["protocol"])
        token = request.cookies.get(cookie_name(study["id"]))
        p = rt.store.participant_by_token(token) if token and len(token) < 100 else None
        if p is None and (id_param := protocol.pages.panel.id_param):
            external = request.query_params.get(id_param)
            if external and len(external) <= MAX_PANEL_VALUE:
                p = rt.store.participant_by_external(study["id"], external)
        if p is not None and p["study_id"] == study["id"]:  # a returning participant: resume
            resp = RedirectResponse(f"/p/{p['token']}", status_code=303)
            _set_cookie(resp, request, study, p["token"])
            return resp
        if not study["link_open"]:
            return _message_page("This study is closed", "This study is not taking new participants at the "
                                 "moment. Thank you for your interest.", 403)
        return FileResponse(web / "study.html", media_type="text/html", headers=PAGE_HEADERS)

    @r.get("/{slug}/info", summary="What the study's page shows: consent text and digest, panel parameters",
           **returns(models.StudyInfo, 404))
    def info(slug: str, request: Request) -> dict:
        study = _study(runtime(request), slug)
        if study is None:
            raise HTTPException(404, "no study has this link")
        protocol = coerce(study["protocol"])
        return {"name": protocol.name, "description": describe(protocol), "open": bool(study["link_open"]),
                "panel": list(protocol.pages.panel.params), "consent": _consent_out(protocol)}

    @r.post("/{slug}/enroll", summary="Consent given: enroll this visitor (or resume them); sets their cookie",
            **returns(models.Enrolled, 403, 404, 409))
    async def enroll(slug: str, body: EnrollIn, request: Request):
        rt = runtime(request)
        study = await asyncio.to_thread(_study, rt, slug)
        if study is None:
            raise HTTPException(404, "no study has this link")
        protocol = coerce(study["protocol"])
        consent = shown(protocol).consent
        if consent is not None and body.consent_digest != consent.digest:
            raise HTTPException(409, "the consent text has changed since this page was loaded: reload the page")
        panel = _panel_values(protocol, body.panel)
        token = request.cookies.get(cookie_name(study["id"]))
        known = await asyncio.to_thread(rt.store.participant_by_token, token) if token and len(token) < 100 else None
        if known is not None and known["study_id"] == study["id"]:  # this browser enrolled already
            return JSONResponse({"url": f"/p/{known['token']}", "resumed": True})
        if not study["link_open"]:
            id_param = protocol.pages.panel.id_param
            known = id_param and panel.get(id_param) and await asyncio.to_thread(
                rt.store.participant_by_external, study["id"], panel[id_param])
            if not known:
                raise HTTPException(403, "this study is closed: it takes no new participants")
        p, resumed = await asyncio.to_thread(rt.enroll_visitor, study["id"], panel,
                                             consent.digest if consent else None)
        resp = JSONResponse({"url": f"/p/{p['token']}", "resumed": resumed})
        _set_cookie(resp, request, study, p["token"])
        return resp

    @r.post("/{slug}/decline", summary="Consent refused: counted, nothing else stored",
            **returns(dict, 404, 409))
    async def decline(slug: str, body: DeclineIn, request: Request) -> dict:
        rt = runtime(request)
        study = await asyncio.to_thread(_study, rt, slug)
        if study is None:
            raise HTTPException(404, "no study has this link")
        consent = shown(coerce(study["protocol"])).consent
        if consent is None or body.consent_digest != consent.digest:
            raise HTTPException(409, "the consent text has changed since this page was loaded: reload the page")
        await asyncio.to_thread(rt.store.add_decline, study["id"], consent.digest)
        return {"text": consent.declined_text}

    app.include_router(r)
    lab = APIRouter(prefix="/p", tags=["participant pages"], dependencies=[Depends(count_visit)])

    def _lab_participant(rt, token: str) -> tuple[dict, object]:
        p = rt.store.participant_by_token(token) if len(token) < 100 else None
        if p is None:
            raise HTTPException(404, "no participant has this link")
        return p, rt.study(p["study_id"]).protocol

    @lab.get("/{token}/consent", summary="The consent page's content for a participant enrolled by hand",
             **returns(models.StudyInfo, 404))
    def lab_info(token: str, request: Request) -> dict:
        p, protocol = _lab_participant(runtime(request), token)
        return {"name": protocol.name, "description": describe(protocol), "panel": [],
                "consent": _consent_out(protocol)}

    @lab.post("/{token}/consent", summary="A participant enrolled by hand agrees or declines",
              **returns(dict, 404, 409))
    async def lab_consent(token: str, body: ConsentIn, request: Request) -> dict:
        rt = runtime(request)
        p, protocol = await asyncio.to_thread(_lab_participant, rt, token)
        consent = shown(protocol).consent
        if consent is None or body.consent_digest != consent.digest:
            raise HTTPException(409, "the consent text has changed since this page was loaded: reload the page")
        await asyncio.to_thread(rt.store.answer_consent, p["id"], body.agree, consent.digest)
        return {"url": f"/p/{token}"} if body.agree else {"text": consent.declined_text}

    app.include_router(lab)

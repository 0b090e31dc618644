"""The one error body every refusal carries, and how a route documents its statuses.

Every error the platform sends, whatever refused the request (a route, the token check, a rate
limit, the store, request validation, the size limits of :mod:`server.http.limits`), is
:class:`Error`: ``{"detail": "what was wrong and what to do"}``; a refused request body or
query adds ``errors``, one entry a field (FastAPI's ``loc``/``msg``/``type``), and its
``detail`` says the same in one sentence. So a client reads ``detail`` and has the message.

A route declares the statuses only it can answer, in one line: ``responses=errors(404, 409)``
(or ``**returns(Model, 404, 409)``, :func:`server.http.openapi.returns`, with what it returns).
The statuses that follow from what a route *is* (the experimenter token, a rate limit, a body,
the store) are added to the schema by :func:`server.http.openapi.document`, so a new route
cannot forget them.
"""

from __future__ import annotations

from typing import Any

from fastapi import Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from pydantic import BaseModel, ConfigDict, Field

ERROR_REF = {"$ref": "#/components/schemas/Error"}
MAX_FOUND = 60  # characters of a refused value quoted back in ``detail``


class FieldError(BaseModel):
    """One refused field: where it is (``["body", "role"]``), why, and pydantic's error type."""

    model_config = ConfigDict(extra="allow")
    loc: list[str | int]
    msg: str
    type: str


class Problem(BaseModel):
    """One problem the preflight finds (``studies.preflight``): the protocol key and what to do."""

    model_config = ConfigDict(extra="forbid")
    key: str = Field(description="the protocol key it concerns, e.g. completion.code")
    message: str = Field(description="what is wrong and what to do")


class Error(BaseModel):
    """Every error response's body."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"detail": "no study with id 7"},
        {"detail": "the request is not valid: body.role: Input should be a valid string (found 5)",
         "errors": [{"loc": ["body", "role"], "msg": "Input should be a valid string", "type": "string_type"}]}]})
    detail: str = Field(description="what was wrong (expected vs found) and what to do")
    errors: list[FieldError] | None = Field(default=None, description="request validation only: each field refused")
    problems: list[Problem] | None = Field(default=None, description="opening a study's public link only: the "
                                           "preflight's problems that keep it closed")


#: What each status means here (the description in the schema).
STATUS = {
    400: "The request body could not be read (not UTF-8 JSON)",
    401: "No experimenter token, or a wrong one (`Authorization: Bearer <token>`)",
    403: "Refused for this participant or study (closed link, declined consent)",
    404: "No such row (study, participant, trial, link) or resource",
    409: "Conflicts with the stored state (changed consent text, the default study, nothing to plot yet, "
         "the preflight's problems keep the public link closed: `problems`)",
    413: "The request body exceeds `max_body_bytes` (1 MiB), refused as it arrives",
    422: "The request's parameters or body are not valid: `detail` says which and why",
    429: "Too many requests from this client address: wait `Retry-After` seconds",
    503: "The store cannot take this now (disk full, database unreachable), or the page is not installed: retry",
}
RETRY_AFTER = {"Retry-After": {"description": "seconds to wait before retrying", "schema": {"type": "integer"}}}
HEADERS = {429: RETRY_AFTER, 503: RETRY_AFTER}


def error_response(status: int, media_type: str = "application/json") -> dict[str, Any]:
    """The schema's response object for ``status`` with an :class:`Error` body (or a page)."""
    schema = ERROR_REF if media_type == "application/json" else {"type": "string"}
    out: dict[str, Any] = {"description": STATUS[status], "content": {media_type: {"schema": schema}}}
    if status in HEADERS:
        out["headers"] = HEADERS[status]
    return out


def errors(*codes: int, media_type: str = "application/json") -> dict[int, dict]:
    """``responses=`` for the statuses a route answers itself, e.g. ``errors(404, 409)``
    (``media_type="text/html"``: the route answers them with a page)."""
    unknown = sorted(set(codes) - set(STATUS))
    if unknown:
        raise ValueError(f"no description for status {unknown}; known: {sorted(STATUS)}")
    return {code: error_response(code, media_type) for code in codes}


TEXT = {"type": "string"}  # a text body (CSV, NDJSON, HTML, SVG)
BINARY = {"type": "string", "format": "binary"}  # a binary body (PNG)


def _where(loc) -> str:
    return ".".join(str(p) for p in loc)


def _found(value: Any) -> str:
    text = repr(value)
    return f" (found {text if len(text) <= MAX_FOUND else text[:MAX_FOUND] + '...'})"


#: FastAPI's words for a body it could not decode (a 400); said here in the user's terms.
UNREADABLE_BODY = "There was an error parsing the body"


async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
    """Any ``HTTPException``: :class:`Error` with its headers, as FastAPI sends it, except that a
    body FastAPI could not decode is explained."""
    if exc.status_code == 400 and exc.detail == UNREADABLE_BODY:
        exc = StarletteHTTPException(400, "the request body could not be read: send JSON (UTF-8) with "
                                          "'Content-Type: application/json'", headers=exc.headers)
    return await http_exception_handler(request, exc)


async def validation_failed(request: Request, exc: RequestValidationError) -> JSONResponse:
    """A request FastAPI refused (body, query or path): 422 with :class:`Error`, ``detail`` naming
    each field, what it should be and what was sent."""
    raw = exc.errors()
    parts = [f"{_where(e.get('loc', ()))}: {e.get('msg', 'not valid')}"
             + (_found(e["input"]) if "input" in e and not isinstance(e["input"], (dict, list)) else "")
             for e in raw]
    fields = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")} for e in raw]
    detail = "the request is not valid: " + "; ".join(parts) if parts else "the request is not valid"
    return JSONResponse(jsonable_encoder({"detail": detail, "errors": fields}), status_code=422)


async def value_refused(request: Request, exc: Exception) -> JSONResponse:
    """A value of the request the database refused (PostgreSQL's ``DataError``: a NUL character
    in text, a number out of range): 422, as any other refused input."""
    reason = (str(exc).splitlines() or [type(exc).__name__])[0]
    return JSONResponse({"detail": f"a value in this request cannot be stored ({reason}): remove it and retry"},
                        status_code=422)

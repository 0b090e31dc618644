"""``/openapi.json`` that tells the truth: every operation lists the statuses it can answer.

FastAPI documents a route's success and, for a route with parameters, its own validation
array. :func:`document` completes each operation from what the route *is*:

- a dependency marked with :func:`answers` adds its statuses (``require_admin``: 401 and 429;
  the public link's visit budget: 429);
- a request body adds 400 (not UTF-8 JSON), 413 (:mod:`server.http.limits` refuses bodies over
  ``max_body_bytes``) and 422;
- any route but those marked :func:`store_free` may answer 503 (the store failed);
- the 422 FastAPI documents becomes :class:`server.http.errors.Error` (what
  :func:`server.http.errors.validation_failed` sends).

A route adds what only it answers with ``responses=errors(404, 409)``; a status it declares
itself wins. ``tests/server/api/test_schemathesis.py`` checks the result against a real server.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import TypeVar

from fastapi import FastAPI
from fastapi.responses import Response
from fastapi.routing import APIRoute

from .errors import Error, error_response, errors

F = TypeVar("F", bound=Callable)
UNUSED = ("HTTPValidationError", "ValidationError")  # FastAPI's 422 models, replaced by Error


def answers(*codes: int) -> Callable[[F], F]:
    """Mark a dependency with the statuses it may refuse a request with (documented on every
    route that depends on it)."""
    def mark(func: F) -> F:
        func.statuses = tuple(codes)  # type: ignore[attr-defined]
        return func
    return mark


def store_free(func: F) -> F:
    """Mark an endpoint that never touches the store (it cannot answer 503)."""
    func.store_free = True  # type: ignore[attr-defined]
    return func


def returns(model=None, *codes: int, status: int = 200, content: dict[str, dict] | None = None,
            description: str = "Successful Response", page_errors: tuple[int, ...] = (),
            redirect: str | None = None) -> dict:
    """A route's documentation in one spread: ``@r.get(path, **returns(Participant, 404))``.

    ``model`` (a pydantic model, or ``list[Model]``) documents the JSON the route sends with
    ``status``; the route still returns plain dicts (``response_model=None``: nothing is
    filtered or converted on the way out, and schemathesis checks the two agree). ``content``
    (media type -> schema, :data:`~server.http.errors.TEXT`, :data:`~server.http.errors.BINARY`)
    documents other media types, and then only those (the route returns a ``Response`` of its
    own); ``codes`` are the errors only this route answers (an :class:`~server.http.errors.Error`),
    ``page_errors`` those it answers with an HTML page; ``redirect`` describes a 303 it may answer.
    """
    ok: dict = {"description": description}
    if model is not None:
        ok["model"] = model
    if content:
        ok["content"] = {t: {"schema": s} for t, s in content.items()}
    out = {"response_model": None,
           "responses": {status: ok, **errors(*codes), **errors(*page_errors, media_type="text/html")}}
    if redirect:
        out["responses"][303] = {"description": redirect, "headers": {"Location": {"schema": {"type": "string"}}}}
    if content:  # the route sends a Response of its own: no application/json in the schema unless listed
        out["response_class"] = Response
    return out


def _calls(dependant) -> list:
    out = []
    for d in dependant.dependencies:
        out.append(d.call)
        out.extend(_calls(d))
    return out


def route_statuses(route: APIRoute) -> list[int]:
    """The statuses ``route`` may answer because of what it is (see the module's docstring)."""
    codes = {code for call in _calls(route.dependant) for code in getattr(call, "statuses", ())}
    if route.body_field is not None:
        codes |= {400, 413, 422}
    if not getattr(route.endpoint, "store_free", False):
        codes.add(503)
    return sorted(codes)


def api_routes(routes) -> list:
    """The app's API routes as the schema sees them (FastAPI >= 0.16x keeps an included router's
    routes inside it, and gives each with the include's context; earlier ones copy them)."""
    try:
        from fastapi.routing import iter_route_contexts
    except ImportError:  # an earlier FastAPI: included routes are the app's own
        return [r for r in routes if isinstance(r, APIRoute)]
    return [c for c in iter_route_contexts(routes) if isinstance(c.original_route, APIRoute)]


def complete(schema: dict, routes) -> dict:
    """``schema`` (FastAPI's) with every route's own statuses added and one error model."""
    for route in api_routes(routes):
        if not route.include_in_schema:
            continue
        for method in route.methods:
            op = schema["paths"][route.path_format][method.lower()]
            responses = op.setdefault("responses", {})
            fastapi_422 = responses.get("422", {}).get("content", {}).get("application/json", {}).get("schema")
            if fastapi_422 == {"$ref": "#/components/schemas/HTTPValidationError"}:
                responses["422"] = error_response(422)
            for code in route_statuses(route):
                responses.setdefault(str(code), error_response(code))
            op["responses"] = dict(sorted(responses.items()))
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    error = Error.model_json_schema(ref_template="#/components/schemas/{model}")
    components.update(error.pop("$defs", {}))
    components["Error"] = error
    text = json.dumps(schema["paths"])
    for name in UNUSED:
        if f'"#/components/schemas/{name}"' not in text:
            components.pop(name, None)
    return schema


def document(app: FastAPI) -> None:
    """Serve the completed schema at ``app.openapi_url`` (built once, at the first request)."""
    plain = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = complete(plain(), app.routes)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

"""One error body for every refusal (server.http.errors.Error), and a schema that lists it.

A refused request gets ``{"detail": "..."}`` whatever refused it: a route, request validation
(which adds ``errors``, one entry a field), an undecodable body, an unknown path. The schema
(server.http.openapi) documents for each operation the statuses that follow from what it is.
"""

from __future__ import annotations

import httpx

from server.http.errors import Error

ADMIN_STATUSES = {"401", "429", "503"}


def error_of(r: httpx.Response) -> Error:
    assert r.headers["content-type"] == "application/json", r.headers
    return Error.model_validate(r.json())


def test_every_refusal_carries_the_one_error_body(live):
    with live.api() as c:
        invalid = c.post("/api/studies", json={"name": "", "seed": -1})
        e = error_of(invalid)
        assert invalid.status_code == 422 and e.errors is not None
        assert {tuple(f.loc) for f in e.errors} == {("body", "name"), ("body", "seed")}
        assert e.detail.startswith("the request is not valid: ") and "body.name" in e.detail
        assert "body.seed" in e.detail and "(found -1)" in e.detail  # what was sent, in the sentence
        query = c.get(f"/api/studies/{live.rt.default_study_id}/export", params={"format": "xml"})
        assert query.status_code == 422 and "query.format" in error_of(query).detail and "'xml'" in query.text
        own = c.post(f"/api/studies/{live.rt.default_study_id}/participants", json={"role": "captain"})
        assert own.status_code == 422 and "captain" in error_of(own).detail and error_of(own).errors is None
        unreadable = c.post("/api/studies", content=b'{"name": "\xff"}', headers={"Content-Type": "application/json"})
        assert unreadable.status_code == 400 and "JSON (UTF-8)" in error_of(unreadable).detail
        missing = c.get("/api/no-such-route")
        assert missing.status_code == 404 and error_of(missing).detail == "Not Found"
        assert c.get("/api/trials/999999").json() == {"detail": "no trial with id 999999"}
    nobody = httpx.get(live.url + "/api/studies")
    assert nobody.status_code == 401 and "Bearer" in error_of(nobody).detail


def test_the_schema_lists_what_each_operation_may_answer(live):
    schema = httpx.get(live.url + "/openapi.json").json()
    components = schema["components"]["schemas"]
    assert "Error" in components and "HTTPValidationError" not in components
    ops = [(path, method, op) for path, item in schema["paths"].items() for method, op in item.items()]
    assert len(ops) >= 30
    for path, method, op in ops:
        codes = set(op["responses"])
        if path.startswith("/api/") and path != "/api/health":
            assert ADMIN_STATUSES <= codes, (method, path, codes)
        if "requestBody" in op:
            assert {"400", "413", "422"} <= codes, (method, path, codes)
        for code, response in op["responses"].items():
            if code >= "400" and "application/json" in response.get("content", {}):
                assert response["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/Error"}
        if {"429", "503"} & codes:
            assert all("Retry-After" in op["responses"][c]["headers"] for c in {"429", "503"} & codes)
    media = {(p, m): set(op["responses"][next(c for c in op["responses"] if c < "300")].get("content", {}))
             for p, m, op in ops}
    assert media[("/api/studies/{study_id}/export", "get")] == {"text/csv; charset=utf-8", "application/json"}
    assert media[("/api/trials/{trial_id}/ticks", "get")] == {"application/x-ndjson"}
    assert media[("/api/studies/{study_id}/figures/{name}.{fmt}", "get")] == {"image/png", "image/svg+xml"}
    assert media[("/dashboard", "get")] == media[("/s/{slug}", "get")] == {"text/html"}
    assert schema["paths"]["/api/health"]["get"]["responses"].keys() == {"200"}  # no token, no store

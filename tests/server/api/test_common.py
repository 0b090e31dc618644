"""Acceptance 3: every experimenter route refuses no token, a wrong token, a participant token."""

from __future__ import annotations

import re

import httpx
import pytest


def experimenter_routes(live) -> list[tuple[str, str]]:
    schema = httpx.get(live.url + "/openapi.json").json()
    routes = [(method.upper(), path) for path, ops in schema["paths"].items() for method in ops
              if path.startswith("/api/") and path != "/api/health"]
    assert len(routes) >= 9, routes
    return routes


@pytest.fixture(scope="module")
def participant(live):
    return live.enroll(live.rt.default_study_id)


@pytest.mark.parametrize("who", ["none", "wrong", "participant", "basic"])
def test_every_route_refuses_non_experimenters(live, participant, who):
    headers = {"none": {}, "wrong": {"Authorization": "Bearer not-the-token-at-all-000"},
               "participant": {"Authorization": f"Bearer {participant['token']}"},
               "basic": {"Authorization": f"Basic {live.admin}"}}[who]
    for method, path in experimenter_routes(live):
        url = live.url + re.sub(r"\{[^}]+\}", "1", path)
        r = httpx.request(method, url, headers=headers, json={"name": "x"} if method == "POST" else None)
        assert r.status_code == 401, f"{method} {path} with {who} token gave {r.status_code}"
        assert r.json()["detail"]


def test_experimenter_token_opens_routes_and_health_is_public(live):
    assert httpx.get(live.url + "/api/health").json()["status"] == "ok"
    with live.api() as c:
        studies = c.get("/api/studies").json()
        assert any(s["is_default"] and s["protocol"]["conditions"] == ["manual", "mda", "hybrid"] for s in studies)
        default = c.get(f"/api/studies/{live.rt.default_study_id}").json()
        assert default["expert"]["source"]["kind"] == "simulated-expert"
        p = c.post(f"/api/studies/{live.rt.default_study_id}/participants", json={}).json()
        assert set(p) >= {"id", "token", "order", "url"} and p["url"].endswith(f"/p/{p['token']}")
        assert p["id"] in [q["id"] for q in c.get(f"/api/studies/{live.rt.default_study_id}/participants").json()]
        assert isinstance(c.get("/api/sessions").json(), list)
        assert c.get("/api/studies/99999/trials").status_code == 404
        bad = c.post("/api/studies", json={"name": "bad", "overrides": {"conditions": ["telepathy"]}})
        assert bad.status_code == 422 and "telepathy" in bad.text
        unknown = c.post("/api/studies", json={"name": "bad2", "overrides": {"trails_per_block": 3}})
        assert unknown.status_code == 422 and "trails_per_block" in unknown.text


def test_cors_closed_and_page_routes(live, participant):
    r = httpx.options(live.url + "/api/studies", headers={"Origin": "http://evil.example",
                                                          "Access-Control-Request-Method": "GET"})
    assert "access-control-allow-origin" not in r.headers
    page = httpx.get(live.url + f"/p/{participant['token']}")
    assert page.status_code in (200, 503)
    if page.status_code == 200:
        assert "html" in page.headers["content-type"]

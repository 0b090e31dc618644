"""Doors: the participant socket checks Origin, pages carry a CSP, downloads are named per
RFC 6266/5987, ids out of range are 404; the health route describes the store."""

from __future__ import annotations

import asyncio
import re
import time
from urllib.parse import unquote

import httpx
import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from server.settings import Settings
from tests.server.conftest import ADMIN
from server.devtools.loopback import free_port, running_app


async def hello(url: str, **kw) -> dict:
    import json

    async with connect(url, compression=None, **kw) as ws:
        return json.loads(await ws.recv())


def test_the_participant_socket_refuses_a_foreign_origin(live):
    p = live.enroll(live.rt.default_study_id)
    url = f"{live.ws}/ws/participant/{p['token']}"
    with pytest.raises(InvalidStatus) as refused:
        asyncio.run(hello(url, origin="http://evil.example"))
    assert refused.value.response.status_code == 403
    with pytest.raises(InvalidStatus):
        asyncio.run(hello(url, origin="null"))  # a sandboxed frame or a file: page
    # The server's own pages, under any of its loopback names, and clients that are not pages.
    for origin in (live.url, live.url.replace("127.0.0.1", "localhost"), None):
        assert asyncio.run(hello(url, origin=origin))["type"] == "hello"
        # The closed session lets go of its token once its close is recorded (a connect before
        # that is refused as a second tab: tests/server/session/test_resume.py).
        deadline = time.monotonic() + 5.0
        while p["token"] in live.rt.sessions and time.monotonic() < deadline:
            time.sleep(0.01)


def test_a_configured_origin_is_let_in(tmp_path):
    s = Settings.build(environ={}, data_dir=tmp_path, port=free_port(), admin_token=ADMIN, expert_demos=3,
                       allowed_origins=("https://lab.example.org",))
    with running_app(s) as rt:
        p = rt.enroll(rt.default_study_id)
        url = f"ws://127.0.0.1:{s.port}/ws/participant/{p['token']}"
        assert asyncio.run(hello(url, origin="https://lab.example.org"))["type"] == "hello"
        with pytest.raises(InvalidStatus):
            asyncio.run(hello(url, origin="https://lab.example.org.evil.example"))
    with pytest.raises(ValueError, match="origin"):
        Settings(allowed_origins=("lab.example.org/path",))


def test_pages_carry_a_content_security_policy(live):
    p = live.enroll(live.rt.default_study_id)
    for path in ("/dashboard", f"/p/{p['token']}"):
        r = httpx.get(live.url + path)
        assert r.status_code == 200, path
        csp = dict(d.strip().split(" ", 1) for d in r.headers["content-security-policy"].split(";"))
        assert csp["frame-ancestors"] == "'none'" and csp["script-src"] == "'self'"
        assert csp["connect-src"] == "'self'" and csp["object-src"] == "'none'"
        assert r.headers["x-frame-options"] == "DENY" and r.headers["x-content-type-options"] == "nosniff"


@pytest.mark.parametrize("name", ['実験 🚁 "x"', "a\\b;c,d", "plain-name"])
def test_export_names_the_file_for_any_study_name(live, name):
    with live.api() as c:
        study = c.post("/api/studies", json={"name": name, "overrides": {"trials_per_condition": 1}}).json()
        r = c.get(f"/api/studies/{study['id']}/export")
    assert r.status_code == 200
    cd = r.headers["content-disposition"]
    assert cd.isascii() and "\r" not in cd and "\n" not in cd
    fallback = re.search(r'filename="([^"]*)"', cd).group(1)
    assert re.fullmatch(r"[A-Za-z0-9._+()\[\]-]+", fallback), fallback
    exact = re.search(r"filename\*=UTF-8''(\S+)$", cd)
    expected = f"study{study['id']}-{name}-trials.csv"
    assert (unquote(exact.group(1)) if exact else fallback) == expected


def test_a_study_name_with_control_characters_is_refused(live):
    with live.api() as c:
        r = c.post("/api/studies", json={"name": "line\r\nbreak", "overrides": {"trials_per_condition": 1}})
    assert r.status_code == 422 and "control characters" in r.text and "U+000D" in r.text


def test_ids_out_of_range_are_404(live):
    schema = httpx.get(live.url + "/openapi.json").json()
    routes = [(m.upper(), path) for path, ops in schema["paths"].items() for m in ops
              if "{" in path and path.startswith("/api/")]  # the ids (/s/{slug}, /p/{token} are texts)
    assert len(routes) >= 8
    with live.api() as c:
        for huge in ("99999999999999999999", "-99999999999999999999", "9223372036854775808"):
            for method, path in routes:
                url = re.sub(r"\{[^}]+\}", huge, path).replace("{name}", "fig5")
                if "figures" in path:
                    url = path.replace("{study_id}", huge).replace("{name}", "fig5").replace("{fmt}", "png")
                r = c.request(method, url, json={} if method == "POST" else None)
                assert r.status_code == 404, f"{method} {url}: {r.status_code} {r.text[:100]}"


def test_health_describes_the_store(live):
    h = httpx.get(live.url + "/api/health").json()
    assert h["status"] == "ok" and h["store"]["state"] == "ok" and h["store"]["reasons"] == []
    if live.rt.store.shared:  # the data folder holds no data: the PostgreSQL server's disk is its own
        assert h["store"]["free_mb"] is None and h["store"]["min_free_mb"] == 0
    else:
        assert h["store"]["free_mb"] > h["store"]["min_free_mb"] >= 0

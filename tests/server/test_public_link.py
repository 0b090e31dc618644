"""Issue 16, acceptance 2 against the real server: 12 visitors enrolling at once through the
public link get each of the 6 block orders twice (the balanced count stays transactional), a
burst of 100 visits from one client within a second is refused past the limit with 429; and
the link's resume rules (cookie, panel ID), its input bounds and the closed link."""

from __future__ import annotations

import asyncio
import collections
import time

import httpx

from server.settings import Settings
from tests.server.conftest import ADMIN
from server.devtools.loopback import free_port, running_app

ONLINE = {"trials_per_condition": 1, "practice_trials": 0, "trial_steps": 30, "ordering": "balanced",
          "consent": {"text": "Information. Questions: quadrotor-study@uni-lab.de.", "checkbox": "I agree."},
          "panel": {"params": ["PROLIFIC_PID", "STUDY_ID"], "id_param": "PROLIFIC_PID"}}


def _server(tmp_path, **kw):
    settings = Settings.build(environ={}, data_dir=tmp_path, port=free_port(), admin_token=ADMIN,
                              trials_per_condition=1, expert_trials=1, trial_steps=30, expert_demos=3, **kw)
    return settings, running_app(settings)


def _study(api: httpx.Client, name: str) -> tuple[dict, str, str]:
    s = api.post("/api/studies", json={"name": name, "overrides": ONLINE}).json()
    link = api.post(f"/api/studies/{s['id']}/link", json={"open": True}).json()
    info = httpx.get(f"{link['url']}/info").json()
    return s, link["url"], info["consent"]["digest"]


def test_twelve_concurrent_visitors_get_each_order_twice_and_a_burst_is_refused(tmp_path):
    settings, app = _server(tmp_path)
    base = f"http://127.0.0.1:{settings.port}"
    with app as rt, httpx.Client(base_url=base, headers={"Authorization": f"Bearer {ADMIN}"}) as api:
        study, link, digest = _study(api, "balanced-online")

        async def visit(i: int) -> dict:
            async with httpx.AsyncClient() as c:  # a browser each: its own cookie jar
                page = await c.get(f"{link}?PROLIFIC_PID=p{i}&STUDY_ID=s")
                assert page.status_code == 200 and "study.js" in page.text
                r = await c.post(f"{link}/enroll", json={"consent_digest": digest,
                                                         "panel": {"PROLIFIC_PID": f"p{i}", "STUDY_ID": "s"}})
                assert r.status_code == 200, r.text
                return r.json()

        async def all_at_once():
            return await asyncio.gather(*(visit(i) for i in range(12)))

        enrolled = asyncio.run(all_at_once())
        assert len({e["url"] for e in enrolled}) == 12 and not any(e["resumed"] for e in enrolled)
        people = api.get(f"/api/studies/{study['id']}/participants").json()
        orders = collections.Counter(tuple(p["order"]) for p in people)
        assert len(orders) == 6 and set(orders.values()) == {2}, orders
        assert sorted(p["external_id"] for p in people) == sorted(f"p{i}" for i in range(12))
        assert sorted(p["enrollment_index"] for p in people) == list(range(12))

        # One client, 100 visits within a second: refused past the burst with 429 and Retry-After.
        rt.visits = type(rt.visits)(settings.link_burst, settings.link_per_s)  # a fresh budget for the burst
        t0 = time.monotonic()
        with httpx.Client() as c:
            codes = [c.get(link) for _ in range(100)]
        took = time.monotonic() - t0
        ok = sum(r.status_code == 200 for r in codes)
        refused = [r for r in codes if r.status_code == 429]
        let_in = settings.link_burst + settings.link_per_s * took + 1  # the burst, and what refilled meanwhile
        assert took < 3 and settings.link_burst <= ok <= let_in and len(refused) == 100 - ok, (ok, took)
        assert refused[0].headers["Retry-After"].isdigit()
        assert codes[-1].status_code == 429 and codes[0].status_code == 200


def test_resume_by_cookie_and_panel_id_and_the_bounds(tmp_path):
    settings, app = _server(tmp_path, link_burst=1000)
    base = f"http://127.0.0.1:{settings.port}"
    with app, httpx.Client(base_url=base, headers={"Authorization": f"Bearer {ADMIN}"}) as api:
        study, link, digest = _study(api, "resume-online")
        with httpx.Client() as c:
            r = c.post(f"{link}/enroll", json={"consent_digest": digest, "panel": {"PROLIFIC_PID": "abc"}})
            first = r.json()["url"]
            assert r.cookies.get(f"hsc_p{study['id']}") == first.rsplit("/", 1)[1]
            again = c.get(link)  # the same browser: its cookie resumes
            assert again.status_code == 303 and again.headers["location"] == first
        with httpx.Client() as c:  # another browser, the same PID
            again = c.get(f"{link}?PROLIFIC_PID=abc")
            assert again.status_code == 303 and again.headers["location"] == first
            r = c.post(f"{link}/enroll", json={"consent_digest": digest, "panel": {"PROLIFIC_PID": "abc"}})
            assert r.json() == {"url": first, "resumed": True}
        with httpx.Client() as c:
            assert c.post(f"{link}/enroll", json={"consent_digest": "0" * 64}).status_code == 409  # another text
            assert c.post(f"{link}/enroll", json={"consent_digest": digest,
                                                  "panel": {"PROLIFIC_PID": "x" * 201}}).status_code == 422
            assert c.post(f"{link}/enroll", json={"consent_digest": digest, "extra": 1}).status_code == 422
            assert c.get(f"{base}/s/no-such-link").status_code == 404
        api.post(f"/api/studies/{study['id']}/link", json={"open": False})
        with httpx.Client() as c:
            assert c.get(link).status_code == 403  # closed: nobody new
            assert c.post(f"{link}/enroll", json={"consent_digest": digest}).status_code == 403
            assert c.get(f"{link}?PROLIFIC_PID=abc").status_code == 303  # those enrolled still resume
        assert len(api.get(f"/api/studies/{study['id']}/participants").json()) == 1


def test_nothing_runs_for_a_participant_who_has_not_consented(tmp_path):
    import json

    from websockets.asyncio.client import connect

    settings, app = _server(tmp_path)
    base = f"http://127.0.0.1:{settings.port}"
    with app, httpx.Client(base_url=base, headers={"Authorization": f"Bearer {ADMIN}"}) as api:
        study, _, digest = _study(api, "lab-consent")
        p = api.post(f"/api/studies/{study['id']}/participants", json={}).json()

        async def first_message():
            async with connect(f"ws://127.0.0.1:{settings.port}/ws/participant/{p['token']}") as ws:
                msg = json.loads(await ws.recv())
                if msg["type"] == "error":
                    await ws.wait_closed()
                return msg, ws.close_code

        msg, code = asyncio.run(first_message())
        assert msg["code"] == "consent_required" and code == 4403
        assert "study.js" in httpx.get(f"{base}/p/{p['token']}").text  # the page asks first
        r = httpx.post(f"{base}/p/{p['token']}/consent", json={"agree": True, "consent_digest": digest})
        assert r.json() == {"url": f"/p/{p['token']}"}
        assert "main.js" in httpx.get(f"{base}/p/{p['token']}").text
        msg, _ = asyncio.run(first_message())
        assert msg["type"] == "hello"

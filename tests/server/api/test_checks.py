"""The study's self-checks over the real server: preflight (acceptance 2: the placeholder code,
the consent saying 3 trials, the public link refused while a problem remains) and progress."""

from __future__ import annotations

import httpx

from studies.protocol import load
from tests.studies.test_preflight import CONTACT


def online(c, name: str, **overrides) -> dict:
    r = c.post("/api/studies", json={"name": name, "protocol": "online", "seed": 11, "overrides": overrides})
    assert r.status_code == 201, r.text
    return r.json()


def fixed_pages() -> dict:
    consent = load("online").to_dict()["consent"]
    consent["text"] = consent["text"].replace(
        "- Questions about the study, or to have your data deleted: write to CHANGE-ME (your e-mail address).", CONTACT)
    return {"consent": consent, "completion": {"code": "C7A1B2", "text": "Thank you."}}


def test_preflight_lists_the_placeholder_and_the_link_stays_closed(live):
    with live.api() as c:
        s = online(c, "preflight-online", trials_per_condition=1)
        r = c.get(f"/api/studies/{s['id']}/preflight")
        assert r.status_code == 200
        res = r.json()
        codes = [p for p in res["problems"] if p["key"] == "completion.code"]
        assert len(codes) == 1 and "'CHANGE-ME'" in codes[0]["message"]
        assert "you fly 3 short trials" in res["texts"]["consent"]["text"] and res["numbers"]["trials"] == 3
        assert res["texts"]["completion"]["code"] == "CHANGE-ME"

        r = c.post(f"/api/studies/{s['id']}/link", json={"open": True})
        assert r.status_code == 409
        body = r.json()
        assert body["problems"] == res["problems"]
        assert body["detail"].startswith("the public link cannot open while the preflight finds 3 problems: ")
        assert "completion.code still holds the placeholder 'CHANGE-ME'" in body["detail"]
        (row,) = [x for x in c.get("/api/studies").json() if x["id"] == s["id"]]
        assert row["link"]["open"] is False and row["link"]["url"] is None  # nothing was opened
        assert c.post(f"/api/studies/{s['id']}/link", json={"open": False}).status_code == 200  # closing is fine
        assert c.get("/api/studies/999999/preflight").status_code == 404


def test_a_study_from_fixed_texts_opens_and_shows_the_plan_s_numbers(live):
    with live.api() as c:
        pre = c.post("/api/preflight", json={"protocol": "online", "overrides": {"trials_per_condition": 1,
                                                                                    **fixed_pages()}})
        assert pre.status_code == 200 and pre.json()["problems"] == []
        s = online(c, "preflight-fixed", trials_per_condition=1, **fixed_pages())
        r = c.post(f"/api/studies/{s['id']}/link", json={"open": True})
        assert r.status_code == 200, r.text
        info = httpx.get(f"{r.json()['url']}/info").json()
        assert "you fly 3 short trials (10 s each) in 3 blocks" in info["consent"]["text"]
        assert c.get(f"/api/studies/{s['id']}/preflight").json()["texts"]["consent"]["text"] == info["consent"]["text"]
        # The digest the page sends back is that of the text shown: enrolling works with it.
        enrolled = httpx.post(f"{r.json()['url']}/enroll", json={"consent_digest": info["consent"]["digest"],
                                                                  "panel": {"PROLIFIC_PID": "pf-1"}})
        assert enrolled.status_code == 200, enrolled.text
        assert c.post("/api/preflight", json={"protocol": "nope"}).status_code == 422
        bad = c.post("/api/preflight", json={"protocol": "online", "overrides": {"consent": {"text": "{trails}",
                                                                                              "checkbox": "ok"}}})
        assert bad.status_code == 422 and "{trails}" in bad.json()["detail"]


def test_progress_counts_and_the_next_order_is_what_enrolling_gives(live):
    with live.api() as c:
        s = online(c, "progress-online", trials_per_condition=1, target_participants=12)
        sid = s["id"]
        people = [live.enroll(sid) for _ in range(7)]
        live.enroll(sid, role="pilot")
        c.post(f"/api/participants/{people[0]['id']}/withdraw", json={"reason": "test"})
        r = c.get(f"/api/studies/{sid}/progress")
        assert r.status_code == 200
        p = r.json()
        assert (p["target"], p["target_per_order"], p["completed"], p["remaining"]) == (12, 2.0, 0, 12)
        assert p["by_status"]["withdrawn"] == 1 and p["by_status"]["enrolled"] == 6
        assert sum(p["by_status"].values()) == 7 and p["other_roles"] == {"pilot": 1}
        assert len(p["by_order"]) == 6 and sum(o["active"] for o in p["by_order"]) == 6
        listed = [x for x in c.get(f"/api/studies/{sid}/participants").json() if x["role"] == "novice"]
        active = [tuple(x["order"]) for x in listed if x["status"] != "withdrawn"]
        assert {tuple(o["order"]): o["active"] for o in p["by_order"]} == {o: active.count(o) for o in
                                                                           {tuple(o["order"]) for o in p["by_order"]}}
        assert p["next"]["enrollment_index"] == 7
        nxt = live.enroll(sid)
        assert nxt["order"] == p["next"]["order"] and nxt["enrollment_index"] == 7
        assert c.get("/api/studies/999999/progress").status_code == 404


def test_a_copy_takes_the_study_s_protocol_with_edited_texts(live):
    """copy_of: the texts change without a protocol file; everything else is the copied study's."""
    with live.api() as c:
        s = online(c, "copy-source", trials_per_condition=2, target_participants=6)
        body = {"copy_of": s["id"], "overrides": fixed_pages()}
        assert c.post("/api/preflight", json=body).json()["problems"] == []
        r = c.post("/api/studies", json={"name": "copy-fixed", **body})
        assert r.status_code == 201, r.text
        copy = r.json()["protocol"]
        assert copy["consent"]["text"] == fixed_pages()["consent"]["text"]
        assert {k: v for k, v in copy.items() if k not in ("consent", "completion")} == \
            {k: v for k, v in s["protocol"].items() if k not in ("consent", "completion")}
        assert c.post("/api/studies", json={"name": "copy-none", "copy_of": 999999}).status_code == 404

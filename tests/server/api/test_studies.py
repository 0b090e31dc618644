"""The study-manager routes of server/api/studies.py against a real server."""

from __future__ import annotations

from studies import protocol as protocols


def test_protocols_are_the_shipped_files(live):
    with live.api() as c:
        names = [p["name"] for p in c.get("/api/protocols").json()]
    assert names == [protocols.load(n).name for n in protocols.available()] and "paper" in names


def test_withdraw(live):
    study = live.study("withdrawing")
    p = live.enroll(study["id"])
    with live.api() as c:
        r = c.post(f"/api/participants/{p['id']}/withdraw", json={"reason": "asked to stop"})
        assert r.status_code == 200 and r.json()["withdrawn_reason"] == "asked to stop"
        assert c.post("/api/participants/999999/withdraw", json={}).status_code == 404
        assert c.post(f"/api/participants/{p['id']}/withdraw", json={"reason": "x" * 501}).status_code == 422


def test_export_analysis_and_figures_of_an_empty_study(live):
    study = live.study("empty")
    sid = study["id"]
    with live.api() as c:
        r = c.get(f"/api/studies/{sid}/export?format=csv")
        assert r.status_code == 200 and r.text.splitlines()[0].startswith("trial_id")
        assert "attachment" in r.headers["content-disposition"]
        assert c.get(f"/api/studies/{sid}/export?format=xml").status_code == 422
        assert c.get(f"/api/studies/{sid}/export?format=json").json() == []
        assert c.get(f"/api/studies/{sid}/figures/fig5.png").status_code == 409  # no trials: nothing to plot
        assert c.get(f"/api/studies/{sid}/figures/fig9.png").status_code == 404
        assert c.get("/api/studies/999999/analysis").status_code == 404
        expert = c.get(f"/api/studies/{sid}/expert").json()
        assert len(expert["current"]["w"]) == 8
        r = c.post(f"/api/studies/{sid}/expert/fit", json={"method": "kkt"})
        assert r.status_code == 422 and "expert" in r.text  # no expert trials to fit from


def test_enrolling_after_a_deletion_takes_a_new_index(live):
    """Enroll three, delete the first, enroll again: 201 (was a 500 on the unique index), and no
    index is given twice - not the deleted one's, not one in use."""
    study = live.study("delete-then-enroll")
    first, *others = [live.enroll(study["id"]) for _ in range(3)]
    with live.api() as c:
        assert c.delete(f"/api/participants/{first['id']}").status_code == 200
        r = c.post(f"/api/studies/{study['id']}/participants", json={"role": "novice"})
        assert r.status_code == 201, r.text
        again = c.post(f"/api/studies/{study['id']}/participants", json={"role": "novice"}).json()
        last = c.delete(f"/api/participants/{again['id']}")  # the newest deleted: its index is not reused either
        assert last.status_code == 200
        newest = c.post(f"/api/studies/{study['id']}/participants", json={"role": "novice"}).json()
        listed = c.get(f"/api/studies/{study['id']}/participants").json()
    indexes = [p["enrollment_index"] for p in listed]
    assert sorted(indexes) == [1, 2, 3, 5] and newest["enrollment_index"] == 5


def test_codebook_names_every_exported_column(live):
    """GET /api/codebook: each table's columns are exactly the export's, in order (CSV header
    and JSON keys), each with a type and a meaning."""
    study = live.study("codebook")
    with live.api() as c:
        r = c.get("/api/codebook")
        assert r.status_code == 200
        book = {t["name"]: t["columns"] for t in r.json()["tables"]}
        assert list(book) == ["trials", "ticks", "questionnaires", "participants"]
        live.enroll(study["id"])
        for table, columns in book.items():
            header = c.get(f"/api/studies/{study['id']}/export?format=csv&table={table}").text.splitlines()[0]
            assert header.split(",") == [col["name"] for col in columns]
            assert all(col["type"] and col["description"] for col in columns)
        (person,) = c.get(f"/api/studies/{study['id']}/export?format=json&table=participants").json()
        assert list(person) == [col["name"] for col in book["participants"]]
        assert person["created_at"].endswith("Z") and "T" in person["created_at"]  # ISO 8601 UTC
        assert c.get("/api/codebook", headers={"Authorization": "Bearer wrong-token-0123456789"}).status_code == 401

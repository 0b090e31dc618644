"""Issue 13, acceptance 3: the paper protocol's practice block runs first, every practice card
and HUD says "Practice", the exported trial table marks those trials practice = true, and
`hsc analyze` leaves them out.

The study takes the paper protocol's own practice length (3; only the block sizes are made
short here). Nothing is flown: every trial ends with "Time is up", which is checked too.
"""

from __future__ import annotations

import csv
import io
import json

import pytest
from web_flow import completed_trial, open_and_pass_press_step, shot, wait_for

from core.plant import PlantParams
from server.cli import main
from studies.protocol import load

pytestmark = [pytest.mark.slow, pytest.mark.browser]

PX_PER_M = PlantParams().g / 9.81


def test_practice_block_first_labelled_exported_and_left_out(live_server, probe, capsys):
    srv, page = live_server, probe.page
    practice = load("paper").practice_trials
    assert practice == 3
    r = srv.api.post("/api/studies", json={"name": "practice", "protocol": "paper", "seed": 4, "overrides": {
        "trials_per_condition": 1, "trial_steps": 30, "countdown": 0.3}})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    part = srv.enroll(sid)
    open_and_pass_press_step(probe, part["url"], "keyboard")
    total = practice + 3
    for i in range(total):
        is_practice = i < practice
        trial = probe.messages("trial")[-1]["trial"]
        assert trial["index"] == i and (trial["condition"] == "practice") == is_practice
        card = page.inner_text("#panel")
        title = page.inner_text("#panel-title")
        top = page.inner_text("#progress")
        if is_practice:
            assert title == top == f"Practice {i + 1} of {practice}"
            assert "Practice — not scored" in card and "A new block begins." not in card
        else:
            assert title == top == f"Trial {i - practice + 1} of 3"
            assert "Practice" not in card
            assert "A new block begins." in card  # one trial per condition block here
        if i == 0:
            shot(page, "card_practice")
        page.keyboard.press("Enter")
        if i == 0:
            wait_for(page, "window.hsc.renderer.banner !== null")
            shot(page, "countdown")
        wait_for(page, "document.getElementById('hud').textContent.includes('Time left')", timeout=10)
        hud = page.inner_text("#hud")
        assert ("Practice — not scored" in hud) == is_practice, hud
        if i == 0:
            shot(page, "running_practice")
        probe.wait_screen("feedback", timeout=15)
        text = page.inner_text("#panel")
        assert ("Practice — not scored" in text) == is_practice
        last = srv.ticks(completed_trial(srv, sid, part["id"], i)["id"])[-1]["x_next"]
        assert page.get_attribute(".big-result", "data-result") == "time"
        assert "Time is up" in text and "after 1.0 s" in text
        assert f"still {last[1] / PX_PER_M:.1f} m above the ground" in text
        page.wait_for_selector("#panel-action:not([disabled])", state="visible", timeout=5000)
        if i == 0:
            shot(page, "feedback_time")
        page.keyboard.press("Enter")
        probe.wait_screen("done" if i == total - 1 else "ready")
    assert page.inner_text("#progress") == "All 3 trials complete"
    assert "You completed all 3 trials." in page.inner_text("#panel")
    shot(page, "done")

    # The export: one row per trial, the practice ones first and marked.
    r = srv.api.get(f"/api/studies/{sid}/export", params={"format": "csv"})
    rows = [row for row in csv.DictReader(io.StringIO(r.text)) if row["participant_id"] == str(part["id"])]
    rows.sort(key=lambda row: int(row["trial_index"]))
    assert [row["practice"] for row in rows] == ["True"] * practice + ["False"] * 3
    assert [row["condition"] for row in rows[:practice]] == ["practice"] * practice
    assert {row["block"] for row in rows[:practice]} == {"-1"}
    assert all(row["status"] == "completed" for row in rows)

    # `hsc analyze` on the live store: the three scored trials, no practice condition.
    capsys.readouterr()
    store = ["--database", srv.database_url] if srv.database_url else ["--data", str(srv.data_dir)]
    assert main(["analyze", *store, "--study", str(sid), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["study"]["completed_trials"] == 3 and res["study"]["participants"] == 1
    assert set(res["conditions"]) == {"manual", "mda", "hybrid"}
    rest = srv.api.get(f"/api/studies/{sid}/analysis").json()
    assert rest["study"] == res["study"] and set(rest["conditions"]) == set(res["conditions"])

"""Issue 22, acceptance 3: the first dry run of the online study works.

Three ``hsc bot`` participants play a study made from the shipped ``online`` protocol over the
real server and socket (each agrees to the consent page first, as a participant would); they
answer every TLX slider at its middle, so the raw TLX has no variance. The analysis answers
200 with the J_ratio rm-ANOVA, and the TLX part says why it has no F (it raised KeyError: 'F'
for the whole analysis before); ``hsc analyze`` prints the same.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import time

import pytest

from server.bot import play
from server.cli import main as hsc

pytestmark = pytest.mark.slow


def statuses(api, sid: int, want: set[str], timeout: float = 10.0) -> set[str]:
    """The participants' statuses once they are ``want`` (the end screen's time is committed by
    the tick writer, within its flush interval of the bot's last message), or as they are at the timeout."""
    deadline = time.monotonic() + timeout
    while True:
        found = {p["status"] for p in api.get(f"/api/studies/{sid}/participants").json()}
        if found == want or time.monotonic() > deadline:
            return found
        time.sleep(0.05)


def test_bot_dry_run_of_the_online_protocol(live):
    with live.api() as api:
        r = api.post("/api/studies", json={"name": "dry-run", "protocol": "online", "seed": 3, "overrides": {
            "trials_per_condition": 1, "practice_trials": 1, "trial_steps": 45, "countdown": 0.0}})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        people = [api.post(f"/api/studies/{sid}/participants", json={}).json() for _ in range(3)]

        async def bots():
            return await asyncio.gather(*(play(live.url, p["token"], skill=s, seed=i, keep_states=False)
                                          for i, (p, s) in enumerate(zip(people, (0.2, 0.5, 0.8)))))

        results = asyncio.run(bots())
        assert all(res.done for res in results), [res.errors for res in results]
        assert all(len(res.trials) == 4 for res in results)
        assert statuses(api, sid, {"completed"}) == {"completed"}

        r = api.get(f"/api/studies/{sid}/analysis")
        assert r.status_code == 200, r.text
        res = r.json()
    rm = res["rm_anova"]
    assert rm["n_participants"] == 3 and (rm["df_condition"], rm["df_error"]) == (2, 4) and rm["F"] is not None
    assert res["one_way_anova"]["df_between"] == 2
    tlx = res["tlx_rm_anova"]
    assert "F" not in tlx
    assert tlx["error"] == ("every raw TLX score is alike (50 for every participant and condition): there is no "
                            "variance to test")
    assert {c: v["mean"] for c, v in tlx["conditions"].items()} == {"hybrid": 50.0, "manual": 50.0, "mda": 50.0}
    assert res["sentences"]  # the sentences are still there

    settings = live.rt.settings
    where = ["--database", settings.database_url] if settings.database_url else ["--data", str(settings.data_dir)]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert hsc(["analyze", *where, "--study", str(sid)]) == 0
    text = out.getvalue()
    assert "repeated-measures ANOVA, participant means" in text and "F(2, 4)" in text
    assert "raw NASA-TLX: every raw TLX score is alike" in text


def test_a_pilot_previews_the_whole_flow_and_is_completed(live):
    """The dashboard's preview is a pilot: consent page, questionnaires and end screen as a
    novice sees them; stored as a pilot, counted apart, left out of the analysis; completed."""
    with live.api() as api:
        r = api.post("/api/studies", json={"name": "pilot-preview", "protocol": "online", "seed": 5, "overrides": {
            "trials_per_condition": 1, "practice_trials": 0, "trial_steps": 30, "countdown": 0.0}})
        sid = r.json()["id"]
        pilot = api.post(f"/api/studies/{sid}/participants", json={"role": "pilot"}).json()
        seen: list[dict] = []
        res = asyncio.run(play(live.url, pilot["token"], skill=0.5, seed=9, keep_states=False, on_message=seen.append))
        assert res.done
        asked = [m["questionnaire"]["id"] for m in seen if m["type"] == "questionnaire"]
        assert asked == ["tlx", "tlx", "tlx", "end"]
        (done,) = [m for m in seen if m["type"] == "done"]
        assert done["completion"]["code"] == "CHANGE-ME"  # the end screen as a novice gets it
        assert statuses(api, sid, {"completed"}) == {"completed"}
        (p,) = api.get(f"/api/studies/{sid}/participants").json()
        assert p["role"] == "pilot" and p["consented_at"] is not None
        analysis = api.get(f"/api/studies/{sid}/analysis").json()
        assert analysis["study"]["participants"] == 0  # not analysed
        progress = api.get(f"/api/studies/{sid}/progress").json()
        assert progress["other_roles"] == {"pilot": 1} and sum(progress["by_status"].values()) == 0
        roles = {row["role"] for row in api.get(f"/api/studies/{sid}/export",
                                                params={"format": "json", "table": "questionnaires"}).json()}
        assert roles == {"pilot"}

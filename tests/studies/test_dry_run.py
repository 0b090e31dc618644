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

import pytest

from server.bot import play
from server.cli import main as hsc

pytestmark = pytest.mark.slow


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
        statuses = {p["status"] for p in api.get(f"/api/studies/{sid}/participants").json()}
        assert statuses == {"completed"}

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

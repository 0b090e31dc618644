"""A bug in one of a session's own tasks (here: building a trial's arbiter while the trial is
announced) ends that session loudly - the error logged with its traceback, the page told
``internal_error`` and closed with 1011 (a reconnect resumes) - instead of leaving the
participant waiting for a trial that never comes with nothing in the log."""

from __future__ import annotations

import asyncio
import logging

from studies_live import serve

from server.bot import play
from studies import conditions

NAME = "broken"


def _build(plant, expert, params):
    raise RuntimeError("this condition's arbiter cannot be built (the test's bug)")


BROKEN = conditions.Condition(
    name=NAME, label="broken on purpose", phrase="a broken arbiter", colour=(0, 0, 0), colour_name="black",
    indicator={"indicator": False, "summary": "No indicator."}, build=_build)


def test_a_failing_session_task_is_logged_and_closes_the_session(tmp_path, caplog):
    caplog.set_level(logging.ERROR, logger="hsc.session")
    with conditions.registered(BROKEN), serve(tmp_path) as live, live.api() as api:
        r = api.post("/api/studies", json={"name": "broken", "protocol": "paper", "seed": 3, "overrides": {
            "conditions": [NAME], "trials_per_condition": 1, "trial_steps": 30, "countdown": 0,
            "practice_trials": 0}})
        assert r.status_code == 201, r.text
        token = api.post(f"/api/studies/{r.json()['id']}/participants", json={}).json()["token"]
        res = asyncio.run(asyncio.wait_for(play(live.url, token, skill=0.5, seed=1, keep_states=False), 60))
    assert not res.done and res.trials == []
    assert [e.get("code") for e in res.errors] == ["internal_error"], res.errors
    assert res.close_code == 1011
    failures = [rec for rec in caplog.records if rec.name == "hsc.session" and rec.exc_info]
    assert failures and "cannot be built" in str(failures[0].exc_info[1]), [rec.getMessage() for rec in caplog.records]

"""The runtime on a real data folder (SQLite in tmp_path), without a server: the default
study, the experimenter token, study loading and its cache, what a session is handed."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from server.admin_token import hash_token
from server.runtime import Runtime
from server.session.context import SessionContext
from server.settings import Settings
from studies.protocol import ProtocolError

TOKEN = "experimenter-token-0123456789"


def settings(folder) -> Settings:
    return Settings.build(environ={}, data_dir=folder, admin_token=TOKEN, expert_demos=3)


@pytest.fixture
def rt(tmp_path):
    runtime = Runtime(settings(tmp_path))
    yield runtime
    asyncio.run(runtime.stop())


def test_the_default_study_is_created_once(tmp_path):
    first = Runtime(settings(tmp_path))
    sid = first.default_study_id
    asyncio.run(first.stop())
    again = Runtime(settings(tmp_path))
    try:
        assert again.default_study_id == sid
        defaults = [s for s in again.store.list_studies() if s.get("is_default")]
        assert [s["id"] for s in defaults] == [sid]
    finally:
        asyncio.run(again.stop())


def test_the_default_study_is_the_shipped_protocol_unless_overridden(tmp_path):
    """Settings hold no second copy of the default protocol: without overrides the default study
    is studies/paper.toml's (read here by hand); an override changes that value only."""
    import tomllib
    from pathlib import Path

    paper = tomllib.loads((Path(__file__).parents[2] / "studies" / "paper.toml").read_text())
    keys = ("trials_per_condition", "trial_steps", "countdown", "expert_trials")
    assert settings(tmp_path).trials_per_condition is None
    for folder, over, want in ((tmp_path / "a", {}, {k: paper[k] for k in keys}),
                               (tmp_path / "b", {"trials_per_condition": 2, "countdown": 0.5, "expert_trials": 2},
                                {**{k: paper[k] for k in keys}, "trials_per_condition": 2, "countdown": 0.5,
                                 "expert_trials": 2})):
        rt = Runtime(Settings.build(environ={}, data_dir=folder, admin_token=TOKEN, expert_demos=3, **over))
        try:
            proto = rt.store.get_study(rt.default_study_id)["protocol"]
            assert {k: proto[k] for k in keys} == want
        finally:
            asyncio.run(rt.stop())


def test_only_the_experimenter_token_opens(rt):
    participant = rt.enroll(rt.default_study_id)
    assert rt.check_admin(TOKEN)
    assert not rt.check_admin(TOKEN + "x") and not rt.check_admin("") and not rt.check_admin(None)
    assert not rt.check_admin(participant["token"])
    assert rt.store.get_config("admin_token_sha256") == hash_token(TOKEN)  # the hash, never the token


def test_a_study_is_loaded_once_until_forgotten(rt):
    sid = rt.default_study_id
    loaded = rt.study(sid)
    assert rt.study(sid) is loaded
    assert loaded.id == sid and loaded.protocol.trial_steps == rt.store.get_study(sid)["protocol"]["trial_steps"]
    rt.forget_study(sid)
    assert rt.study(sid) is not loaded


def test_create_study_validates_and_reuses_the_default_expert(rt):
    made = rt.create_study("pilot", {"trials_per_condition": 2}, seed=5)
    stored = rt.store.get_study(made["id"])
    assert stored["protocol"]["trials_per_condition"] == 2 and stored["seed"] == 5
    assert stored["expert"] == rt.store.get_study(rt.default_study_id)["expert"]
    with pytest.raises(ProtocolError, match="no_such_key"):
        rt.create_study("bad", {"no_such_key": 1})
    with pytest.raises(ValueError):
        rt.create_study("bad expert", {}, expert={"K": [[1.0]]})
    assert [s["name"] for s in rt.store.list_studies()].count("bad") == 0


def test_links_and_the_session_view(rt):
    assert rt.participant_url("abc", "https://lab.example/") == "https://lab.example/p/abc"
    assert rt.participant_url("abc").endswith("/p/abc")
    ctx = rt.session_context()
    assert isinstance(ctx, SessionContext)
    assert {f.name for f in dataclasses.fields(ctx)} == {
        "settings", "store", "writer", "health", "clock", "lateness", "live", "study", "monitor"}
    assert ctx.store is rt.store and ctx.live is rt.sessions and ctx.study(rt.default_study_id) is rt.study(
        rt.default_study_id)


def test_withdraw_marks_the_participant(tmp_path):
    async def scenario():
        rt = Runtime(settings(tmp_path))
        rt.start()  # withdrawing waits for the writer to store what a live session wrote
        try:
            p = rt.enroll(rt.default_study_id)
            out = await rt.withdraw(p["id"], "asked to stop")
            return out, rt.store.get_participant(p["id"])
        finally:
            await rt.stop()

    out, stored = asyncio.run(scenario())
    assert out["withdrawn_at"] is not None and out["withdrawn_reason"] == "asked to stop"
    assert stored["withdrawn_at"] == out["withdrawn_at"]

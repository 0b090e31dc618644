"""Acceptance 1: the disk fills up under 8 running sessions (a real tmpfs, filled to the last byte).

Every trial a participant was told had ended is completed in the store once space returns; no
tick is stored under a trial other than its own (k-continuity, and each tick equals the state
its own session streamed); every session gets an error frame within 5 s of the disk filling
and resumes within 5 s of space returning; ``/api/health`` says degraded while writes fail and
ok after. A second test: free space under the floor stops new trials, not running ones.

Where mounting is impossible (not root), SQLite's SQLITE_FULL is injected on the writer's
connection instead (``PRAGMA max_page_count``), and the floor is raised above the free space.
"""

from __future__ import annotations

import asyncio
import threading
import time

import httpx
import pytest

from server.settings import Settings
from server.devtools.loopback import free_port, running_app
from tests.support import SmallDisk, checkpoint_wal

from reliability_helpers import (ADMIN, Timed, check_ticks_are_their_trials, on_server_loop, study_and_people,
                                 timed_play, trial_rows)

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
SESSIONS = 8
ERRORS = ("saving_failed", "storage_unavailable")


@pytest.fixture
def disk(tmp_path):
    d = SmallDisk.mount(tmp_path / "disk", 32)
    yield d
    if d is not None:
        d.umount()


def settings_on(folder, **kw) -> Settings:
    return Settings.build(environ={}, data_dir=folder, port=free_port(), admin_token=ADMIN, expert_demos=3,
                          min_free_mb=4, space_check_interval=0.25, **kw)


def health(url: str) -> dict:
    return httpx.get(url + "/api/health", timeout=10).json()


def play_all(url: str, people: list[dict]) -> tuple[list[Timed], threading.Thread]:
    runs = [Timed() for _ in people]

    async def everyone():
        await asyncio.gather(*(timed_play(url, p["token"], r) for p, r in zip(people, runs)))

    t = threading.Thread(target=lambda: asyncio.run(everyone()), daemon=True)
    t.start()
    return runs, t


def wait_for(cond, timeout: float, what: str) -> float:
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, f"{what}: not within {timeout} s"
        time.sleep(0.05)
    return time.monotonic() - t0


def test_disk_full_under_8_sessions(disk, tmp_path):
    folder = disk.path if disk else tmp_path / "data"
    s = settings_on(folder)
    with running_app(s) as rt:
        url = f"http://127.0.0.1:{s.port}"
        _, people = study_and_people(url, "disk", SESSIONS, conditions=["manual", "mda"], trials_per_condition=3,
                                     trial_steps=45)  # 1.5 s trials
        runs, players = play_all(url, people)
        wait_for(lambda: all(len(r.ended()) >= 1 for r in runs), 30, "every session ended a trial")

        conn = None
        if disk is not None:
            checkpoint_wal(s.db_path)  # the next commits must grow the WAL: on a full disk they fail
            disk.fill()
        else:  # no tmpfs: SQLITE_FULL from SQLite itself, on the writer's connection
            conn = on_server_loop(rt, lambda: rt.writer.call(lambda conn: conn))
            conn.execute(f"PRAGMA max_page_count = {conn.execute('PRAGMA page_count').fetchone()[0]}")
        t_full = time.monotonic()
        took = wait_for(lambda: any("writes are failing" in r for r in health(url)["store"]["reasons"]), 5,
                        "/api/health says degraded: writes are failing")
        assert health(url)["status"] == "degraded"
        time.sleep(max(0.0, 4.0 - took))  # every session's trial ends while the disk is full
        if disk is not None:
            disk.free()
        else:
            conn.execute("PRAGMA max_page_count = 4294967294")
        t_free = time.monotonic()
        back = wait_for(lambda: health(url)["status"] == "ok", 5, "/api/health says ok again")
        players.join(timeout=120)
        assert not players.is_alive(), "a session hung"

    told = [(r.first_after(t_full, ("error",)) or float("inf")) - t_full for r in runs]
    resumed = [(r.first_after(t_free, ("trial_end", "trial", "done")) or float("inf")) - t_free for r in runs]
    print(f"degraded after {took:.2f} s, ok {back:.2f} s after space returned; error frames {min(told):.2f}-"
          f"{max(told):.2f} s after the disk filled, resumed {min(resumed):.2f}-{max(resumed):.2f} s after it emptied")
    for i, r in enumerate(runs):
        assert r.result.done, f"session {i} did not finish its protocol: {r.result.errors}"
        errors = [(at, m) for at, m in r.log if m["type"] == "error"]
        assert errors and all(m["code"] in ERRORS for _, m in errors), errors
        first = r.first_after(t_full, ("error",))
        assert first is not None and first - t_full <= 5.0, f"session {i}: no error frame within 5 s"
        resumed = r.first_after(t_free, ("trial_end", "trial", "done"))
        assert resumed is not None and resumed - t_free <= 5.0, f"session {i} did not resume within 5 s"
    # Every trial announced as ended is completed, with the metrics the participant was shown.
    trials = trial_rows(s.db_path)
    for r in runs:
        for t in r.ended():
            assert trials[t["id"]]["status"] == "completed", t["id"]
            assert trials[t["id"]]["metrics"]["j_ratio"] == t["j_ratio"]
    # The trials that ended *while* the disk was full (their last state frame fell after a write
    # had failed and before space returned): each completed once space came back, and announced
    # only then (a participant is never told of an end that was not committed). A session between
    # trials when the disk filled starts none, so not every session has one; most do.
    ended_while_full = {t: r.ended_at().get(t) for r in runs
                        for t, at in r.last_state_at().items() if t_full + took < at < t_free}
    print(f"{len(ended_while_full)} trial(s) ended while the disk was full")
    assert len(ended_while_full) >= SESSIONS // 2, "too few trials ended while the disk was full (the premise)"
    for t, announced in ended_while_full.items():
        assert trials[t]["status"] == "completed", f"trial {t} ended while full but is {trials[t]['status']}"
        assert announced is not None and announced > t_free, f"trial {t} was announced before space returned"
    assert sum(t["status"] == "completed" for t in trials.values()) == SESSIONS * 6
    assert check_ticks_are_their_trials(s.db_path, runs) > SESSIONS * 6 * 30


def test_free_space_below_the_floor_stops_new_trials_only(disk, tmp_path):
    s = settings_on(disk.path if disk else tmp_path / "data")
    with running_app(s) as rt:
        url = f"http://127.0.0.1:{s.port}"
        _, people = study_and_people(url, "floor", 4, conditions=["manual", "mda"], trials_per_condition=2, trial_steps=60)
        runs, players = play_all(url, people)
        wait_for(lambda: all(len(r.ended()) >= 1 for r in runs), 30, "every session ended a trial")
        if disk is not None:
            disk.fill(leave=2 * 2**20)  # 2 MB left, under the 4 MB floor: writes still work
        else:  # no tmpfs: the floor is raised above the free space instead (the check itself is the same)
            floor, rt.health.min_free_bytes = rt.health.min_free_bytes, rt.health.check_space() + 2**30
        t_low = time.monotonic()
        wait_for(lambda: health(url)["status"] == "degraded", 5, "/api/health says degraded")
        reasons = health(url)["store"]["reasons"]
        assert len(reasons) == 1 and "below the floor of" in reasons[0], reasons
        wait_for(lambda: all(any(m.get("code") == "storage_unavailable" for _, m in r.log) for r in runs), 10,
                 "every session was told no new trial starts")
        running_then = {tid for r in runs for tid in r.states_by_trial()}
        time.sleep(1.0)
        started_while_low = {tid for r in runs for tid in r.states_by_trial()} - running_then
        if disk is not None:
            disk.free()
        else:
            rt.health.min_free_bytes = floor
        t_free = time.monotonic()
        wait_for(lambda: health(url)["status"] == "ok", 5, "/api/health says ok again")
        players.join(timeout=120)
        assert not players.is_alive(), "a session hung"
    assert not started_while_low, f"trials {started_while_low} started below the floor"
    for r in runs:
        assert r.result.done and [m["code"] for _, m in r.log if m["type"] == "error"] == ["storage_unavailable"]
        # the trial running when space ran low still ended, and was announced, while it was low
        assert any(t_low < at < t_free for at, m in r.log if m["type"] == "trial_end")
    assert check_ticks_are_their_trials(s.db_path, runs) > 0

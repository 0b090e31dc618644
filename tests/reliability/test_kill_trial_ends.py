"""kill -9 of a real ``hsc serve`` while trials end: 8 sessions whose 1 s trials end together,
killed three times at the moment the first of them is told its trial ended.

After each restart: every trial a participant was told had ended is completed, with the
metrics it was shown; nothing is left running; each trial's ticks are k = 0, 1, ... and its own
session's states (completed ones all of them); an interrupted trial lost at most 0.5 s of the
ticks its client saw; every participant resumes at its first trial without a completed attempt.
"""

from __future__ import annotations

import asyncio
import os
import signal
import threading

import pytest

from server.devtools.loopback import free_port, serve_subprocess

from reliability_helpers import (ADMIN, Timed, check_ticks_are_their_trials, stored_ticks, study_and_people,
                                 timed_play, trial_rows)

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
SESSIONS, KILLS, LOSS_BOUND = 8, 3, 15  # 15 ticks = 0.5 s at 30 Hz


def play_round(url: str, people: list[dict], kill_pid: int | None) -> list[Timed]:
    """Every participant plays until done, or until the server is killed (at the first trial end)."""
    runs = [Timed() for _ in people]
    if kill_pid is not None:
        first = runs[0]

        def on_message(msg: dict, log=first.on_message) -> None:
            log(msg)
            if msg["type"] == "trial_end":
                os.kill(kill_pid, signal.SIGKILL)  # the other sessions' ends are being committed now

        first.on_message = on_message

    async def everyone():
        await asyncio.gather(*(timed_play(url, p["token"], r) for p, r in zip(people, runs)))

    t = threading.Thread(target=lambda: asyncio.run(everyone()), daemon=True)
    t.start()
    t.join(timeout=120)
    assert not t.is_alive(), "a session hung"
    return runs


def test_kill_9_while_trials_end(tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    db = tmp_path / "hsc.sqlite3"
    proc = serve_subprocess(tmp_path, port, ADMIN)
    all_runs: list[Timed] = []
    try:
        _, people = study_and_people(url, "kill", SESSIONS, conditions=["manual", "hybrid"], trials_per_condition=3,
                                     trial_steps=30)
        for kill in range(KILLS + 1):
            completed_before = {p["id"]: {t["idx"] for t in trial_rows(db).values() if t["participant_id"] == p["id"]
                                          and t["status"] == "completed"} for p in people}
            runs = play_round(url, people, proc.pid if kill < KILLS else None)
            all_runs += runs
            for p, r in zip(people, runs):  # resumed at the first index without a completed attempt
                first = next(m["trial"] for _, m in r.log if m["type"] == "trial")
                assert first["index"] == min(set(range(6)) - completed_before[p["id"]]), (p["id"], first)
            if kill == KILLS:
                break
            proc.wait(timeout=10)
            proc = serve_subprocess(tmp_path, port, ADMIN)  # recovery marks running trials interrupted
            losses = check_after_restart(db, all_runs, runs)
            print(f"kill {kill + 1}: {len(losses)} trial(s) interrupted, streamed ticks lost: {losses}")
        for r in runs:
            assert r.result.done, r.result.errors
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    trials = trial_rows(db)
    assert sum(t["status"] == "completed" for t in trials.values()) == SESSIONS * 6
    assert sum(t["end_reason"] == "server restart" for t in trials.values()) >= KILLS  # killed mid-trial each time


def check_after_restart(db, runs: list[Timed], latest: list[Timed]) -> list[int]:
    """The checks of the module docstring; the streamed ticks each trial the kill interrupted lost."""
    trials, ticks = trial_rows(db), stored_ticks(db)
    losses = []
    assert not [t for t in trials.values() if t["status"] == "running"]
    for r in runs:
        for shown in r.ended():
            row = trials[shown["id"]]
            assert row["status"] == "completed" and row["metrics"]["j_ratio"] == shown["j_ratio"], shown["id"]
    for r in latest:
        for tid, states in r.states_by_trial().items():
            if trials[tid]["status"] == "interrupted":
                kept = len(ticks.get(tid, ()))
                lost = max(states) + 1 - kept
                assert lost <= LOSS_BOUND, f"trial {tid}: {lost} streamed ticks lost (> 0.5 s)"
                losses.append(lost)
    check_ticks_are_their_trials(db, runs)
    return losses

"""``hsc serve --workers 2 --database postgresql://…``: what must hold across worker processes.

- 20 rounds of 2-5 simultaneous connections with one token: exactly one hello a round, the
  others refused with 4409 (the kernel spreads the connections over both workers); the
  winner's worker (read from /proc) is either over the rounds: a participant resumes on
  another worker.
- the dashboard's live sessions (GET /api/sessions on either worker) list every worker's sessions;
- kill -9 of one worker while 16 sessions run trials on both: the other worker's sessions stay
  at 30 Hz (no k gap, the rate measured by their clients); the killed worker's participants
  reconnect, land on the survivor, and resume; their trials lost at most 0.5 s of the ticks
  their clients saw; only their trials are interrupted (recovery touches no live worker's).
- 50 concurrent enrollments into a balanced study, spread over both workers: the order counts
  differ by at most 1.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import psycopg
import pytest
from websockets.asyncio.client import connect

from reliability_helpers import AUTH, Timed, study_and_people, timed_play
from worker_procs import Workers

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
LOSS_BOUND = 15  # 0.5 s at 30 Hz


@pytest.fixture
def workers(pg_url, tmp_path):
    w = Workers(pg_url, tmp_path)
    yield w
    w.stop()


def test_one_live_connection_per_token_across_workers(workers):
    _, (person,) = study_and_people(workers.http, "rounds", 1, trials_per_condition=2, trial_steps=60)
    ws = f"ws://127.0.0.1:{workers.port}/ws/participant/{person['token']}"
    rng = np.random.default_rng(15)
    winners = []

    async def one_round(n: int):
        conns = await asyncio.gather(*(connect(ws, compression=None) for _ in range(n)))
        first = await asyncio.gather(*(c.recv() for c in conns))
        kinds = [json.loads(m)["type"] if json.loads(m)["type"] == "hello" else json.loads(m)["code"] for m in first]
        codes = []
        for c, k in zip(conns, kinds):
            if k != "hello":
                await c.wait_closed()
                codes.append(c.close_code)
        # The winner's connection is still open: its worker is the one holding its server end.
        owner = workers.owner(conns[kinds.index("hello")].transport.get_extra_info("sockname")[1]) \
            if "hello" in kinds else None
        for c in conns:
            await c.close()
        return kinds, codes, owner

    for _ in range(20):
        n = int(rng.integers(2, 6))
        kinds, codes, owner = asyncio.run(one_round(n))
        assert kinds.count("hello") == 1 and kinds.count("already_connected") == n - 1, kinds
        assert codes == [4409] * (n - 1), codes
        winners.append(owner)
        deadline = time.monotonic() + 10  # the winner's session has closed and freed the lease
        while person["id"] in workers.lease_holders():
            assert time.monotonic() < deadline, "the lease was not freed"
            time.sleep(0.02)
    print(f"hellos by worker: {dict(Counter(winners))}")
    assert set(winners) == set(workers.pids), "the participant never resumed on the other worker"


def test_kill_9_of_a_worker(workers):
    _, people = study_and_people(workers.http, "kill", 16, conditions=["manual"], trials_per_condition=2, trial_steps=150)
    runs = [Timed() for _ in people]
    loop_done = threading.Event()

    async def everyone():
        await asyncio.gather(*(timed_play(workers.http, p["token"], r, max_trials=1) for p, r in zip(people, runs)))
        loop_done.set()

    t = threading.Thread(target=lambda: asyncio.run(everyone()), daemon=True)
    t.start()
    deadline = time.monotonic() + 30
    while not all(any(m["type"] == "state" and m["k"] >= 15 for _, m in r.log) for r in runs):
        assert time.monotonic() < deadline, "the sessions did not start"
        time.sleep(0.05)
    holders = workers.lease_holders()
    where = {p["id"]: holders[p["id"]] for p in people}
    by_worker = Counter(where.values())
    assert len(by_worker) == 2, f"all 16 sessions on one worker: {by_worker}"
    # The dashboard's live sessions, asked of either worker (new connections), list all 16.
    ids = {p["id"] for p in people}
    for _ in range(6):
        with httpx.Client(base_url=workers.http, headers=AUTH, timeout=10) as c:
            live = c.get("/api/sessions").json()
        assert {v["participant_id"] for v in live} >= ids, f"{len(live)} live sessions listed"
        assert {int(v["worker"].rsplit(":", 1)[1]) for v in live} == set(workers.pids)
    victim, survivor = workers.pids[0], workers.pids[1]
    killed_at = time.monotonic()
    os.kill(victim, signal.SIGKILL)
    t.join(timeout=60)
    assert not t.is_alive()

    # The survivor's sessions kept their 30 Hz through the kill: no k gap, ~30 states a second after it.
    states_after = []
    for p, r in zip(people, runs):
        if where[p["id"]] != survivor:
            continue
        states = [(at, m["k"]) for at, m in r.log if m["type"] == "state"]
        ks = [k for _, k in states]
        assert ks == list(range(ks[0], ks[0] + len(ks))), f"participant {p['id']}: a k gap"
        after = [at for at, _ in states if at > killed_at + 0.2]
        # The premise: the survivor's trial ran on for more than a second after the kill (T = 150
        # steps, killed about 0.5 s in); a trial that ended before it would say nothing here.
        assert len(after) > 30, f"participant {p['id']}: only {len(after)} states after the kill"
        states_after.append(len(after))
        rate = (len(after) - 1) / (after[-1] - after[0])
        assert 29.0 <= rate <= 31.0, f"participant {p['id']}: {rate:.1f} Hz after the kill"
        assert r.result.trials and r.result.trials[0].end is not None, "a survivor's trial did not end"

    # The victim's participants reconnect: only the survivor listens now. They resume there.
    victims = [(p, r) for p, r in zip(people, runs) if where[p["id"]] == victim]
    again = [Timed() for _ in victims]

    async def reconnect():
        await asyncio.gather(*(timed_play(workers.http, p["token"], r, max_trials=1) for (p, _), r in zip(victims, again)))

    asyncio.run(asyncio.wait_for(reconnect(), 60))
    with psycopg.connect(workers.db) as c:
        trials = {r[0]: r[1:] for r in c.execute("SELECT id, participant_id, status, end_reason FROM trials")}
        stored = dict(c.execute("SELECT trial_id, SUM(n) FROM tick_blocks GROUP BY trial_id").fetchall())
    losses = []
    for (p, r), r2 in zip(victims, again):
        assert r2.result.hello is not None and r2.result.trials, f"participant {p['id']} did not resume"
        (tid, states), = r.states_by_trial().items()
        assert trials[tid][1] == "interrupted", trials[tid]
        lost = max(states) + 1 - int(stored.get(tid, 0))
        assert lost <= LOSS_BOUND, f"trial {tid}: {lost} streamed ticks lost (> 0.5 s)"
        losses.append(lost)
        resumed = next(m["trial"] for _, m in r2.log if m["type"] == "trial")
        assert resumed["index"] == 0 and resumed["id"] != tid  # a new attempt of the interrupted trial
    interrupted = {t[0] for t in trials.values() if t[1] == "interrupted"}
    assert interrupted == {p["id"] for p, _ in victims}, "recovery touched a live worker's trials"
    print(f"sessions per worker {dict(by_worker)}; states after the kill {min(states_after)}-{max(states_after)}; "
          f"the killed worker's trials lost {losses} streamed ticks")


def enroll_raw(workers: Workers, sid: int) -> tuple[dict, int]:
    """POST an enrollment on a connection of its own; (the participant, the worker that served it)."""
    body = json.dumps({"role": "novice"}).encode()
    with socket.create_connection(("127.0.0.1", workers.port), timeout=30) as s:
        owner = workers.owner(s.getsockname()[1])
        s.sendall(f"POST /api/studies/{sid}/participants HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                  f"Authorization: {AUTH['Authorization']}\r\nContent-Type: application/json\r\n"
                  f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode() + body)
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    head, _, payload = data.partition(b"\r\n\r\n")
    assert b" 201 " in head.split(b"\r\n")[0], head
    return json.loads(payload), owner


def test_concurrent_enrollments_over_both_workers_stay_balanced(workers):
    with httpx.Client(base_url=workers.http, headers=AUTH, timeout=30) as c:
        r = c.post("/api/studies", json={"name": "balanced", "protocol": "paper", "ordering": "balanced", "seed": 11})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
    with ThreadPoolExecutor(25) as ex:
        got = list(ex.map(lambda _: enroll_raw(workers, sid), range(50)))
    per_worker = Counter(o for _, o in got)
    counts = Counter(tuple(p["order"]) for p, _ in got)
    print(f"enrollments per worker {dict(per_worker)}; order counts {sorted(counts.values())}")
    assert len(per_worker) == 2
    assert sorted(p["enrollment_index"] for p, _ in got) == list(range(50))
    assert max(counts.values()) - min(counts.values()) <= 1 and len(counts) == 6

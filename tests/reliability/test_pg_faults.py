"""The shared store's faults, under ``hsc serve --workers 2 --database postgresql://…``.

A throwaway cluster of this module's own (it is stopped and started: ``pg_ctl stop -m fast``,
what a managed database's restart or failover does), bots over the documented WebSocket
protocol and REST requests on fresh connections (the kernel spreads both over the workers):

- PostgreSQL down 3 s under 10 sessions: every session ends >= 3 more trials in the 16 s
  after it is back; every trial announced as ended is ``completed`` with all its ticks (read
  back with SQL, decoded independently); REST answers 200 or 503 (with Retry-After), never 500;
  ``/api/health`` says degraded during the outage and ok after it.
- Down 30 s (slow): the sessions tell the participant to wait, then go on; nothing announced
  as saved is missing.
- One worker's connections killed (``pg_terminate_backend``) three times mid-batch: its sessions go
  on, every trial announced ended is complete, its leases are its own again, no REST error.
- A withdraw sent to the other worker closes the participant's session within 1 s (6
  participants); a participant deleted through the other worker is refused (4404) by both.
- A burst of 500 REST requests (50 at a time) keeps each worker's pool within its 10
  connections (``pg_stat_activity``), every answer 200.
- (slow) Every worker's 3D monitor is listed by either worker's ``GET /api/monitor``, each link
  opens its own worker's monitor, and the dashboard in Chromium shows one link per worker.
"""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import psycopg
import pytest

from server.devtools.pgcluster import Cluster, bin_dir
from server.devtools.chromium import CHROMIUM, CHROMIUM_ARGS
from tests.support import ARTIFACTS, require_chromium

from websockets.asyncio.client import connect

from fleet import Fleet, Poller
from reliability_helpers import AUTH, study_and_people
from worker_procs import Workers

pytestmark = [pytest.mark.reliability]
TRIAL_T = 90  # 3 s trials


@pytest.fixture(scope="module")
def cluster():
    if bin_dir() is None:
        pytest.skip("no PostgreSQL server binaries")
    c = Cluster.temporary(durable=False).start()
    yield c
    c.stop()


@pytest.fixture(scope="module")
def workers(cluster, tmp_path_factory):
    w = Workers(cluster.database("faults"), tmp_path_factory.mktemp("faults"))
    yield w
    w.stop()


def stored(db: str, trial_ids: list[int]) -> tuple[dict, dict]:
    """(trial id -> (status, metrics)), (trial id -> the stored ticks' k, in order), by plain SQL."""
    with psycopg.connect(db) as c:
        trials = {r[0]: (r[1], json.loads(r[2]) if r[2] else None) for r in c.execute(
            "SELECT id, status, metrics FROM trials WHERE id = ANY(%s)", (trial_ids,))}
        ks: dict[int, list[int]] = {t: [] for t in trial_ids}
        for tid, n, data in c.execute("SELECT trial_id, n, data FROM tick_blocks WHERE trial_id = ANY(%s) "
                                      "ORDER BY trial_id, k0", (trial_ids,)):
            rows = np.frombuffer(bytes(data), dtype="<f8").reshape(n, -1)
            ks[tid] += rows[:, 0].astype(int).tolist()  # k is the first value of a stored tick
    return trials, ks


def check_announced_saved(workers: Workers, fleet: Fleet) -> int:
    """Every trial a session was told had ended is completed, with ticks k = 0 .. steps - 1."""
    ended = [e for r in fleet.runs for e in r.ended()]
    trials, ks = stored(workers.db, [e["id"] for e in ended])
    for e in ended:
        status, metrics = trials[e["id"]]
        assert status == "completed", f"trial {e['id']} was announced as ended but is {status}"
        assert ks[e["id"]] == list(range(e["steps"])), \
            f"trial {e['id']}: {len(ks[e['id']])} ticks stored for {e['steps']} steps"
        assert metrics["steps"] == e["steps"]
    return len(ended)


def health_states(poller: Poller, t0: float, t1: float) -> list[str]:
    return [json.loads(body)["status"] for at, p, s, body, _ in poller.log
            if p == "/api/health" and s == 200 and t0 <= at <= t1]


def check_rest(poller: Poller, t_down: float, t_back: float) -> Counter:
    """200 or 503 (with Retry-After, while the store is down or just back), never anything else."""
    for at, p, s, body, retry in poller.log:
        assert s in (200, 503), f"{p} answered {s}: {body[:300]}"
        if s == 503:
            assert retry and t_down <= at <= t_back + 8.0, f"{p}: 503 {at - t_back:.1f} s after the store was back"
            assert "database cannot be reached" in json.loads(body)["detail"]
    return Counter(s for _, _, s, _, _ in poller.log)


def outage(workers, cluster, name: str, down_s: float, after_s: float):
    """10 sessions of 3 s trials on both workers, REST polled; PostgreSQL stopped ``down_s`` s once
    every session has ended a trial. Returns (fleet, poller, t_down, t_back), ``after_s`` s after."""
    study, people = study_and_people(workers.http, name, 10, conditions=["manual"], trials_per_condition=60, trial_steps=TRIAL_T)
    fleet = Fleet(workers.http, people)
    try:
        fleet.wait(lambda r: len(r.ended()) >= 1, 60, "the sessions did not end a first trial")
        spread = Counter(workers.lease_holders().get(p["id"]) for p in people)
        assert set(spread) == set(workers.pids), f"the sessions are not on both workers: {spread}"
        done = fleet.runs[0].ended()[0]["id"]
        poller = Poller(workers.http, [f"/api/trials/{done}/ticks", f"/api/studies/{study['id']}/participants",
                                       "/api/sessions", "/api/health"])
        health = Poller(workers.http, ["/api/health"], threads=1)  # never waits behind the others
        time.sleep(1.0)
        t_down = time.monotonic()
        cluster.pause()
        time.sleep(down_s)
        cluster.resume()
        t_back = time.monotonic()
        time.sleep(after_s)
        poller.stop()
        health.stop()
    finally:
        fleet.stop()
    poller.log += health.log
    return fleet, poller, t_down, t_back


def test_postgres_down_3_s_under_10_sessions(workers, cluster):
    fleet, poller, t_down, t_back = outage(workers, cluster, "down3", 3.0, 16.0)
    more = fleet.ends_between(t_back, t_back + 16.0)
    statuses = check_rest(poller, t_down, t_back)
    print(f"trials ended in the 16 s after the store was back: {more}; REST statuses {dict(statuses)}")
    assert min(more) >= 3, f"sessions ended {more} trials in the 16 s after PostgreSQL was back"
    assert "degraded" in health_states(poller, t_down, t_back + 1.0)
    after = health_states(poller, t_back + 8.0, float("inf"))
    assert after and set(after) == {"ok"}, after
    print(f"{check_announced_saved(workers, fleet)} trials announced ended, all completed with every tick")


@pytest.mark.slow
def test_postgres_down_30_s_under_10_sessions(workers, cluster):
    fleet, poller, t_down, t_back = outage(workers, cluster, "down30", 30.0, 20.0)
    for r in fleet.runs:
        told = {m["code"] for at, m in r.log if m["type"] == "error" and t_down <= at <= t_back + 5}
        assert told & {"saving_failed", "storage_unavailable"}, f"a session was not told to wait: {told}"
    more = fleet.ends_between(t_back, t_back + 20.0)
    assert min(more) >= 1, f"sessions ended {more} trials in the 20 s after PostgreSQL was back"
    statuses = check_rest(poller, t_down, t_back)
    assert statuses[503] >= 1, f"no REST call met the outage: {statuses}"
    assert "degraded" in health_states(poller, t_down, t_back) and \
        set(health_states(poller, t_back + 8.0, float("inf"))) == {"ok"}
    print(f"trials ended after the 30 s outage: {more}; REST statuses {dict(statuses)}; "
          f"{check_announced_saved(workers, fleet)} announced, all saved")


def connections(c: psycopg.Connection) -> Counter:
    """application_name -> connections now (pg_stat_activity)."""
    return Counter(name for (name,) in c.execute("SELECT application_name FROM pg_stat_activity "
                                                 "WHERE application_name LIKE 'hsc pid %'"))


def test_one_workers_connections_killed_mid_batch(workers):
    study, people = study_and_people(workers.http, "killed", 10, conditions=["manual"], trials_per_condition=60, trial_steps=TRIAL_T)
    fleet = Fleet(workers.http, people)
    try:
        fleet.wait(lambda r: len(r.ended()) >= 1, 60, "the sessions did not end a first trial")
        before = workers.lease_holders()
        victim = workers.pids[0]
        poller = Poller(workers.http, [f"/api/studies/{study['id']}/trials", "/api/sessions"])
        with psycopg.connect(workers.db, autocommit=True) as c:
            for _ in range(3):  # every connection of the victim: its pool (the writer's batch), leases, notices
                killed = c.execute("SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                                   "WHERE application_name LIKE %s", (f"hsc pid {victim}%",)).fetchone()[0]
                assert killed >= 2, f"only {killed} connection(s) of worker {victim} to terminate"
                time.sleep(1.0)
        t_last = time.monotonic()
        time.sleep(10.0)
        poller.stop()
        after = workers.lease_holders()  # the victim took its leases again, none went elsewhere
        assert {i: after.get(i) for i in before if before[i] == victim} == \
            {i: victim for i in before if before[i] == victim}
    finally:
        fleet.stop()
    more = fleet.ends_between(t_last, t_last + 10.0)
    assert min(more) >= 2, f"trials ended in the 10 s after the last kill: {more}"
    statuses = poller.statuses()
    assert set(statuses) <= {200}, Counter(statuses)
    mine = {p["id"] for p in people}
    assert any(before[i] == victim for i in mine), "no session on the victim: the test shows nothing"
    print(f"trials ended after the kills: {more}; {check_announced_saved(workers, fleet)} announced, all saved")


def test_a_withdraw_at_one_worker_closes_the_session_on_the_other(workers):
    study, people = study_and_people(workers.http, "withdraw", 7, conditions=["manual"], trials_per_condition=60,
                                     trial_steps=TRIAL_T)
    fleet = Fleet(workers.http, people)
    try:
        fleet.wait(lambda r: any(m["type"] == "state" for _, m in r.log), 60, "the sessions did not start")
        holders = workers.lease_holders()
        where = {p["id"]: holders[p["id"]] for p in people}
        assert len(set(where.values())) == 2, f"all sessions on one worker: {Counter(where.values())}"
        delays = []
        for p, r in list(zip(people, fleet.runs))[:6]:
            other = next(w for w in workers.pids if w != where[p["id"]])
            status, body, sent = workers.request_on(other, "POST", f"/api/participants/{p['id']}/withdraw",
                                                    {"reason": "test"}, AUTH)
            assert status == 200, body
            told = r.first_after(sent, ("error",))
            deadline = time.monotonic() + 5
            while told is None and time.monotonic() < deadline:
                time.sleep(0.01)
                told = r.first_after(sent, ("error",))
            assert told is not None, f"participant {p['id']} on worker {where[p['id']]} was never told"
            delays.append(told - sent)
        fleet.wait(lambda r: r.result is not None, 10, "the withdrawn sessions did not close", fleet.runs[:6])
        # Deleted through the worker that does not hold the session: refused (4404) on both afterwards.
        last = people[6]
        other = next(w for w in workers.pids if w != where[last["id"]])
        status, body, _ = workers.request_on(other, "DELETE", f"/api/participants/{last['id']}", {"reason": "test"},
                                             AUTH)
        assert status == 200, body
        fleet.wait(lambda r: r.result is not None, 10, "the deleted participant's session did not close",
                   fleet.runs[6:])
    finally:
        fleet.stop()
    for r in fleet.runs:
        assert r.result.close_code == 4403 and r.result.errors[-1]["code"] == "withdrawn", r.result.errors
    print(f"withdraw at one worker -> the other worker's session told after {[round(d, 3) for d in delays]} s")
    assert max(delays) <= 1.0, delays
    with psycopg.connect(workers.db) as c:
        left = {t: c.execute(f"SELECT COUNT(*) FROM {t} WHERE participant_id = %s", (last["id"],)).fetchone()[0]
                for t in ("trials", "tick_blocks", "events")}
    assert left == {"trials": 0, "tick_blocks": 0, "events": 0}, f"the deleted participant's rows stayed: {left}"

    async def refusals():
        seen: dict[int, set] = {w: set() for w in workers.pids}
        for _ in range(60):
            sock = socket.create_connection(("127.0.0.1", workers.port))  # its worker known before the handshake
            owner = workers.owner(sock.getsockname()[1])
            async with connect(f"ws://127.0.0.1:{workers.port}/ws/participant/{last['token']}", sock=sock,
                               compression=None) as ws:
                first = json.loads(await ws.recv())
                await ws.wait_closed()
                seen[owner].add((first.get("code"), ws.close_code))
            if all(seen.values()):
                return seen
        return seen

    seen = asyncio.run(refusals())
    assert all(v == {("unknown_participant", 4404)} for v in seen.values()), seen


def test_a_burst_of_500_requests_stays_within_each_workers_pool(workers):
    study, people = study_and_people(workers.http, "burst", 3, conditions=["manual"], trials_per_condition=2, trial_steps=30)
    paths = ["/api/studies", f"/api/studies/{study['id']}/participants", f"/api/studies/{study['id']}/trials",
             "/api/sessions", f"/api/studies/{study['id']}"]
    peak: Counter = Counter()
    stop = threading.Event()

    def sample():
        with psycopg.connect(workers.db, autocommit=True) as c:
            while not stop.is_set():
                for name, n in connections(c).items():
                    peak[name] = max(peak[name], n)
                time.sleep(0.01)

    local = threading.local()

    def get(i: int) -> int:  # a new connection each (spread over the workers), a client per thread
        if not hasattr(local, "c"):
            local.c = httpx.Client(base_url=workers.http, headers=AUTH, timeout=30,
                                   limits=httpx.Limits(max_keepalive_connections=0))
        return local.c.get(paths[i % len(paths)]).status_code

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    t0 = time.monotonic()
    try:
        with ThreadPoolExecutor(50) as ex:
            statuses = list(ex.map(get, range(500)))
    finally:
        stop.set()
        watcher.join()
    print(f"500 requests in {time.monotonic() - t0:.1f} s")
    per_worker = {w: {k: v for k, v in peak.items() if k.split()[2] == str(w)} for w in workers.pids}
    print(f"peak connections during the burst: {per_worker}")
    assert Counter(statuses) == Counter({200: 500})
    for w, names in per_worker.items():
        pooled = names.get(f"hsc pid {w}", 0)
        assert 1 <= pooled <= 10, f"worker {w}: {pooled} pooled connections (pool size 10)"
        assert sum(names.values()) <= 12, f"worker {w}: {names} (its pool, its leases' and its notices' connection)"
    busiest = max(names.get(f"hsc pid {w}", 0) for w, names in per_worker.items())
    assert busiest >= 5, "the burst never needed more than a few connections: it shows nothing about the bound"


@pytest.mark.slow
def test_every_workers_monitor_is_listed(cluster, tmp_path):
    require_chromium("the dashboard's monitor links")
    from playwright.sync_api import expect, sync_playwright

    w = Workers(cluster.database("monitors"), tmp_path, monitor=True)
    try:
        listed: dict[int, list] = {}
        deadline = time.monotonic() + 30  # a worker lists another once that one's monitor has started and published
        while True:
            for owner in w.pids:  # asked of each worker
                status, body, _ = w.request_on(owner, "GET", "/api/monitor", headers=AUTH)
                assert status == 200, body
                listed[owner] = body["workers"]
            if all(len(links) == len(w.pids) for links in listed.values()) or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        for owner, links in listed.items():
            assert {int(x["worker"].rsplit(":", 1)[1]) for x in links} == set(w.pids), links
            assert links[0]["worker"].endswith(f":{owner}")  # its own first, freshly signed
            for x in links:  # each link is a real one: the monitor it names lets it in
                r = httpx.get(x["url"], follow_redirects=False, timeout=10)
                assert r.status_code == 303 and "hsc_monitor_" in r.headers["set-cookie"], (x, r.status_code)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1100, "height": 500})
            page.goto(w.http + "/dashboard")
            page.fill("#token", AUTH["Authorization"].split()[1])
            page.click("#login-form button[type=submit]")
            expect(page.locator("#monitor-link")).to_contain_text("3D monitor 1/2")
            expect(page.locator("#monitor-more a")).to_have_count(1)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard-monitor-links.png"), clip={"x": 0, "y": 0, "width": 1100,
                                                                                      "height": 60})
            hrefs = {page.locator("#monitor-link").get_attribute("href"),
                     page.locator("#monitor-more a").get_attribute("href")}
            browser.close()
        assert len({h.split("/login")[0] for h in hrefs}) == 2, hrefs  # two monitors, not one twice
    finally:
        w.stop()

"""What the viser monitor costs the 30 Hz session loops, measured against no monitor in one run.

K simulated sessions (``core.trial.TrialRun`` with the hybrid arbiter and a simulated novice,
a new trial whenever one ends) are stepped by the server's own ``SharedClock`` in an asyncio
loop, as ``hsc serve`` steps participants. Two phases of the same length:

* baseline: no monitor at all;
* monitor: a running :class:`server.monitor.Monitor` (render thread at 30 Hz), every tick
  published, and one connected viser client receiving every message (a websockets client in
  a subprocess by default, or headless Chromium with ``--client chromium``).

Printed per phase: the session-tick cost (wall time inside ``on_tick``, which includes any
wait for the GIL held by the monitor's threads), tick lateness p50/p99, the loop's busy
fraction and the capacity it implies (sessions per core at 30 Hz = K / busy fraction), the
process CPU; then the monitor's cost as a share of capacity (target: < 10 %), the cost of
one ``publish`` call (ns) and the render thread's CPU.

Usage: python bench/monitor.py [--sessions 60] [--seconds 8] [--client ws|chromium|none]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import subprocess
import sys
import time
import timeit

import numpy as np

from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor
from core.trial import TrialRun
from studies import plan
from server.clock import SharedClock
from server.monitor.live import Monitor

WS_CLIENT = r"""
import sys, time, websockets.sync.client as c
ws = c.connect(sys.argv[1], subprotocols=["viser-v" + sys.argv[2]], max_size=None, compression=None,
              additional_headers={"Cookie": sys.argv[4]})  # the monitor's session cookie (its door)
n = b = 0
t0 = time.monotonic()
while time.monotonic() - t0 < float(sys.argv[3]):
    try:
        m = ws.recv(timeout=0.5)
    except TimeoutError:
        continue  # nothing changed in the scene for a while
    except Exception:
        break
    n += 1; b += len(m)
print(n, b, time.monotonic() - t0, flush=True)
"""


class BenchSession:
    """One simulated participant: steps its trial at each deadline, optionally publishes it."""

    def __init__(self, i: int, plant, expert, protocol, rng, monitor: Monitor | None) -> None:
        self.i, self.plant, self.expert, self.protocol, self.rng = i, plant, expert, protocol, rng
        self.monitor, self.key, self.label = monitor, f"bench-{i}", f"bot {i} \u00b7 hybrid"
        self.costs: list[float] = []
        self.late: list[float] = []
        # One arbiter per session, reset by each TrialRun (as a session reuses its study's objects).
        self.arbiter = plan.make_arbiter("hybrid", plant, expert, protocol)
        self._new_trial()

    def _new_trial(self) -> None:
        x0 = self.plant.sample_initial_state(self.rng)
        self.run = TrialRun(self.plant, self.arbiter, x0, 300)
        self.human = SimulatedNovice(self.plant, self.expert.K, float(self.rng.uniform(0.2, 0.9)), self.rng)
        self.human.reset(x0)

    def on_tick(self, deadline: float) -> None:
        t0 = time.perf_counter()
        self.late.append(time.monotonic() - deadline)
        rec = self.run.step(self.human.act(self.run.x))
        if self.monitor is not None:
            self.monitor.publish(self.key, self.label, rec.x_next.tolist(), rec.theta, rec.k)
        if self.run.done:
            self._new_trial()
        self.costs.append(time.perf_counter() - t0)

    def begin_tick(self, deadline: float):
        # The shared clock batches sessions (begin_tick / step_many / end_tick); this bench
        # times each session's own tick, so it steps itself here and joins no batch.
        self.on_tick(deadline)
        return None

    def end_tick(self, row, deadline: float) -> None:  # never called: begin_tick returns None
        raise AssertionError("BenchSession steps itself in begin_tick")

    def tick_failed(self) -> None:  # never called: begin_tick returns None
        raise AssertionError("BenchSession steps itself in begin_tick")


async def run_phase(n: int, seconds: float, monitor: Monitor | None, seed: int) -> dict:
    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    protocol = plan.default_protocol()
    rng = np.random.default_rng(seed)
    sessions = [BenchSession(i, plant, expert, protocol, rng, monitor) for i in range(n)]
    clock = SharedClock(plant.dt)
    for s in sessions:
        clock.add(s)
    await asyncio.sleep(1.0)  # warm-up: drop the first second
    for s in sessions:
        s.costs.clear()
        s.late.clear()
    w0, c0 = time.monotonic(), time.process_time()
    await asyncio.sleep(seconds)
    wall, cpu = time.monotonic() - w0, time.process_time() - c0
    await clock.stop()
    costs = np.concatenate([s.costs for s in sessions])
    late = np.sort(np.concatenate([s.late for s in sessions]))
    busy = costs.sum() / wall
    return {"ticks": len(costs), "cost_us": 1e6 * float(np.mean(costs)), "cost_p99_us": 1e6 * float(np.quantile(costs, 0.99)),
            "late_p50_ms": 1e3 * float(late[len(late) // 2]), "late_p99_ms": 1e3 * float(late[int(0.99 * (len(late) - 1))]),
            "busy": busy, "capacity": n / busy, "cpu_cores": cpu / wall,
            "expected_ticks": int(n * seconds / plant.dt)}


def start_client(kind: str, monitor: Monitor, seconds: float):
    import viser

    if kind == "none":
        return None
    if kind == "ws":
        url = f"ws://127.0.0.1:{monitor.port}"
        cookie = f"{monitor.door.cookie_name}={monitor.door.session_token()}"
        return subprocess.Popen([sys.executable, "-c", WS_CLIENT, url, viser.__version__, str(seconds + 5), cookie],
                                stdout=subprocess.PIPE, text=True)
    from playwright.sync_api import sync_playwright  # chromium: a real renderer, in its own processes

    pw = sync_playwright().start()
    browser = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                 args=["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-gpu",
                                       "--disable-background-networking", "--no-first-run"])
    page = browser.new_page()
    page.goto(monitor.login_url())
    page.wait_for_selector("canvas", timeout=20_000)
    return (pw, browser)


def stop_client(kind: str, client):
    if client is None:
        return None
    if kind == "ws":
        out, _ = client.communicate(timeout=60)
        n, b, secs = out.split()
        return f"client received {int(n)} messages, {int(b) / 1e6:.1f} MB in {float(secs):.1f} s"
    pw, browser = client
    browser.close()
    pw.stop()
    return "chromium client closed"


def thread_cpu() -> dict[str, float]:
    """CPU seconds of each live Python thread (Linux /proc), by thread name."""
    import os
    import threading

    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for t in threading.enumerate():
        try:
            fields = open(f"/proc/self/task/{t.native_id}/stat").read().rsplit(")", 1)[1].split()
        except (OSError, TypeError):
            continue
        out[t.name] = out.get(t.name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


def publish_cost_ns(monitor: Monitor, reps: int = 200_000) -> float:
    x = [1.0, 2.0, 3.0, 4.0, 0.1, 0.0]
    t = timeit.timeit(lambda: monitor.publish("probe", "probe", x, 0.5, 1), number=reps)
    base = timeit.timeit(lambda: None, number=reps)  # the lambda call itself
    monitor.end("probe")
    return 1e9 * (t - base) / reps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=60)
    ap.add_argument("--seconds", type=float, default=5.0, help="length of one phase")
    ap.add_argument("--rounds", type=int, default=3, help="alternating baseline/monitor phase pairs")
    ap.add_argument("--client", choices=("ws", "chromium", "none"), default="ws")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    monitor = Monitor(store=None).start()
    total = a.rounds * 2 * (a.seconds + 1.5) + 5
    client = start_client(a.client, monitor, total)
    time.sleep(1.0)
    res: dict[str, list[dict]] = {"baseline": [], "monitor": []}
    render_cpu = frames = wall = 0.0
    per_thread: dict[str, float] = {}
    for r in range(a.rounds):  # alternate, so drift on a shared machine hits both alike
        res["baseline"].append(asyncio.run(run_phase(a.sessions, a.seconds, None, a.seed + r)))
        r0, f0, t0, cpu0 = monitor.render_cpu, monitor.frames, time.monotonic(), thread_cpu()
        res["monitor"].append(asyncio.run(run_phase(a.sessions, a.seconds, monitor, a.seed + r)))
        for k in list(monitor.live_keys()):
            monitor.end(k)
        cpu1, dt = thread_cpu(), time.monotonic() - t0
        render_cpu, frames, wall = render_cpu + monitor.render_cpu - r0, frames + monitor.frames - f0, wall + dt
        for k, v in cpu1.items():
            per_thread[k] = per_thread.get(k, 0.0) + v - cpu0.get(k, 0.0)
    note = stop_client(a.client, client)
    pub = publish_cost_ns(monitor)
    late_frames = monitor.late_frames
    monitor.stop()

    med = {m: {k: statistics.median(p[k] for p in ps) for k in ps[0]} for m, ps in res.items()}
    print(f"{a.sessions} sessions at 30 Hz (SharedClock, hybrid arbiter), {a.rounds} x {a.seconds:g} s per phase,"
          f" client: {a.client}; medians over rounds")
    print("baseline: the monitor runs with its client but nothing is published; monitor: every tick published")
    print(f"{'':26}{'baseline':>12}{'monitor':>12}")
    rows = [("session-tick cost (us)", "cost_us", "{:.0f}"), ("  p99 (us)", "cost_p99_us", "{:.0f}"),
            ("lateness p50 (ms)", "late_p50_ms", "{:.2f}"), ("lateness p99 (ms)", "late_p99_ms", "{:.2f}"),
            ("ticks stepped", "ticks", "{:.0f}"), ("loop busy fraction", "busy", "{:.3f}"),
            ("capacity (sessions/core)", "capacity", "{:.0f}"), ("process CPU (cores)", "cpu_cores", "{:.2f}")]
    for name, key, fmt in rows:
        print(f"{name:26}{fmt.format(med['baseline'][key]):>12}{fmt.format(med['monitor'][key]):>12}")
    losses = [1.0 - m["capacity"] / b["capacity"] for b, m in zip(res["baseline"], res["monitor"])]
    loss = statistics.median(losses)
    print(f"monitor cost: {100 * loss:.1f} % of capacity (median of rounds: "
          f"{', '.join(f'{100 * v:.1f}' for v in losses)}; target < 10 %): {'OK' if loss < 0.10 else 'OVER'}")
    print(f"publish(): {pub:.0f} ns per call; render thread: {100 * render_cpu / wall:.1f} % of a core at "
          f"{frames / wall:.1f} frames/s ({late_frames} late frames)")
    if note:
        print(note)
    busy = sorted(((v / wall, k) for k, v in per_thread.items() if v / wall > 0.005), reverse=True)
    print("CPU by thread in the monitor phases (cores): " + ", ".join(f"{k} {v:.2f}" for v, k in busy))


if __name__ == "__main__":
    main()

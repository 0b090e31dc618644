"""Load bench: K bot sessions against the full platform and against a bare 30 Hz echo loop.

    .venv/bin/python bench/load.py --sessions 300 350 400 450 500 --duration 10

One server process (pinned to CPU 0) and one client process (pinned to CPU 1) per run. For each
K it prints: sessions held at 30 Hz (no k gap, client rate 29.5-30.5 Hz), p99 tick lateness
(server-side: when the tick's state frame is queued, minus the deadline), dropped ticks (gaps in
k seen by the clients), server and client CPU. The bare loop is measured in the same run: one
task per connection, absolute deadlines, a state-sized frame each tick, no arbiter, no storage,
no garbage collection.

A K *passes* when every session is held, none drops a tick and p99 lateness is at most 5 ms;
each server's ceiling is the largest K of the list it passes (the list should go past the bare
loop's). The last lines compare the two ceilings (the target is at least 0.8).

``--workers N [M ...]`` runs the platform as ``hsc serve --workers N`` (N > 1 needs a shared
store: ``--database postgresql://…``, or ``--database postgresql`` for a throwaway durable
cluster this bench starts; ``--database sqlite`` is the default, one file). One worker is
pinned to CPU 0 and the client to CPU 1, as above; N workers are pinned to CPUs 0..N-1 and the
client, the database and the rest share the machine (on 2 CPUs: the client shares the
workers' CPUs; its CPU and the database's are printed, so what caps N workers is in the
figures). The p99 lateness is the worst of the workers' (each worker's /api/stats is read on a
connection the bench finds that worker's end of, in /proc).

The parts: the bare loop is bench/load_echo.py, the client process bench/load_client.py, what
is read of the processes (CPU, workers, each worker's stats) bench/load_procs.py.

Knobs for experiments: ``--platform-only`` (A/B runs), ``HSC_CLOCK_SLOTS`` (phase groups of
the shared clock, default 8), ``HSC_BENCH_T`` (trial length in ticks, default 300: longer
trials mean fewer trial transitions in the window), ``HSC_TICK_BLOCK`` (ticks a stored block
holds, the setting ``tick_block``), ``BENCH_VERBOSE=1`` (server stats, the
pause between trials and the sessions not held).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from load_procs import cpu_seconds, machine_cpu, stats_of_each, worker_pids  # noqa: E402 (bench/, beside this file)

from server.devtools.loopback import free_port  # noqa: E402

ADMIN = "bench-admin-token-0123456789"
P99_TARGET_MS = 5.0


# -- orchestration -------------------------------------------------------------------------------
def wait_up(url: str) -> None:
    import httpx

    for _ in range(400):
        try:
            httpx.get(url + "/api/stats", timeout=1, headers={"Authorization": f"Bearer {ADMIN}"})
            return
        except httpx.HTTPError:
            time.sleep(0.05)
    raise RuntimeError(f"server at {url} did not start")


def run_one(kind: str, k: int, duration: float, warmup: float, scheduler: str, workers: int = 1,
            database: str | None = None) -> dict:
    import httpx

    port = free_port()
    url = f"http://127.0.0.1:{port}"
    auth = {"Authorization": f"Bearer {ADMIN}"}
    tmp = tempfile.mkdtemp(prefix="hsc-bench-")
    env = {**os.environ, "HSC_ADMIN_TOKEN": ADMIN, "HSC_SCHEDULER": scheduler}
    pin = {0}
    if kind == "platform" and (workers > 1 or database):
        cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", tmp, "--no-monitor",
               "--workers", str(workers), *(("--database", database) if database else ())]
        pin = set(range(min(workers, os.cpu_count() or 1)))
    elif kind == "platform":
        cmd = [sys.executable, str(Path(__file__).resolve()), "--platform-server", str(port), "--data", tmp,
               "--scheduler", scheduler]
    else:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--echo-server", str(port)]
    srv_log = open(Path(tmp) / "server.log", "w")  # noqa: SIM115 (closed with the run)
    srv = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=srv_log,
                           preexec_fn=lambda: os.sched_setaffinity(0, pin))
    pids = [srv.pid]
    try:
        if workers > 1:
            pids = worker_pids(srv.pid, workers)
            for i, pid in enumerate(pids):
                os.sched_setaffinity(pid, {i % (os.cpu_count() or 1)})
        wait_up(url)
        time.sleep(1.0 if workers > 1 else 0.0)  # every worker listening
        tokens = [f"echo-{i}" for i in range(k)]
        if kind == "platform":
            study = httpx.post(url + "/api/studies", headers=auth, timeout=30, json={
                "name": "bench", "overrides": {"trials_per_condition": 100, "practice_trials": 0,
                                              "trial_steps": int(os.environ.get("HSC_BENCH_T", 300)),
                                              "countdown": 0}}).json()
            with httpx.Client(base_url=url, headers=auth, timeout=30) as c:
                tokens = [c.post(f"/api/studies/{study['id']}/participants").json()["token"] for _ in range(k)]
        tok_file = Path(tmp) / "tokens.json"
        tok_file.write_text(json.dumps(tokens))
        cli = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--client", url.replace("http", "ws"),
                                "--tokens", str(tok_file), "--duration", str(duration), "--warmup", str(warmup)],
                               cwd=ROOT, stdout=subprocess.PIPE, text=True,
                               preexec_fn=lambda: os.sched_setaffinity(0, {1}))
        time.sleep(warmup)
        stats_of_each(port, pids, ADMIN) if workers > 1 else httpx.get(url + "/api/stats", headers=auth)  # reset
        m0 = machine_cpu()
        c0, k0, t0 = sum(map(cpu_seconds, pids)), cpu_seconds(cli.pid), time.monotonic()
        time.sleep(duration)
        c1, k1, t1 = sum(map(cpu_seconds, pids)), cpu_seconds(cli.pid), time.monotonic()
        m1 = machine_cpu()
        if workers > 1:
            each = stats_of_each(port, pids, ADMIN)
            p99s = [v["lateness"]["p99"] for v in each.values()]
            stats = {"lateness": {"p99": None if None in p99s else max(p99s)},
                     "per_worker": {pid: (v["sessions"], v["lateness"]["p99"]) for pid, v in each.items()}}
        else:
            stats = httpx.get(url + "/api/stats", headers=auth).json()
        out, _ = cli.communicate(timeout=120)
        client = json.loads(out.strip().splitlines()[-1])
        sessions, between = client["sessions"], client["between_trials"]
    finally:
        srv.terminate()
        try:
            srv.wait(timeout=10)
        except subprocess.TimeoutExpired:
            srv.kill()
        srv_log.close()
        if os.environ.get("BENCH_VERBOSE"):
            print((Path(tmp) / "server.log").read_text()[-2000:], file=sys.stderr)
    held = sum(1 for s in sessions if s["ok"] and s["gaps"] == 0 and 29.5 <= s["rate"] <= 30.5)
    p99 = stats["lateness"]["p99"]
    if os.environ.get("BENCH_VERBOSE"):
        print(kind, scheduler, stats, "between trials (s):", between, file=sys.stderr)
        print("  not held:", [s for s in sessions if not (s["ok"] and s["gaps"] == 0 and 29.5 <= s["rate"] <= 30.5)][:10],
              file=sys.stderr)
    return {"kind": kind, "k": k, "held": held, "p99_ms": None if p99 is None else p99 * 1e3,
            "between_p99_ms": 1e3 * between["p99"] if "p99" in between else None,
            "dropped": sum(s.get("gaps", 0) for s in sessions), "failed": sum(not s["ok"] for s in sessions),
            "cpu": (c1 - c0) / (t1 - t0), "client_cpu": (k1 - k0) / (t1 - t0),
            "rest_cpu": max(0.0, (m1 - m0) - (c1 - c0) - (k1 - k0)) / (t1 - t0),
            "per_worker": stats.get("per_worker"), "data": tmp}


def run_platform(port: int, data: str, scheduler: str) -> None:
    import uvicorn

    from server.app import create_app
    from server.cli import uvicorn_config
    from server.runtime import Runtime
    from server.settings import Settings

    slots = os.environ.get("HSC_CLOCK_SLOTS")  # to compare phase-group sizes
    block = os.environ.get("HSC_TICK_BLOCK")  # to compare stored block sizes
    settings = Settings.build(port=port, data_dir=data, scheduler=scheduler, expert_demos=4,
                              clock_slots=int(slots) if slots else None, tick_block=int(block) if block else None)
    rt = Runtime(settings)
    uvicorn.Server(uvicorn_config(create_app(settings, rt), settings)).run()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, nargs="+", default=[100, 200, 300])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=10.0)
    ap.add_argument("--scheduler", choices=["shared", "per-session", "both"], default="shared")
    ap.add_argument("--platform-only", action="store_true", help="skip the bare loop (A/B runs of the platform)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1],
                    help="server processes (hsc serve --workers N), each list entry measured; N > 1 needs --database")
    ap.add_argument("--database", default=None,
                    help="the platform's store: a URL, 'postgresql' (a throwaway durable cluster, a fresh database "
                         "a run) or 'sqlite' (default: the run's data folder)")
    ap.add_argument("--echo-server", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--platform-server", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--data", help=argparse.SUPPRESS)
    ap.add_argument("--client", help=argparse.SUPPRESS)
    ap.add_argument("--tokens", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo_server:
        from load_echo import run_echo

        return run_echo(args.echo_server)
    if args.platform_server:
        return run_platform(args.platform_server, args.data, args.scheduler)
    if args.client:
        from load_client import run_client

        return run_client(args)
    cluster = None
    if args.database == "postgresql":
        from server.devtools.pgcluster import Cluster

        cluster = Cluster.temporary(durable=True).start()
    elif args.database == "sqlite":
        args.database = None
    if max(args.workers) > 1 and not (cluster or (args.database or "").startswith("postgres")):
        ap.error("--workers N > 1 needs a shared store: --database postgresql or a postgresql:// URL")
    try:
        measure(args, cluster)
    finally:
        if cluster is not None:
            cluster.stop()


def measure(args, cluster) -> None:
    schedulers = ["shared", "per-session"] if args.scheduler == "both" else [args.scheduler]
    store = "PostgreSQL" if cluster or args.database else "SQLite"
    print(f"store: {store}; {os.cpu_count()} CPUs")
    print(f"{'server':<26}{'K':>5}{'held@30Hz':>11}{'p99 late ms':>13}{'dropped':>9}{'failed':>8}{'server CPU':>12}"
          f"{'client CPU':>12}{'rest CPU':>10}")
    passed: dict[str, list[int]] = {}
    names = []
    for k in args.sessions:
        rows = [] if args.platform_only else [("bare echo loop", run_one("bare-echo", k, args.duration, args.warmup,
                                                                          "shared"))]
        for n in args.workers:
            for s in schedulers:
                db = cluster.database(f"load_{n}_{k}_{s.replace('-', '_')}_{time.time_ns()}") if cluster else \
                    args.database
                name = f"platform ({s})" + (f" x{n} workers" if n > 1 or db else "")
                rows.append((name, run_one("platform", k, args.duration, args.warmup, s, workers=n, database=db)))
        for name, r in rows:
            if name not in names:
                names.append(name)
            p99 = "-" if r["p99_ms"] is None else f"{r['p99_ms']:.2f}"
            ok = r["held"] == k and r["dropped"] == 0 and r["p99_ms"] is not None and r["p99_ms"] <= P99_TARGET_MS
            if ok:
                passed.setdefault(name, []).append(k)
            extra = f"  per worker (sessions, p99 s): {r['per_worker']}" if r.get("per_worker") and \
                os.environ.get("BENCH_VERBOSE") else ""
            print(f"{name:<26}{k:>5}{r['held']:>11}{p99:>13}{r['dropped']:>9}{r['failed']:>8}{r['cpu']:>11.0%}"
                  f"{r['client_cpu']:>12.0%}{r.get('rest_cpu', 0):>10.0%}{'  pass' if ok else ''}{extra}", flush=True)
    print(f"ceilings (largest K passing: all held, no drops, p99 <= {P99_TARGET_MS:g} ms) over K = {args.sessions}:")
    bare = max(passed.get("bare echo loop", [0]))
    one = None
    for name in names:
        ceiling = max(passed.get(name, [0]))
        ratio = "" if name.startswith("bare") else f"  = {ceiling / bare:.2f} of the bare loop's" if bare else ""
        if not name.startswith("bare") and one is None:
            one = ceiling
        elif not name.startswith("bare") and one:
            ratio += f"  = {ceiling / one:.2f}x the first platform row's"
        print(f"  {name:<26}{ceiling:>5}{ratio}", flush=True)


if __name__ == "__main__":
    main()

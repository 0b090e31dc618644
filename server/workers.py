"""``hsc serve --workers N``: N server processes on one port, sharing one PostgreSQL store.

The parent opens the store once (migrations, the experimenter token, the default study, the
participant link: printed once), closes it, and starts N children, ``hsc serve … --worker i``.
Each child binds the port with ``SO_REUSEPORT`` (the kernel spreads new connections over the
live listeners by a hash of their addresses) and is a whole server of its own: its runtime,
writer, 30 Hz clock and sessions. What must hold across them lives in the store: one live
session per participant (:mod:`records.leases`), enrollment counts (immediate transactions),
recovery of a dead worker's trials only.

When a worker dies its listener goes with it: new connections go to the others, and its
participants reconnect there and resume (the store freed their leases with its connection).
The parent forwards SIGINT/SIGTERM to the children and exits when every child has; it does not
restart a dead worker (a service manager does: docs/scaling.md). A worker started by hand with
``hsc serve --database postgresql://… --worker 0 --workers 1`` on another machine is the same
server; that is the many-machine deployment.
"""

from __future__ import annotations

import logging
import signal
import socket
import subprocess
import sys
import time

log = logging.getLogger("hsc.workers")


def reuse_port_socket(host: str, port: int) -> socket.socket:
    """A listening socket on (host, port) that other processes may bind too (SO_REUSEPORT)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    sock.bind((host, port))
    sock.listen(2048)
    sock.set_inheritable(True)
    return sock


def child_argv(argv: list[str], index: int) -> list[str]:
    """The parent's ``hsc`` arguments for worker ``index`` (its own --worker, one worker)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in ("--workers", "--worker"):
            skip = True
            continue
        if a.startswith(("--workers=", "--worker=")):
            continue
        out.append(a)
    return [sys.executable, "-m", "server.cli", *out, "--worker", str(index)]


def serve_workers(args, url: str | None) -> int:
    """The parent: prepare the store, print what ``hsc serve`` prints, run the children."""
    from .runtime import Runtime
    from .settings import Settings

    settings = Settings.build(host=args.host, port=args.port, data_dir=args.data, public_url=args.public_url,
                              monitor=args.monitor, min_free_mb=args.min_free_mb, database_url=url,
                              protocols_dir=args.protocols, db_pool_size=args.db_pool_size,
                              workers=args.workers)  # refuses N > 1 without a shared store
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    rt = Runtime(settings)
    try:
        if rt.generated_token:
            print(f"experimenter token (shown once, stored hashed): {rt.generated_token}", flush=True)
        if rt.recovered:
            print(f"recovered after an unclean stop: trial(s) {rt.recovered} marked interrupted", flush=True)
        p = rt.store.first_unstarted_participant(rt.default_study_id) or rt.enroll(rt.default_study_id)
        print(f"participant link: {rt.participant_url(p['token'])}", flush=True)
    finally:
        rt.store.close()
    children = [subprocess.Popen(child_argv(args.argv, i)) for i in range(settings.workers)]
    print(f"serving on http://{settings.host}:{settings.port} with {len(children)} workers (pids "
          f"{', '.join(str(c.pid) for c in children)}), data in {settings.store_target}", flush=True)

    def forward(signum, frame):
        for c in children:
            if c.poll() is None:
                c.send_signal(signal.SIGTERM)

    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, forward)
    alive = set(range(len(children)))
    codes: dict[int, int] = {}
    while alive:
        for i in sorted(alive):
            code = children[i].poll()
            if code is not None:
                alive.discard(i)
                codes[i] = code
                if code != 0:
                    log.error("worker %d (pid %d) exited with %d; %d worker(s) still serving", i, children[i].pid,
                              code, len(alive))
        time.sleep(0.2)
    return 0 if all(c == 0 for c in codes.values()) else 1

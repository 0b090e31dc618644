"""``hsc serve``, ``hsc token --reset`` and ``hsc bot``.

``serve`` and ``token`` lock the data folder (server.datalock) before anything else, the
platform's imports included: a second server on a folder exits within a fraction of a second.
``serve`` then binds its port, still before the store is opened: a port in use ends it with one
line naming the port, and nothing stored.
A PostgreSQL store (``--database``) is not locked: its workers share it (server.workers).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import socket
import sys
from typing import TYPE_CHECKING

from .datalock import DataFolderBusy, DataLock

if TYPE_CHECKING:
    from .settings import Settings


def uvicorn_config(app, settings: Settings, **extra):
    """uvicorn settings the platform relies on: no per-message deflate, bounded frames, uvloop,
    uvicorn's sans-I/O WebSocket protocol with the session fast paths (server.session.socket_protocol),
    and bounded request heads and bodies (server.http.limits)."""
    import uvicorn

    from .http.limits import limited_httptools
    from .session.socket_protocol import SessionSocketProtocol

    try:
        import uvloop  # noqa: F401

        loop = "uvloop"
    except ImportError:
        loop = "asyncio"
    return uvicorn.Config(app, host=settings.host, port=settings.port, ws_per_message_deflate=False,
                          ws_max_size=settings.max_message_bytes, loop=loop, ws=SessionSocketProtocol,
                          http=limited_httptools(settings.max_header_bytes, settings.max_body_bytes),
                          h11_max_incomplete_event_size=settings.max_header_bytes, log_level="warning", **extra)


def database_url(args: argparse.Namespace) -> str | None:
    """``--database``, else ``HSC_DATABASE_URL``, else None (the data folder's SQLite file)."""
    import os

    from records.db import URL_ENV

    return args.database or os.environ.get(URL_ENV) or None


def shared_store(url: str | None) -> bool:
    from records.db import parse_url

    return url is not None and parse_url(url).shared


class PortBusy(OSError):
    pass


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on (host, port) for uvicorn; PortBusy says which port could not be had."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(2048)
    except OSError as exc:
        sock.close()
        raise PortBusy(f"port {port} on {host} is not available ({exc.strerror or exc}): another server uses it? "
                       f"choose another with --port") from None
    sock.set_inheritable(True)
    return sock


def serve(args: argparse.Namespace) -> int:
    url = database_url(args)
    if args.workers > 1 and args.worker is None:
        from .workers import serve_workers

        return serve_workers(args, url)
    # First: nothing touches a SQLite store before its folder is locked (a shared store has no lock).
    lock = None if shared_store(url) else DataLock.acquire(args.data, f"hsc serve (port {args.port})")
    try:  # then the port, still before the store (a worker of --workers shares it: SO_REUSEPORT)
        if args.worker is not None:
            from .workers import reuse_port_socket

            sock = reuse_port_socket(args.host, args.port)
        else:
            sock = bind(args.host, args.port)
    except OSError:
        if lock is not None:
            lock.release()
        raise
    try:
        import uvicorn

        from . import app as app_module
        from .runtime import Runtime
        from .settings import Settings

        settings = Settings.build(host=args.host, port=args.port, data_dir=args.data, public_url=args.public_url,
                                  monitor=args.monitor, allowed_origins=tuple(args.allow_origin or ()) or None,
                                  min_free_mb=args.min_free_mb, protocols_dir=args.protocols, database_url=url,
                                  db_pool_size=args.db_pool_size)
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
        rt = Runtime(settings, lock)
    except BaseException:
        sock.close()
        if lock is not None:
            lock.release()
        raise
    if args.worker is not None:  # a child of --workers (server.workers): the parent printed the rest
        print(f"worker {args.worker} serving on http://{settings.host}:{settings.port}", flush=True)
        uvicorn.Server(uvicorn_config(app_module.create_app(settings, rt), settings)).run(sockets=[sock])
        return 0
    if rt.generated_token:
        print(f"experimenter token (shown once, stored hashed): {rt.generated_token}", flush=True)
    if rt.recovered:
        print(f"recovered after an unclean stop: trial(s) {rt.recovered} marked interrupted", flush=True)
    if not rt.health.ok:
        print(f"warning: {rt.health.message()}; free space or --min-free-mb (now {settings.min_free_mb:g})",
              flush=True)
    p = rt.store.first_unstarted_participant(rt.default_study_id) or rt.enroll(rt.default_study_id)
    print(f"participant link: {rt.participant_url(p['token'])}", flush=True)
    where = settings.data_dir if not rt.store.shared else settings.store_target
    print(f"serving on http://{settings.host}:{settings.port} (API docs at /docs), data in {where}", flush=True)
    if settings.monitor:
        print("3D monitor: starts with the server; its URL is at GET /api/monitor (experimenter)", flush=True)
    uvicorn.Server(uvicorn_config(app_module.create_app(settings, rt), settings)).run(sockets=[sock])
    return 0


def token(args: argparse.Namespace) -> int:
    """Replace the stored experimenter token (the server must be stopped: the folder is locked)."""
    import os

    from .admin_token import ADMIN_HASH_KEY, hash_token, new_token
    from .settings import ADMIN_TOKEN_ENV, Settings
    from records.backends import open_store

    url = database_url(args)
    with contextlib.nullcontext() if shared_store(url) else DataLock.acquire(args.data, "hsc token --reset"):
        target = Settings(data_dir=args.data, database_url=url).store_target
        if not target.shared and not target.path.is_file():
            raise ValueError(f"no platform data in {args.data!r} ({target.path} is missing): `hsc serve --data "
                             f"{args.data}` creates it, with a token")
        given = os.environ.get(ADMIN_TOKEN_ENV)
        if given is not None and len(given) < 16:
            raise ValueError(f"{ADMIN_TOKEN_ENV} must have at least 16 characters, found {len(given)}")
        new = given or new_token()
        store = open_store(target)
        try:
            store.set_config(ADMIN_HASH_KEY, hash_token(new))
        finally:
            store.close()
    if given:
        print(f"the experimenter token stored in {args.data} is now {ADMIN_TOKEN_ENV}'s", flush=True)
    else:
        print(f"new experimenter token (shown once, stored hashed): {new}", flush=True)
    return 0


def bot(args: argparse.Namespace) -> int:
    from .bot import play

    res = asyncio.run(play(args.url, args.token, skill=args.skill, seed=args.seed, learning=args.learning,
                           max_trials=args.trials, keep_states=False, progress=lambda s: print(s, flush=True),
                           consent=args.consent))
    print("protocol complete" if res.done else f"stopped after {len(res.trials)} trial(s) "
          f"(close code {res.close_code})", flush=True)
    return 0 if res.done or args.trials else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="hsc", description="hybrid shared control experiment platform")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="run the platform (participant pages, WebSocket, REST API)")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--data", default="data", help="data folder (SQLite database); default ./data")
    s.add_argument("--public-url", default=None, help="base URL in participant links (behind a proxy)")
    s.add_argument("--no-monitor", dest="monitor", action="store_false",
                   help="do not start the viser 3D monitor (on by default)")
    s.add_argument("--allow-origin", action="append", metavar="ORIGIN",
                   help="another page origin (scheme://host[:port]) that may open the participant WebSocket, "
                        "besides the public URL's; repeatable")
    s.add_argument("--min-free-mb", type=float, default=None,
                   help="no new trial starts while the data folder has less free space (default 200)")
    s.add_argument("--protocols", default=None, metavar="DIR",
                   help="folder of protocol files (*.toml) the dashboard creates studies from; default the shipped "
                        "studies/")
    s.add_argument("--database", default=None, metavar="URL",
                   help="the store: sqlite:///path or postgresql://user@host/dbname (also HSC_DATABASE_URL); "
                        "default: the data folder's SQLite file")
    s.add_argument("--workers", type=int, default=1, metavar="N",
                   help="server processes sharing the port, each with its own 30 Hz clock (N > 1 needs a "
                        "PostgreSQL --database); default 1")
    s.add_argument("--db-pool-size", type=int, default=None, metavar="N",
                   help="PostgreSQL connections each worker's pool may open (default 10; docs/scaling.md)")
    s.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)  # a child of --workers
    s.set_defaults(func=serve)
    t = sub.add_parser("token", help="replace the stored experimenter token (with the server stopped)")
    t.add_argument("--reset", action="store_true", required=True,
                   help="store a new token: HSC_ADMIN_TOKEN if set, else a generated one (printed once)")
    t.add_argument("--data", default="data", help="data folder; default ./data")
    t.add_argument("--database", default=None, metavar="URL", help="the store, as for serve (also HSC_DATABASE_URL)")
    t.set_defaults(func=token)
    b = sub.add_parser("bot", help="play a participant's protocol with a simulated human")
    b.add_argument("--url", required=True, help="http://host:port or ws://host:port")
    b.add_argument("--token", required=True, help="participant token")
    b.add_argument("--skill", type=float, default=0.5, help="novice skill in [0, 1]")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--learning", type=float, default=0.0, help="skill gap closed per trial, [0, 1)")
    b.add_argument("--trials", type=int, default=None, help="stop after this many trials")
    b.add_argument("--no-consent", dest="consent", action="store_false",
                   help="do not agree to the study's consent page when asked (default: agree, as a participant would)")
    b.set_defaults(func=bot)
    from studies.cli import add_study_commands  # simulate, export, analyze

    add_study_commands(sub)
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # what `hsc serve --workers` gives its children
    try:
        return args.func(args)
    except (DataFolderBusy, PortBusy) as exc:
        print(f"hsc: error: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"hsc: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `hsc analyze | head`: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the interpreter's final flush does not fail too
        return 0


if __name__ == "__main__":
    sys.exit(main())

"""``hsc serve`` and ``hsc bot``."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys

from .settings import Settings


def uvicorn_config(app, settings: Settings, **extra):
    """uvicorn settings the platform relies on: no per-message deflate, bounded frames, uvloop,
    and uvicorn's sans-I/O WebSocket protocol with the session fast paths (server.socket_protocol)."""
    import uvicorn

    from .socket_protocol import SessionSocketProtocol

    try:
        import uvloop  # noqa: F401

        loop = "uvloop"
    except ImportError:
        loop = "asyncio"
    return uvicorn.Config(app, host=settings.host, port=settings.port, ws_per_message_deflate=False,
                          ws_max_size=settings.max_message_bytes, loop=loop, ws=SessionSocketProtocol,
                          log_level="warning", **extra)


def serve(args: argparse.Namespace) -> int:
    import uvicorn

    from . import app as app_module
    from .runtime import Runtime

    settings = Settings.build(host=args.host, port=args.port, data_dir=args.data, public_url=args.public_url,
                              monitor=args.monitor)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    rt = Runtime(settings)
    if rt.generated_token:
        print(f"experimenter token (shown once, stored hashed): {rt.generated_token}", flush=True)
    if rt.recovered:
        print(f"recovered after an unclean stop: trial(s) {rt.recovered} marked interrupted", flush=True)
    p = rt.store.first_unstarted_participant(rt.default_study_id) or rt.enroll(rt.default_study_id)
    print(f"participant link: {rt.participant_url(p['token'])}", flush=True)
    print(f"serving on http://{settings.host}:{settings.port} (API docs at /docs), data in {settings.data_dir}",
          flush=True)
    if settings.monitor:
        print("3D monitor: starts with the server; its URL is at GET /api/monitor (experimenter)", flush=True)
    uvicorn.Server(uvicorn_config(app_module.create_app(settings, rt), settings)).run()
    return 0


def bot(args: argparse.Namespace) -> int:
    from .bot import play

    res = asyncio.run(play(args.url, args.token, skill=args.skill, seed=args.seed, learning=args.learning,
                           max_trials=args.trials, keep_states=False, progress=lambda s: print(s, flush=True)))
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
    s.set_defaults(func=serve)
    b = sub.add_parser("bot", help="play a participant's protocol with a simulated human")
    b.add_argument("--url", required=True, help="http://host:port or ws://host:port")
    b.add_argument("--token", required=True, help="participant token")
    b.add_argument("--skill", type=float, default=0.5, help="novice skill in [0, 1]")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--learning", type=float, default=0.0, help="skill gap closed per trial, [0, 1)")
    b.add_argument("--trials", type=int, default=None, help="stop after this many trials")
    b.set_defaults(func=bot)
    from studies.cli import add_study_commands  # simulate, export, analyze

    add_study_commands(sub)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"hsc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

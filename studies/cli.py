"""``hsc simulate``, ``hsc export`` and ``hsc analyze`` (registered by ``server.cli``)."""

from __future__ import annotations

import argparse
import json
import sys


def _store(data: str, must_exist: bool = True, database: str | None = None, env: bool = True):
    """The data folder's SQLite store, or the store ``--database`` (or ``HSC_DATABASE_URL``,
    with ``env``) names."""
    import os

    from records.backends import open_store
    from records.db import URL_ENV
    from records.store import Store, db_path

    url = database or (os.environ.get(URL_ENV) if env else None)
    if url:
        return open_store(url)
    path = db_path(data)
    if must_exist and not path.is_file():
        raise ValueError(f"no study data in {data!r} ({path} is missing); run `hsc simulate --data {data}` "
                         "or `hsc serve --data ...` first")
    return Store(path)


def _pick_study(store, study: int | None) -> int:
    """The given study, else the most recently created one that has completed trials."""
    if study is not None:
        store.get_study(study)
        return study
    from records.status import TrialStatus

    latest = store.latest_study_with(TrialStatus.COMPLETED)
    if latest is None:
        raise ValueError("no study with completed trials in this data folder; give --study ID")
    return latest


def simulate(args: argparse.Namespace) -> int:
    from .protocol import load
    from .simulate import simulate_study, skills, text_progress

    skills(args.participants, tuple(args.skills))  # a bad range fails before the data folder is touched
    if args.rtt_ms is not None:
        return _simulate_rtts(args)
    protocol = load(args.protocol)
    if args.trials is not None:
        protocol = protocol.with_overrides({"trials_per_condition": args.trials})
    store = _store(args.data, must_exist=False, database=args.database, env=False)  # never by surprise
    try:
        res = simulate_study(store, protocol, participants=args.participants, seed=args.seed, name=args.name,
                             learning=args.learning, progress=None if args.quiet else text_progress(participants=args.participants),
                             skill_range=tuple(args.skills), population_kind=args.population)
    finally:
        store.close()
    print(f"study {res.study['id']} {res.study['name']!r}: {res.participants} participants, {res.trials} trials, "
          f"{res.ticks} ticks ({res.simulated_s:.0f} s of trials) in {res.wall_s:.1f} s = "
          f"{res.speedup:.0f}x real time; data in {args.data}", flush=True)
    return 0


def _simulate_rtts(args: argparse.Namespace) -> int:
    """``hsc simulate --rtt-ms 0,100,200``: one study a round trip, then the table (studies.rtt_sweep)."""
    from .protocol import load
    from .rtt_sweep import parse_rtts, sweep, table_lines
    from .simulate import text_progress

    rtts = parse_rtts(args.rtt_ms)
    protocol = load(args.protocol)
    if args.trials is not None:
        protocol = protocol.with_overrides({"trials_per_condition": args.trials})
    store = _store(args.data, must_exist=False, database=args.database, env=False)
    try:
        rows = sweep(store, protocol, rtts, name=args.name, participants=args.participants, seed=args.seed,
                     learning=args.learning, skill_range=tuple(args.skills), population_kind=args.population,
                     progress=None if args.quiet else text_progress(participants=args.participants))
    finally:
        store.close()
    print(f"{args.participants} simulated participants of protocol {protocol.name!r} (seed {args.seed}) behind "
          f"each round trip, added to their reaction delays; studies {sorted({r['study'] for r in rows})} in "
          f"{args.data}:")
    print("\n".join(table_lines(rows)), flush=True)
    return 0


def export(args: argparse.Namespace) -> int:
    from .results import export as export_chunks

    if args.ticks and args.table not in (None, "ticks"):
        raise ValueError(f"give either --ticks or --table {args.table}, not both")
    if args.package and (args.out or args.table or args.ticks or args.format != "csv"):
        raise ValueError("--package writes every table as CSV with datapackage.json; give it without "
                         "--out, --table, --ticks and --format")
    table = args.table or ("ticks" if args.ticks else "trials")
    store = _store(args.data, database=args.database)
    try:
        sid = _pick_study(store, args.study)
        if args.package:
            from .datapackage import write_package

            files = write_package(store, sid, args.package)
            print(f"wrote study {sid}: {', '.join(f.name for f in files)} in {args.package} "
                  "(frictionless validate datapackage.json checks them)", file=sys.stderr)
            return 0
        out = open(args.out, "w", newline="") if args.out else sys.stdout
        try:
            for chunk in export_chunks(store, sid, args.format, table=table):
                out.write(chunk)
        except BrokenPipeError:  # `hsc export | head`: the reader is gone, not an error
            sys.stdout = None
            return 0
        finally:
            if args.out:
                out.close()
    finally:
        store.close()
    if args.out:
        print(f"wrote study {sid} ({table}, {args.format}) to {args.out}",
              file=sys.stderr)
    return 0


def analyze(args: argparse.Namespace) -> int:
    from .results import analyze_study

    store = _store(args.data, database=args.database)
    try:
        res = analyze_study(store, _pick_study(store, args.study), exclude_latency=args.exclude_latency)
    finally:
        store.close()
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    from .report import report

    print("\n".join(report(res)))
    return 0


def add_study_commands(sub) -> None:
    sm = sub.add_parser("simulate", help="run a whole study offline with simulated participants")
    sm.add_argument("--data", default="data", help="data folder (SQLite database); default ./data")
    sm.add_argument("--database", default=None, metavar="URL", help="a store URL instead of the data folder's file")
    sm.add_argument("--participants", type=int, default=6)
    sm.add_argument("--seed", type=int, default=0)
    sm.add_argument("--protocol", default="paper", help="shipped protocol name or path of a .toml file")
    sm.add_argument("--trials", type=int, default=None, help="override trials per condition")
    sm.add_argument("--learning", type=float, default=0.003,
                    help="skill gap closed per trial, [0, 1); default 0.003 (~9%% of it over 30 trials)")
    sm.add_argument("--name", default=None, help="study name (default simulated-PROTOCOL-seedN)")
    sm.add_argument("--population", choices=("mixed", "scaled"), default="mixed",
                    help="simulated novices: mixed (default: too-fast descent, over-steering, gains of their own, "
                         "over-reaction and the original family, with reaction delays and tremor) or scaled (the "
                         "original family)")
    sm.add_argument("--skills", type=float, nargs=2, default=(0.0, 0.6), metavar=("LO", "HI"),
                    help="initial skills spread evenly over [LO, HI] (1 = the expert); default 0 0.6")
    sm.add_argument("--rtt-ms", default=None, metavar="MS,MS,...",
                    help="simulate the study once per round trip (ms, e.g. 0,100,200: the participants' path, added "
                         "to their reaction delays) and print J_ratio, theta_avg, crashes and the hybrid's advantage "
                         "per condition and round trip (docs/latency.md)")
    sm.add_argument("--quiet", action="store_true", help="no progress bar")
    sm.set_defaults(func=simulate)
    ex = sub.add_parser("export", help="write a study's table (trials, ticks, questionnaires, participants) as "
                                       "CSV or JSON")
    ex.add_argument("--data", default="data")
    ex.add_argument("--database", default=None, metavar="URL", help="a store URL instead of the data folder's file (also HSC_DATABASE_URL)")
    ex.add_argument("--study", type=int, default=None, help="study id (default: the latest with data)")
    ex.add_argument("--format", choices=("csv", "json"), default="csv")
    ex.add_argument("--ticks", action="store_true", help="per-tick samples (long format) instead of trials")
    ex.add_argument("--table", choices=("trials", "ticks", "questionnaires", "participants"), default=None,
                    help="which table: trials (default), ticks, questionnaires (one row per answered item), "
                         "participants (status, panel IDs, consent)")
    ex.add_argument("--out", default=None, help="file to write (default: stdout)")
    ex.add_argument("--package", default=None, metavar="DIR",
                    help="write every table as CSV into DIR with a Frictionless datapackage.json (the codebook: "
                         "each column's type, unit and meaning)")
    ex.set_defaults(func=export)
    an = sub.add_parser("analyze", help="statistics of a study (ANOVA, pairwise, authority vs skill)")
    an.add_argument("--data", default="data")
    an.add_argument("--database", default=None, metavar="URL", help="a store URL instead of the data folder's file (also HSC_DATABASE_URL)")
    an.add_argument("--study", type=int, default=None, help="study id (default: the latest with data)")
    an.add_argument("--json", action="store_true", help="print the full result as JSON")
    an.add_argument("--exclude-latency", action="store_true",
                    help="leave out the participants whose round trip or frame rate was above the protocol's "
                         "[requirements] limits during the study (docs/latency.md)")
    an.set_defaults(func=analyze)

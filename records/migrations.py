"""Schema versions: one list of migrations, run on SQLite and on PostgreSQL when a store opens.

Each :class:`Migration` has a version (ascending), a name, and what it does: ``ddl``, SQL in
the dialect-neutral form of :data:`records.schema.SCHEMA` (types ``{id}``, ``{int}``,
``{real}``, ``{blob}``), run on both databases in one transaction with the row that records it
in ``schema_migrations``; or, where the two databases need different steps, ``sqlite`` and
``postgresql`` functions ``(store)`` that run their own transactions and are idempotent (a
crash between one and the row that records it runs it again). A store opens only after every migration of this
list has been applied; N processes opening one PostgreSQL store at once apply each migration
once (they take an advisory lock first). SQLite's ``PRAGMA user_version`` follows the
latest version, as in the releases before this table.

**Adding a schema change** (a table, a column, an index): append a ``Migration`` with the next
version and ``ddl`` such as ``ALTER TABLE participants ADD COLUMN consent_at {real}``; never
edit an applied one. Test it on both databases (``tests/records/test_migrations.py``: the
``store`` fixture runs every store test on both). Why not Alembic: the store is plain SQL on
``sqlite3`` and ``psycopg`` (no SQLAlchemy engine to hand it), its data migrations (SQLite's
earlier tick layouts, numpy code; version 9's rewrite of stored protocols,
``records.protocol_spellings``) are Python either way, and this runner is a page long.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass

from . import protocol_spellings, schema
from .db import POSTGRESQL

VERSIONS_TABLE = """
CREATE TABLE IF NOT EXISTS schema_migrations (
    version {int} PRIMARY KEY, name TEXT NOT NULL, applied_at {real} NOT NULL);
"""


#: Version 6 (issue 24): the device check's attempts and the columns it and the latency summary add.
SCREENINGS = """
CREATE TABLE IF NOT EXISTS screenings (
    id {id}, participant_id {int} NOT NULL REFERENCES participants(id),
    study_id {int} NOT NULL REFERENCES studies(id), attempt {int} NOT NULL, passed {int} NOT NULL,
    reasons TEXT NOT NULL, figures TEXT NOT NULL, t_wall {real} NOT NULL);
CREATE INDEX IF NOT EXISTS screenings_by_participant ON screenings (participant_id, attempt);
"""
LATENCY_COLUMNS = (("participants", "screened_out_at", "{real}"), ("participants", "screened_out_reason", "TEXT"),
                   ("trials", "latency", "TEXT"))


def _sqlite_add(store, ddl: str, columns) -> None:
    """SQLite has no ADD COLUMN IF NOT EXISTS: ``ddl`` (idempotent), then the columns not there yet."""
    with store.tx(immediate=True) as tx:
        for statement in _statements(store.dialect.ddl(ddl)):
            tx.execute(statement)
        for table, col, decl in columns:
            if col not in {r[1] for r in tx.execute(f"PRAGMA table_info({table})")}:
                tx.execute(f"ALTER TABLE {table} ADD COLUMN {col} {store.dialect.ddl(decl)}")


@dataclass(frozen=True)
class Migration:
    version: int
    name: str
    ddl: str = ""
    sqlite: Callable | None = None  # (store) -> None, instead of ddl on SQLite
    postgresql: Callable | None = None  # (store) -> None, instead of ddl on PostgreSQL


def _pg_layout(store) -> None:
    with store.tx(immediate=True) as tx:
        tx.executescript(store.dialect.ddl(schema.SCHEMA) + schema.INDEXES + schema.PG_TRIGGERS)


WORKERS_TABLE = """
CREATE TABLE IF NOT EXISTS workers (
    worker TEXT PRIMARY KEY, sessions {int} NOT NULL, monitor_link TEXT, seen_at {real} NOT NULL);
"""


def _v7(store, pg: bool) -> None:
    """trials.dropped_ticks (a column only if missing: a database made from today's schema file
    has it) and the workers table."""
    with store.tx(immediate=True) as tx:
        if pg:
            tx.execute("ALTER TABLE trials ADD COLUMN IF NOT EXISTS dropped_ticks BIGINT NOT NULL DEFAULT 0")
        elif "dropped_ticks" not in {r[1] for r in tx.execute("PRAGMA table_info(trials)")}:
            tx.execute("ALTER TABLE trials ADD COLUMN dropped_ticks INTEGER NOT NULL DEFAULT 0")
        for statement in _statements(store.dialect.ddl(WORKERS_TABLE)):
            tx.execute(statement)


#: Every schema version, oldest first. Versions 0-3 were SQLite's layouts before this table
#: (``PRAGMA user_version``; 3: issue 16's online studies): version 3 here creates that layout or
#: converts the earlier ones (records.schema), on PostgreSQL the same tables.
MIGRATIONS: tuple[Migration, ...] = (
    Migration(3, "tick blocks with their participant and the ownership trigger; online studies",
              sqlite=schema.sqlite_layout, postgresql=_pg_layout),
    Migration(4, "the workers' live sessions (records.live)", ddl="""
CREATE TABLE IF NOT EXISTS live_sessions (
    participant_id {int} PRIMARY KEY, worker TEXT NOT NULL, data TEXT NOT NULL, seen_at {real} NOT NULL);
CREATE INDEX IF NOT EXISTS live_sessions_by_worker ON live_sessions (worker);
"""),
    Migration(5, "enrollment counters: an index is never given twice, not even after a deletion", ddl="""
CREATE TABLE IF NOT EXISTS enrollment_counters (
    study_id {int} NOT NULL REFERENCES studies(id), role TEXT NOT NULL, next_index {int} NOT NULL,
    PRIMARY KEY (study_id, role));
INSERT INTO enrollment_counters (study_id, role, next_index)
    SELECT study_id, role, MAX(enrollment_index) + 1 FROM participants GROUP BY study_id, role;
"""),
    Migration(6, "rate-limit counters shared by every worker (records.buckets)", ddl="""
CREATE TABLE IF NOT EXISTS rate_buckets (
    kind TEXT NOT NULL, key TEXT NOT NULL, tokens {real} NOT NULL, at {real} NOT NULL, PRIMARY KEY (kind, key));
"""),
    Migration(7, "ticks dropped past the writer's memory bound, counted per trial; the workers' heartbeat "
                 "and 3D-monitor links (records.live)", sqlite=lambda store: _v7(store, False),
              postgresql=lambda store: _v7(store, True)),
    Migration(8, "latency: the device and connection check (screenings, screened out) and the page's latency "
                 "summary of each trial", ddl=SCREENINGS + "".join(
                     f"ALTER TABLE {t} ADD COLUMN IF NOT EXISTS {c} {d};\n" for t, c, d in LATENCY_COLUMNS),
              sqlite=lambda store: _sqlite_add(store, SCREENINGS, LATENCY_COLUMNS)),
    Migration(9, "stored protocols in today's spelling (trials_per_condition, trial_steps, ordering, "
                 "condition_params; records.protocol_spellings)", sqlite=protocol_spellings.migrate,
              postgresql=protocol_spellings.migrate),
)
LATEST = MIGRATIONS[-1].version


def _statements(sql: str):
    """The statements of ``sql`` one by one (sqlite3's executescript would commit the open transaction)."""
    buf = ""
    for line in sql.splitlines(keepends=True):
        buf += line
        if sqlite3.complete_statement(buf):
            yield buf
            buf = ""
    if buf.strip():
        yield buf


def apply(store, migrations: tuple[Migration, ...] = MIGRATIONS) -> list[int]:
    """Apply those of ``migrations`` the store has not recorded; returns their versions."""
    pg = store.dialect.name == POSTGRESQL
    with store.exclusive():
        c = store.conn()
        c.executescript(store.dialect.ddl(VERSIONS_TABLE))
        done = {r[0] for r in c.execute("SELECT version FROM schema_migrations").fetchall()}
        applied = []
        for m in sorted(migrations, key=lambda m: m.version):
            if m.version in done:
                continue
            special = m.postgresql if pg else m.sqlite
            if special is not None:
                special(store)
            with store.tx(immediate=True) as tx:
                if special is None and pg:
                    tx.executescript(store.dialect.ddl(m.ddl))
                elif special is None:
                    for statement in _statements(store.dialect.ddl(m.ddl)):
                        tx.execute(statement)
                tx.execute("INSERT INTO schema_migrations (version, name, applied_at) VALUES (?, ?, ?)",
                           (m.version, m.name, time.time()))
            applied.append(m.version)
        if not pg and migrations and c.execute("PRAGMA user_version").fetchone()[0] != max(done | set(applied)):
            c.execute(f"PRAGMA user_version = {max(done | set(applied))}")
    return applied

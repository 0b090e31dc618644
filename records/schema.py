"""The database's tables, written once for both databases, and the conversion of SQLite
databases of earlier releases.

:data:`SCHEMA` (column types as ``{id}``, ``{int}``, ``{real}``, ``{blob}``, see
:class:`records.db.Dialect`) and the tick-ownership trigger (:data:`TRIGGERS` on SQLite,
:data:`PG_TRIGGERS` on PostgreSQL) are schema version 2, the first entry of
:data:`records.migrations.MIGRATIONS`, which runs them. On SQLite that version also converts
the layouts of earlier releases; each step is idempotent and atomic (one transaction, or one
statement), so a crash in the middle of it leaves a database the next open migrates again:

1. ``participants`` without the withdrawal columns: columns added.
2. ``ticks`` (first release, one row per tick) and ``tick_blocks`` without ``participant_id``
   (blocks of 8 ticks in a WITHOUT ROWID table, whose 1.5 KB rows spilled to overflow pages:
   ~3x the data in pages): copied into the current ``tick_blocks`` in blocks of
   ``records.ticks.BLOCK`` ticks, each under its trial's participant; then the old table is dropped.

3. Running a study online (issue 16): ``studies`` gets its public link (``slug``,
   ``link_open``), ``participants`` their panel IDs (``external_id``, ``panel``), consent
   (``consented_at``, ``consent_digest``, ``declined_at``) and ``completion_shown_at``: columns added
   (:data:`ADDED_COLUMNS`); the new tables ``declines``, ``answers`` and ``audit`` and their
   indexes are in :data:`SCHEMA` (``IF NOT EXISTS``).

The trigger that refuses blocks of ended trials is created after the copies (``TRIGGERS``).
"""

from __future__ import annotations

import logging
import sqlite3

import numpy as np

from . import ticks
from .db import SQLITE_DIALECT
from .status import TrialStatus

log = logging.getLogger("hsc.store")

SCHEMA = """
CREATE TABLE IF NOT EXISTS config (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS studies (
    id {id}, name TEXT NOT NULL UNIQUE, protocol TEXT NOT NULL,
    expert TEXT, seed {int} NOT NULL, is_default {int} NOT NULL DEFAULT 0,
    created_at {real} NOT NULL, slug TEXT, link_open {int} NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS participants (
    id {id}, study_id {int} NOT NULL REFERENCES studies(id),
    token TEXT NOT NULL UNIQUE, role TEXT NOT NULL, enrollment_index {int} NOT NULL,
    condition_order TEXT NOT NULL, seed {int} NOT NULL, created_at {real} NOT NULL,
    withdrawn_at {real}, withdrawn_reason TEXT,
    external_id TEXT, panel TEXT, consented_at {real}, consent_digest TEXT, declined_at {real}, completion_shown_at {real},
    UNIQUE (study_id, role, enrollment_index));
CREATE TABLE IF NOT EXISTS trials (
    id {id}, participant_id {int} NOT NULL REFERENCES participants(id),
    study_id {int} NOT NULL REFERENCES studies(id), idx {int} NOT NULL, attempt {int} NOT NULL,
    block {int} NOT NULL, condition TEXT NOT NULL, status TEXT NOT NULL, x0 TEXT NOT NULL,
    seed {int} NOT NULL, "T" {int} NOT NULL, dt {real} NOT NULL, created_at {real} NOT NULL,
    started_at {real}, ended_at {real}, end_reason TEXT, metrics TEXT,
    UNIQUE (participant_id, idx, attempt));
CREATE INDEX IF NOT EXISTS trials_by_study ON trials (study_id, participant_id, idx);
CREATE TABLE IF NOT EXISTS tick_blocks (
    id {id}, trial_id {int} NOT NULL, participant_id {int} NOT NULL,
    k0 {int} NOT NULL, n {int} NOT NULL, data {blob} NOT NULL);
CREATE UNIQUE INDEX IF NOT EXISTS tick_blocks_by_trial ON tick_blocks (trial_id, k0);
CREATE TABLE IF NOT EXISTS events (
    id {id}, participant_id {int} NOT NULL, trial_id {int},
    t_wall {real} NOT NULL, kind TEXT NOT NULL, data TEXT);
CREATE INDEX IF NOT EXISTS events_by_participant ON events (participant_id, id);
CREATE TABLE IF NOT EXISTS expert_models (
    id {id}, study_id {int} NOT NULL REFERENCES studies(id), version {int} NOT NULL,
    model TEXT NOT NULL, created_at {real} NOT NULL, UNIQUE (study_id, version));
CREATE TABLE IF NOT EXISTS declines (
    id {id}, study_id {int} NOT NULL REFERENCES studies(id), t_wall {real} NOT NULL,
    consent_digest TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS declines_by_study ON declines (study_id);
CREATE TABLE IF NOT EXISTS answers (
    id {id}, participant_id {int} NOT NULL REFERENCES participants(id),
    study_id {int} NOT NULL REFERENCES studies(id), questionnaire TEXT NOT NULL, block {int} NOT NULL,
    condition TEXT, item TEXT NOT NULL, value {real}, text TEXT, t_wall {real} NOT NULL);
CREATE UNIQUE INDEX IF NOT EXISTS answers_by_participant ON answers (participant_id, questionnaire, block, item);
CREATE INDEX IF NOT EXISTS answers_by_study ON answers (study_id, participant_id);
CREATE TABLE IF NOT EXISTS audit (
    id {id}, t_wall {real} NOT NULL, action TEXT NOT NULL, study_id {int},
    participant_id {int}, detail TEXT);
"""
#: Indexes on columns that step 3 adds to older tables (created after the columns exist).
INDEXES = """
CREATE UNIQUE INDEX IF NOT EXISTS studies_by_slug ON studies (slug);
CREATE UNIQUE INDEX IF NOT EXISTS participants_by_external ON participants (study_id, external_id);
"""
#: Columns added to the tables of earlier layouts: steps 1 and 3.
ADDED_COLUMNS = {
    "participants": (("withdrawn_at", "REAL"), ("withdrawn_reason", "TEXT"), ("external_id", "TEXT"),
                     ("panel", "TEXT"), ("consented_at", "REAL"), ("consent_digest", "TEXT"),
                     ("declined_at", "REAL"), ("completion_shown_at", "REAL")),
    "studies": (("slug", "TEXT"), ("link_open", "INTEGER NOT NULL DEFAULT 0")),
}
#: Created after the migrations (which copy the ticks of finished trials). A block whose trial
#: does not exist, belongs to another participant, or has ended is not stored (RAISE(IGNORE):
#: the statement goes on, and the writer counts the blocks refused).
TRIGGERS = f"""
CREATE TRIGGER IF NOT EXISTS tick_blocks_own_trial BEFORE INSERT ON tick_blocks
WHEN NOT EXISTS (SELECT 1 FROM trials WHERE id = NEW.trial_id AND participant_id = NEW.participant_id
                 AND status IN ('{TrialStatus.CREATED.value}', '{TrialStatus.RUNNING.value}'))
BEGIN SELECT RAISE(IGNORE); END;
"""
#: The same rule on PostgreSQL (a refused row is skipped, as RAISE(IGNORE) does; COPY counts
#: only the rows stored). A block that repeats a stored (trial, k0) replaces it, as SQLite's
#: INSERT OR REPLACE does: a retried write never fails on the unique index.
PG_TRIGGERS = f"""
CREATE OR REPLACE FUNCTION tick_blocks_own_trial() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF NOT EXISTS (SELECT 1 FROM trials WHERE id = NEW.trial_id AND participant_id = NEW.participant_id
                   AND status IN ('{TrialStatus.CREATED.value}', '{TrialStatus.RUNNING.value}')) THEN
        RETURN NULL;
    END IF;
    DELETE FROM tick_blocks WHERE trial_id = NEW.trial_id AND k0 = NEW.k0;
    RETURN NEW;
END $$;
DROP TRIGGER IF EXISTS tick_blocks_own_trial ON tick_blocks;
CREATE TRIGGER tick_blocks_own_trial BEFORE INSERT ON tick_blocks
    FOR EACH ROW EXECUTE FUNCTION tick_blocks_own_trial();
"""
INSERT_BLOCK = "INSERT OR REPLACE INTO tick_blocks (trial_id, participant_id, k0, n, data) VALUES (?, ?, ?, ?, ?)"
LEGACY_BLOCKS = "tick_blocks_v1"


def _has_table(c: sqlite3.Connection, name: str) -> bool:
    return c.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)).fetchone() is not None


def _columns(c: sqlite3.Connection, table: str) -> set[str]:
    return {r[1] for r in c.execute(f"PRAGMA table_info({table})")}


def sqlite_layout(store) -> None:
    """Bring a SQLite database to :data:`SCHEMA` + :data:`TRIGGERS` (see the module docstring)."""
    c = store.conn()
    if _has_table(c, "tick_blocks") and "participant_id" not in _columns(c, "tick_blocks"):
        c.execute(f"ALTER TABLE tick_blocks RENAME TO {LEGACY_BLOCKS}")  # out of the new table's way
    c.executescript(SQLITE_DIALECT.ddl(SCHEMA))
    if _has_table(c, "ticks") or _has_table(c, LEGACY_BLOCKS):  # the copies hold ticks of ended trials
        c.execute("DROP TRIGGER IF EXISTS tick_blocks_own_trial")
    for table, added in ADDED_COLUMNS.items():
        cols = _columns(c, table)
        for col, decl in added:
            if col not in cols:
                c.execute(f"ALTER TABLE {table} ADD COLUMN {col} {decl}")
    c.executescript(INDEXES)
    if _has_table(c, "ticks"):
        _copy(store, "ticks", _rows_of_tick_table)
    if _has_table(c, LEGACY_BLOCKS):
        _copy(store, LEGACY_BLOCKS, _rows_of_legacy_blocks)
    c.executescript(TRIGGERS)


def _rows_of_tick_table(c: sqlite3.Connection):
    """(trial_id, rows (n, ticks.WIDTH) float64) per trial, from the first release's ``ticks``."""
    first = ticks.COLUMNS[:1 + ticks.LAYOUT_WIDTHS[0]]  # that table's columns: the first layout's
    cur = c.execute(f"SELECT {', '.join(first)} FROM ticks ORDER BY trial_id, k")
    yield from _per_trial((r[0], ticks.widen(np.array(r[1:], dtype=ticks.DTYPE)[None, :])) for r in cur)


def _rows_of_legacy_blocks(c: sqlite3.Connection):
    cur = c.execute(f"SELECT trial_id, n, data FROM {LEGACY_BLOCKS} ORDER BY trial_id, k0")
    yield from _per_trial((tid, ticks.decode_block(n, data)) for tid, n, data in cur)


def _per_trial(pieces):
    tid, acc = None, []
    for t, rows in pieces:
        if t != tid and acc:
            yield tid, np.concatenate(acc)
            acc = []
        tid = t
        acc.append(rows)
    if acc:
        yield tid, np.concatenate(acc)


def reblock(rows: np.ndarray, size: int = ticks.BLOCK) -> list[tuple[int, int, bytes]]:
    """``(k0, n, data)`` blocks of at most ``size`` consecutive ticks of one trial's ``rows``
    (k in column 0, ascending); a gap in k starts a new block, a repeated k keeps its first copy."""
    k = rows[:, 0]
    keep = np.concatenate(([True], k[1:] > np.maximum.accumulate(k)[:-1])) if len(k) else np.zeros(0, bool)
    rows, k = rows[keep], k[keep]
    out = []
    starts = np.flatnonzero(np.concatenate(([True], np.diff(k) != 1))) if len(k) else []
    bounds = list(starts) + [len(k)]
    for a, b in zip(bounds, bounds[1:]):
        for i in range(a, b, size):
            j = min(i + size, b)
            out.append((int(k[i]), int(j - i), np.ascontiguousarray(rows[i:j], dtype=ticks.DTYPE).tobytes()))
    return out


def _copy(store, table: str, source) -> None:
    """Copy the ticks of ``table`` into ``tick_blocks`` and drop it, in one transaction."""
    n_ticks = 0
    with store.tx(immediate=True) as tx:
        owners = dict(tx.execute("SELECT id, participant_id FROM trials").fetchall())
        for tid, rows in source(tx):
            blocks = [(tid, owners.get(tid, 0), k0, n, data) for k0, n, data in reblock(rows)]
            tx.executemany(INSERT_BLOCK, blocks)
            n_ticks += sum(b[3] for b in blocks)
        tx.execute(f"DROP TABLE {table}")
    log.info("migrated %d ticks from %s to blocks of %d (the file keeps the freed pages: VACUUM returns them)",
             n_ticks, table, ticks.BLOCK)

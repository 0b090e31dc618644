"""The store: studies, participants, trials, ticks, session events, config - queries only.

:class:`Store` is SQLite (WAL, one file); :class:`records.pgstore.PgStore` is the same store
on PostgreSQL, which several server processes share (:func:`records.backends.open_store`
picks one by URL, :mod:`records.db`). The queries are written once for both; the schema is
:mod:`records.migrations`'.

Ticks are stored in blocks: one row of ``tick_blocks`` holds consecutive ticks of one trial
in the layout of :mod:`records.ticks`, so a 30 Hz session costs the database one row every
few ticks; :meth:`Store.iter_ticks` gives them back one dict per tick. The blocks are a rowid
table written in arrival order, so its pages fill up completely (a 4-tick block is 992 bytes:
four to a 4 KiB page), and a block is stored only under a trial that exists, belongs to the
block's participant and is still created or running (a trigger, :mod:`records.schema`, which
also migrates the databases of earlier layouts on open).
Thread-safe: every thread gets its own connection. The tick path never calls this module
directly; it goes through the server's batched writer (``server.writer.TickWriter``).
Rows come back as plain dicts (JSON columns decoded). What a study does with them (who counts
for the balancing, which trial runs next) is the studies' business, not the store's.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
import time
from pathlib import Path

from . import migrations
from .db import SQLITE_DIALECT, Target
from .leases import LocalLeases
from .live import LiveQueries
from .rows import NotFound, check_id, decode
from .online import OnlineQueries
from .row_types import ParticipantRow, StudyRow
from .screening import ScreeningQueries
from .status import Role, TrialStatus
from .trials import CONNECT_EVENT, TrialQueries


#: The database file in a data folder.
DB_NAME = "hsc.sqlite3"

UPSERT_CONFIG = "INSERT INTO config (key, value) VALUES (?, ?) ON CONFLICT (key) DO UPDATE SET value = excluded.value"


def db_path(folder: Path | str) -> Path:
    """The database file of a data folder."""
    return Path(folder) / DB_NAME


class Store(TrialQueries, OnlineQueries, LiveQueries, ScreeningQueries):
    """The platform database at ``path`` (created with its schema if missing)."""

    dialect = SQLITE_DIALECT
    #: Several processes may share this store (PostgreSQL); a SQLite file has one server.
    shared = False
    #: What a query raises when the database cannot be reached (PostgreSQL: down, restarting, no
    #: connection free); the server answers those with 503. A SQLite file is always there.
    unreachable_errors: tuple[type[Exception], ...] = ()

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.target = Target("sqlite", path=self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._all: list = []
        self._lock = threading.Lock()
        self.leases = LocalLeases()
        migrations.apply(self)

    # -- connections -------------------------------------------------------------------
    def conn(self) -> sqlite3.Connection:
        """This thread's connection (WAL, synchronous=NORMAL: survives kill -9)."""
        c = getattr(self._local, "conn", None)
        if c is None:
            c = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
            c.row_factory = sqlite3.Row
            c.execute("PRAGMA journal_mode=WAL")
            c.execute("PRAGMA synchronous=NORMAL")
            c.execute("PRAGMA foreign_keys=ON")
            self._local.conn = c
            with self._lock:
                self._all.append(c)
        return c

    def tx(self, immediate: bool = True):
        """Context manager: one transaction on this thread's connection. ``immediate``: it is
        serialised with every other immediate transaction of the store, in any process (a
        read-then-write such as an enrollment's count and insert)."""
        return _Tx(self.conn(), "BEGIN IMMEDIATE" if immediate else "BEGIN")

    def begin_write(self, conn) -> None:
        """Open the tick writer's batch transaction on ``conn`` (SQLite: the one writer's lock;
        PostgreSQL: a plain transaction, which does not wait for other processes' batches)."""
        conn.execute("BEGIN IMMEDIATE")

    def exclusive(self):
        """Context manager: this process alone changes the schema (SQLite: the file has one
        server, and each step is a transaction of its own)."""
        return contextlib.nullcontext()

    def stream_conn(self):
        """A connection of its own, for a reader that streams across threads (closed by it): a
        streamed response advances its generator on whichever worker thread is free, so the
        connection must not be tied to the thread that opened it (one reader at a time uses it)."""
        return sqlite3.connect(self.path, timeout=30.0, check_same_thread=False)

    def stream(self):
        """A connection for one streaming reader, opened now and closed at the end of its ``with``
        block (PostgreSQL: a pooled one, given back): one export reads on one connection."""
        return contextlib.closing(self.stream_conn())

    def holding(self):
        """Context manager: one connection for a block of work on this thread (the tick writer's
        batch); SQLite: the thread's own."""
        return contextlib.nullcontext(self.conn())

    def notify(self, kind: str, **fields) -> None:
        """Tell every worker of the store (:mod:`records.notices`); one SQLite server has no other."""

    def close(self) -> None:
        self.leases.close()
        with self._lock:
            for c in self._all:
                try:
                    c.close()
                except Exception:
                    pass
            self._all.clear()
        self._local = threading.local()

    # -- config --------------------------------------------------------------------------
    def get_config(self, key: str) -> str | None:
        row = self.conn().execute("SELECT value FROM config WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_config(self, key: str, value: str) -> None:
        with self.tx() as c:
            c.execute(UPSERT_CONFIG, (key, value))

    # -- studies -------------------------------------------------------------------------
    def create_study(self, name: str, protocol: dict, seed: int, expert: dict | None = None,
                     is_default: bool = False) -> StudyRow:
        with self.tx(immediate=True) as c:
            if c.execute("SELECT 1 FROM studies WHERE name = ?", (name,)).fetchone():
                raise ValueError(f"a study named {name!r} already exists; choose another name")
            sid = c.execute(
                "INSERT INTO studies (name, protocol, expert, seed, is_default, created_at) VALUES (?,?,?,?,?,?)"
                " RETURNING id", (name, json.dumps(protocol), None if expert is None else json.dumps(expert),
                                  int(seed), int(is_default), time.time())).fetchone()[0]
        return self.get_study(sid)

    def get_study(self, study_id: int) -> StudyRow:
        check_id("study", study_id)
        row = self.conn().execute("SELECT * FROM studies WHERE id = ?", (study_id,)).fetchone()
        if row is None:
            raise NotFound(f"no study with id {study_id}")
        return decode(row, ("protocol", "expert"))

    def list_studies(self) -> list[StudyRow]:
        rows = self.conn().execute("SELECT * FROM studies ORDER BY id").fetchall()
        return [decode(r, ("protocol", "expert")) for r in rows]

    def default_study(self) -> StudyRow | None:
        row = self.conn().execute("SELECT * FROM studies WHERE is_default = 1 ORDER BY id LIMIT 1").fetchone()
        return decode(row, ("protocol", "expert"))

    # -- participants --------------------------------------------------------------------
    def latest_study_with(self, status: TrialStatus) -> int | None:
        """The most recently created study that has a trial of ``status`` (None: no such study)."""
        row = self.conn().execute(
            "SELECT s.id FROM studies s WHERE EXISTS (SELECT 1 FROM trials t WHERE t.study_id = s.id"
            " AND t.status = ?) ORDER BY s.id DESC LIMIT 1", (status.value,)).fetchone()
        return None if row is None else int(row[0])

    def count_participants(self, study_id: int, role: str) -> int:
        """Participants of (study, role) now (deleted ones are not counted)."""
        return self.conn().execute("SELECT COUNT(*) FROM participants WHERE study_id = ? AND role = ?",
                                   (study_id, role)).fetchone()[0]

    def next_enrollment_index(self, study_id: int, role: str) -> int:
        """Take the next enrollment index of (study, role): call it inside the enrolling
        transaction (``tx(immediate=True)``, which serialises enrollments).

        An index is never given twice, not even after its participant was deleted: it comes from
        the study's counter (``enrollment_counters``), and never below the largest index stored
        (a participant inserted with an explicit index does not collide with the next one).
        """
        c = self.conn()
        row = c.execute("SELECT next_index FROM enrollment_counters WHERE study_id = ? AND role = ?",
                        (study_id, role)).fetchone()
        index = self.peek_enrollment_index(study_id, role)
        if row is None:
            c.execute("INSERT INTO enrollment_counters (study_id, role, next_index) VALUES (?, ?, ?)",
                      (study_id, role, index + 1))
        else:
            c.execute("UPDATE enrollment_counters SET next_index = ? WHERE study_id = ? AND role = ?",
                      (index + 1, study_id, role))
        return index

    def peek_enrollment_index(self, study_id: int, role: str) -> int:
        """The index the next enrollment of (study, role) takes, without taking it (the progress panel)."""
        c = self.conn()
        row = c.execute("SELECT next_index FROM enrollment_counters WHERE study_id = ? AND role = ?",
                        (study_id, role)).fetchone()
        stored = c.execute("SELECT COALESCE(MAX(enrollment_index) + 1, 0) FROM participants "
                           "WHERE study_id = ? AND role = ?", (study_id, role)).fetchone()[0]
        return max(stored, row[0] if row else 0)

    def add_participant(self, study_id: int, token: str, role: str, enrollment_index: int,
                        condition_order: list[str], seed: int) -> int:
        """Insert a participant (on this thread's connection: inside the caller's transaction,
        if one is open); returns its id."""
        return self.conn().execute(
            "INSERT INTO participants (study_id, token, role, enrollment_index, condition_order, seed, created_at)"
            " VALUES (?,?,?,?,?,?,?) RETURNING id",
            (study_id, token, role, enrollment_index, json.dumps(list(condition_order)), int(seed),
             time.time())).fetchone()[0]

    def participant_starts(self, study_id: int) -> list[dict]:
        """Every participant of the study with what a balancing rule looks at: ``role``,
        ``condition_order``, ``created_at``, ``withdrawn_at``, ``screened_out_at`` and ``started`` (a
        trial row or a connect event exists)."""
        rows = self.conn().execute(
            "SELECT role, condition_order, created_at, withdrawn_at, screened_out_at, (EXISTS (SELECT 1 FROM trials t WHERE "
            "t.participant_id = p.id) OR EXISTS (SELECT 1 FROM events e WHERE e.participant_id = p.id AND e.kind = ?))"
            " AS started FROM participants p WHERE study_id = ? ORDER BY id", (CONNECT_EVENT, study_id)).fetchall()
        return [{**decode(r, ("condition_order",)), "started": bool(r["started"])} for r in rows]

    def withdraw_participant(self, participant_id: int, reason: str | None = None) -> dict:
        """Mark a participant withdrawn (kept with all data; out of the balancing counts)."""
        check_id("participant", participant_id)
        with self.tx() as c:
            n = c.execute("UPDATE participants SET withdrawn_at = ?, withdrawn_reason = ? WHERE id = ?"
                          " AND withdrawn_at IS NULL", (time.time(), reason, participant_id)).rowcount
            if n != 1 and c.execute("SELECT 1 FROM participants WHERE id = ?", (participant_id,)).fetchone() is None:
                raise NotFound(f"no participant with id {participant_id}")
        return self.get_participant(participant_id)

    # -- expert models -------------------------------------------------------------------
    def add_expert_model(self, study_id: int, model: dict) -> dict:
        """Store a new version of the study's expert model and attach it to the study."""
        check_id("study", study_id)
        with self.tx(immediate=True) as c:
            if c.execute("SELECT 1 FROM studies WHERE id = ?", (study_id,)).fetchone() is None:
                raise NotFound(f"no study with id {study_id}")
            version = 1 + c.execute("SELECT COALESCE(MAX(version), 0) FROM expert_models WHERE study_id = ?",
                                    (study_id,)).fetchone()[0]
            model = {**model, "version": version}
            mid = c.execute("INSERT INTO expert_models (study_id, version, model, created_at) VALUES (?,?,?,?)"
                            " RETURNING id", (study_id, version, json.dumps(model), time.time())).fetchone()[0]
            c.execute("UPDATE studies SET expert = ? WHERE id = ?", (json.dumps(model), study_id))
        row = self.conn().execute("SELECT * FROM expert_models WHERE id = ?", (mid,)).fetchone()
        return decode(row, ("model",))

    def list_expert_models(self, study_id: int) -> list[dict]:
        self.get_study(study_id)
        rows = self.conn().execute("SELECT * FROM expert_models WHERE study_id = ? ORDER BY version",
                                   (study_id,)).fetchall()
        return [decode(r, ("model",)) for r in rows]

    def get_participant(self, participant_id: int) -> ParticipantRow:
        check_id("participant", participant_id)
        row = self.conn().execute("SELECT * FROM participants WHERE id = ?", (participant_id,)).fetchone()
        if row is None:
            raise NotFound(f"no participant with id {participant_id}")
        return decode(row, ("condition_order", "panel"))

    def participant_by_token(self, token: str) -> ParticipantRow | None:
        row = self.conn().execute("SELECT * FROM participants WHERE token = ?", (token,)).fetchone()
        return decode(row, ("condition_order", "panel"))

    def list_participants(self, study_id: int) -> list[ParticipantRow]:
        self.get_study(study_id)
        rows = self.conn().execute("SELECT * FROM participants WHERE study_id = ? ORDER BY id", (study_id,)).fetchall()
        return [decode(r, ("condition_order", "panel")) for r in rows]

    def first_unstarted_participant(self, study_id: int, role: str = Role.NOVICE) -> ParticipantRow | None:
        row = self.conn().execute(
            "SELECT * FROM participants p WHERE study_id = ? AND role = ? AND NOT EXISTS "
            "(SELECT 1 FROM trials t WHERE t.participant_id = p.id) ORDER BY id LIMIT 1",
            (study_id, role)).fetchone()
        return decode(row, ("condition_order", "panel"))


class _Tx:
    def __init__(self, conn, *begin: str) -> None:
        self.c, self.begin = conn, begin

    def __enter__(self):
        for statement in self.begin:
            self.c.execute(statement)
        return self.c

    def __exit__(self, exc_type, exc, tb) -> None:
        self.c.execute("ROLLBACK" if exc_type else "COMMIT")

"""SQLite (WAL) store: studies, participants, trials, ticks, session events, config.

Ticks are stored in blocks: one row of ``tick_blocks`` holds consecutive ticks of one trial
as a float64 array (columns ``TICK_COLUMNS`` without trial_id), so a 30 Hz session costs the
database one row every few ticks; :meth:`Store.iter_ticks` gives them back one dict per tick.
The blocks are a rowid table written in arrival order, so its pages fill up completely (a
5-tick block is 960 bytes: four to a 4 KiB page), and a block is stored only under a trial
that exists, belongs to the block's participant and is still created or running (a trigger).
Databases of earlier layouts are migrated on open (``records.schema``).
Thread-safe: every thread gets its own connection. The tick path never calls this module
directly; it goes through :class:`server.writer.TickWriter`, which batches writes in a thread.
Rows come back as plain dicts (JSON columns decoded).
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import orjson

from .status import IllegalTransition, TrialStatus, sources_of


SCHEMA = """
CREATE TABLE IF NOT EXISTS config (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS studies (
    id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE, protocol TEXT NOT NULL,
    expert TEXT, seed INTEGER NOT NULL, is_default INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS participants (
    id INTEGER PRIMARY KEY, study_id INTEGER NOT NULL REFERENCES studies(id),
    token TEXT NOT NULL UNIQUE, role TEXT NOT NULL, enrollment_index INTEGER NOT NULL,
    condition_order TEXT NOT NULL, seed INTEGER NOT NULL, created_at REAL NOT NULL,
    withdrawn_at REAL, withdrawn_reason TEXT,
    UNIQUE (study_id, role, enrollment_index));
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY, participant_id INTEGER NOT NULL REFERENCES participants(id),
    study_id INTEGER NOT NULL REFERENCES studies(id), idx INTEGER NOT NULL, attempt INTEGER NOT NULL,
    block INTEGER NOT NULL, condition TEXT NOT NULL, status TEXT NOT NULL, x0 TEXT NOT NULL,
    seed INTEGER NOT NULL, T INTEGER NOT NULL, dt REAL NOT NULL, created_at REAL NOT NULL,
    started_at REAL, ended_at REAL, end_reason TEXT, metrics TEXT,
    UNIQUE (participant_id, idx, attempt));
CREATE INDEX IF NOT EXISTS trials_by_study ON trials (study_id, participant_id, idx);
CREATE TABLE IF NOT EXISTS tick_blocks (
    id INTEGER PRIMARY KEY, trial_id INTEGER NOT NULL, participant_id INTEGER NOT NULL,
    k0 INTEGER NOT NULL, n INTEGER NOT NULL, data BLOB NOT NULL);
CREATE UNIQUE INDEX IF NOT EXISTS tick_blocks_by_trial ON tick_blocks (trial_id, k0);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY, participant_id INTEGER NOT NULL, trial_id INTEGER,
    t_wall REAL NOT NULL, kind TEXT NOT NULL, data TEXT);
CREATE INDEX IF NOT EXISTS events_by_participant ON events (participant_id, id);
CREATE TABLE IF NOT EXISTS expert_models (
    id INTEGER PRIMARY KEY, study_id INTEGER NOT NULL REFERENCES studies(id), version INTEGER NOT NULL,
    model TEXT NOT NULL, created_at REAL NOT NULL, UNIQUE (study_id, version));
"""
#: Created after the migrations (which copy the ticks of finished trials). A block whose trial
#: does not exist, belongs to another participant, or has ended is not stored (RAISE(IGNORE):
#: the statement goes on, and the writer counts the blocks refused).
TRIGGERS = """
CREATE TRIGGER IF NOT EXISTS tick_blocks_own_trial BEFORE INSERT ON tick_blocks
WHEN NOT EXISTS (SELECT 1 FROM trials WHERE id = NEW.trial_id AND participant_id = NEW.participant_id
                 AND status IN ('created', 'running'))
BEGIN SELECT RAISE(IGNORE); END;
"""
SCHEMA_VERSION = 2  # PRAGMA user_version: 2 = rowid tick blocks with their participant

TICK_COLUMNS = ("trial_id", "k", "t", "lateness", "x0", "x1", "x2", "x3", "x4", "x5",
                "xn0", "xn1", "xn2", "xn3", "xn4", "xn5", "uh0", "uh1", "ua0", "ua1",
                "u0", "u1", "theta", "mode", "stale")
#: A tick row is ``TICK_COLUMNS``; a block stores the rows of consecutive ticks of one trial
#: without trial_id, as float64 little-endian, row-major (``TICK_WIDTH`` values per tick).
TICK_WIDTH = len(TICK_COLUMNS) - 1
TICK_DTYPE = "<f8"  # on every machine
#: Ticks per stored block by default: a 5-tick block (960 bytes) takes a quarter of a 4 KiB
#: page, so the pages of a table written in arrival order hold the data with ~7 % to spare
#: (8-tick blocks, 1.5 KB, fit only two to a page: 33 %).
TICK_BLOCK = 5
INSERT_BLOCK = "INSERT OR REPLACE INTO tick_blocks (trial_id, participant_id, k0, n, data) VALUES (?, ?, ?, ?, ?)"
MAX_ID = 2**63 - 1  # SQLite's INTEGER range: larger ids cannot exist (and cannot be bound)


def tick_table(batch, t, lateness, stale) -> np.ndarray:
    """Stored rows of one batched tick (:class:`core.batch.BatchRecord`), shape (S, TICK_WIDTH),
    little-endian float64 in ``TICK_COLUMNS`` order without trial_id; t, lateness, stale: (S,)."""
    out = np.empty((len(batch), TICK_WIDTH), dtype=TICK_DTYPE)
    out[:, 0] = batch.k
    out[:, 1] = t
    out[:, 2] = lateness
    out[:, 3:9] = batch.x
    out[:, 9:15] = batch.x_next
    out[:, 15:17] = batch.u_h
    out[:, 17:19] = batch.u_a
    out[:, 19:21] = batch.u
    out[:, 21] = batch.theta
    out[:, 22] = batch.mode
    out[:, 23] = stale
    return out
INSERT_EVENT = "INSERT INTO events (participant_id, trial_id, t_wall, kind, data) VALUES (?, ?, ?, ?, ?)"
EVENT_ROW_BYTES = 48  # what an event row costs the database besides its data (ids, time, kind, b-tree)

#: Function ``(protocol, enrollment_index, study_seed, counts) -> (condition_order, participant_seed)``;
#: ``counts`` maps each block order (a tuple) to the number of active participants using it.
OrderAssigner = Callable[[dict, int, int, dict], tuple[list[str], int]]
#: Roles whose participants are counterbalanced (pilots and experts are kept out).
BALANCED_ROLES = ("novice",)


class NotFound(LookupError):
    pass


def _check_id(kind: str, value: int) -> None:
    """An id outside SQLite's integer range names nothing (and SQLite could not bind it)."""
    if not -MAX_ID - 1 <= value <= MAX_ID:
        raise NotFound(f"no {kind} with id {value}")


def _decode(row: sqlite3.Row | None, json_cols: tuple[str, ...] = ()) -> dict | None:
    if row is None:
        return None
    d = dict(row)
    for c in json_cols:
        if d.get(c) is not None:
            d[c] = json.loads(d[c])
    return d


class Store:
    """The platform database at ``path`` (created with its schema if missing)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        from .schema import migrate  # the layouts of earlier releases live there

        migrate(self, SCHEMA, TRIGGERS, SCHEMA_VERSION)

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
        """Context manager: one transaction on this thread's connection."""
        return _Tx(self.conn(), immediate)

    def close(self) -> None:
        with self._lock:
            for c in self._all:
                try:
                    c.close()
                except sqlite3.Error:
                    pass
            self._all.clear()
        self._local = threading.local()

    # -- config --------------------------------------------------------------------------
    def get_config(self, key: str) -> str | None:
        row = self.conn().execute("SELECT value FROM config WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_config(self, key: str, value: str) -> None:
        with self.tx() as c:
            c.execute("INSERT OR REPLACE INTO config (key, value) VALUES (?, ?)", (key, value))

    # -- studies -------------------------------------------------------------------------
    def create_study(self, name: str, protocol: dict, seed: int, expert: dict | None = None,
                     is_default: bool = False) -> dict:
        with self.tx(immediate=True) as c:
            if c.execute("SELECT 1 FROM studies WHERE name = ?", (name,)).fetchone():
                raise ValueError(f"a study named {name!r} already exists; choose another name")
            cur = c.execute(
                "INSERT INTO studies (name, protocol, expert, seed, is_default, created_at) VALUES (?,?,?,?,?,?)",
                (name, json.dumps(protocol), None if expert is None else json.dumps(expert),
                 int(seed), int(is_default), time.time()))
            sid = cur.lastrowid
        return self.get_study(sid)

    def get_study(self, study_id: int) -> dict:
        _check_id("study", study_id)
        row = self.conn().execute("SELECT * FROM studies WHERE id = ?", (study_id,)).fetchone()
        if row is None:
            raise NotFound(f"no study with id {study_id}")
        return _decode(row, ("protocol", "expert"))

    def list_studies(self) -> list[dict]:
        rows = self.conn().execute("SELECT * FROM studies ORDER BY id").fetchall()
        return [_decode(r, ("protocol", "expert")) for r in rows]

    def default_study(self) -> dict | None:
        row = self.conn().execute("SELECT * FROM studies WHERE is_default = 1 ORDER BY id LIMIT 1").fetchone()
        return _decode(row, ("protocol", "expert"))

    def set_study_expert(self, study_id: int, expert: dict) -> None:
        _check_id("study", study_id)
        with self.tx() as c:
            if c.execute("UPDATE studies SET expert = ? WHERE id = ?", (json.dumps(expert), study_id)).rowcount != 1:
                raise NotFound(f"no study with id {study_id}")

    def set_study_protocol(self, study_id: int, protocol: dict) -> None:
        _check_id("study", study_id)
        with self.tx() as c:
            if c.execute("UPDATE studies SET protocol = ? WHERE id = ?", (json.dumps(protocol), study_id)).rowcount != 1:
                raise NotFound(f"no study with id {study_id}")

    # -- participants --------------------------------------------------------------------
    def enroll_participant(self, study_id: int, token: str, assign: OrderAssigner,
                           role: str = "novice", now: float | None = None) -> dict:
        """Enroll with the next enrollment index of (study, role); the order is assigned by
        ``assign`` inside the same BEGIN IMMEDIATE transaction (with the counts of the active
        participants' orders), so concurrent enrollments never share an index or a count."""
        _check_id("study", study_id)
        with self.tx(immediate=True) as c:
            study = _decode(c.execute("SELECT * FROM studies WHERE id = ?", (study_id,)).fetchone(), ("protocol",))
            if study is None:
                raise NotFound(f"no study with id {study_id}")
            index = c.execute("SELECT COUNT(*) FROM participants WHERE study_id = ? AND role = ?",
                              (study_id, role)).fetchone()[0]
            abandon_after = float(study["protocol"].get("abandon_after", 3600.0))
            counts = self.active_order_counts(study_id, abandon_after, now, conn=c)
            order, seed = assign(study["protocol"], index, study["seed"], counts)
            cur = c.execute(
                "INSERT INTO participants (study_id, token, role, enrollment_index, condition_order, seed, created_at)"
                " VALUES (?,?,?,?,?,?,?)",
                (study_id, token, role, index, json.dumps(list(order)), int(seed), time.time()))
            pid = cur.lastrowid
        return self.get_participant(pid)

    def active_order_counts(self, study_id: int, abandon_after: float, now: float | None = None,
                            conn: sqlite3.Connection | None = None) -> dict[tuple[str, ...], int]:
        """Block orders of the study's active (counterbalanced-role) participants.

        Active = completed or in progress: not withdrawn, and not abandoned, where abandoned
        means enrolled more than ``abandon_after`` s ago and never connected (no trial and no
        connect event). Pilots and experts are never counted.
        """
        c = conn or self.conn()
        cutoff = (time.time() if now is None else now) - abandon_after
        rows = c.execute(
            f"SELECT condition_order FROM participants p WHERE study_id = ? AND role IN "
            f"({', '.join('?' * len(BALANCED_ROLES))}) AND withdrawn_at IS NULL AND NOT ("
            "created_at < ? AND NOT EXISTS (SELECT 1 FROM trials t WHERE t.participant_id = p.id)"
            " AND NOT EXISTS (SELECT 1 FROM events e WHERE e.participant_id = p.id AND e.kind = 'connect'))",
            (study_id, *BALANCED_ROLES, cutoff)).fetchall()
        counts: dict[tuple[str, ...], int] = {}
        for (order,) in rows:
            key = tuple(json.loads(order))
            counts[key] = counts.get(key, 0) + 1
        return counts

    def withdraw_participant(self, participant_id: int, reason: str | None = None) -> dict:
        """Mark a participant withdrawn (kept with all data; out of the balancing counts)."""
        _check_id("participant", participant_id)
        with self.tx() as c:
            n = c.execute("UPDATE participants SET withdrawn_at = ?, withdrawn_reason = ? WHERE id = ?"
                          " AND withdrawn_at IS NULL", (time.time(), reason, participant_id)).rowcount
            if n != 1 and c.execute("SELECT 1 FROM participants WHERE id = ?", (participant_id,)).fetchone() is None:
                raise NotFound(f"no participant with id {participant_id}")
        return self.get_participant(participant_id)

    # -- expert models -------------------------------------------------------------------
    def add_expert_model(self, study_id: int, model: dict) -> dict:
        """Store a new version of the study's expert model and attach it to the study."""
        _check_id("study", study_id)
        with self.tx(immediate=True) as c:
            if c.execute("SELECT 1 FROM studies WHERE id = ?", (study_id,)).fetchone() is None:
                raise NotFound(f"no study with id {study_id}")
            version = 1 + c.execute("SELECT COALESCE(MAX(version), 0) FROM expert_models WHERE study_id = ?",
                                    (study_id,)).fetchone()[0]
            model = {**model, "version": version}
            cur = c.execute("INSERT INTO expert_models (study_id, version, model, created_at) VALUES (?,?,?,?)",
                            (study_id, version, json.dumps(model), time.time()))
            c.execute("UPDATE studies SET expert = ? WHERE id = ?", (json.dumps(model), study_id))
            mid = cur.lastrowid
        row = self.conn().execute("SELECT * FROM expert_models WHERE id = ?", (mid,)).fetchone()
        return _decode(row, ("model",))

    def list_expert_models(self, study_id: int) -> list[dict]:
        self.get_study(study_id)
        rows = self.conn().execute("SELECT * FROM expert_models WHERE study_id = ? ORDER BY version",
                                   (study_id,)).fetchall()
        return [_decode(r, ("model",)) for r in rows]

    def get_participant(self, participant_id: int) -> dict:
        _check_id("participant", participant_id)
        row = self.conn().execute("SELECT * FROM participants WHERE id = ?", (participant_id,)).fetchone()
        if row is None:
            raise NotFound(f"no participant with id {participant_id}")
        return _decode(row, ("condition_order",))

    def participant_by_token(self, token: str) -> dict | None:
        row = self.conn().execute("SELECT * FROM participants WHERE token = ?", (token,)).fetchone()
        return _decode(row, ("condition_order",))

    def list_participants(self, study_id: int) -> list[dict]:
        self.get_study(study_id)
        rows = self.conn().execute("SELECT * FROM participants WHERE study_id = ? ORDER BY id", (study_id,)).fetchall()
        return [_decode(r, ("condition_order",)) for r in rows]

    def first_unstarted_participant(self, study_id: int, role: str = "novice") -> dict | None:
        row = self.conn().execute(
            "SELECT * FROM participants p WHERE study_id = ? AND role = ? AND NOT EXISTS "
            "(SELECT 1 FROM trials t WHERE t.participant_id = p.id) ORDER BY id LIMIT 1",
            (study_id, role)).fetchone()
        return _decode(row, ("condition_order",))

    # -- trials --------------------------------------------------------------------------
    def create_trial(self, participant_id: int, idx: int, block: int, condition: str,
                     x0: list[float], seed: int, T: int, dt: float,
                     conn: sqlite3.Connection | None = None) -> dict:
        """A new attempt (status created) of trial ``idx``; attempts count from 1.

        ``conn``: run inside that connection's open transaction (the tick writer's)."""
        if conn is None:
            with self.tx(immediate=True) as c:
                return self.create_trial(participant_id, idx, block, condition, x0, seed, T, dt, conn=c)
        c = conn
        p = c.execute("SELECT study_id FROM participants WHERE id = ?", (participant_id,)).fetchone()
        if p is None:
            raise NotFound(f"no participant with id {participant_id}")
        attempt = 1 + c.execute("SELECT COUNT(*) FROM trials WHERE participant_id = ? AND idx = ?",
                                (participant_id, idx)).fetchone()[0]
        cur = c.execute(
            "INSERT INTO trials (participant_id, study_id, idx, attempt, block, condition, status, x0,"
            " seed, T, dt, created_at) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
            (participant_id, p[0], idx, attempt, block, condition, TrialStatus.CREATED.value,
             json.dumps([float(v) for v in x0]), int(seed), int(T), float(dt), time.time()))
        tid = cur.lastrowid
        return _decode(c.execute("SELECT * FROM trials WHERE id = ?", (tid,)).fetchone(), ("x0", "metrics"))

    def get_trial(self, trial_id: int) -> dict:
        _check_id("trial", trial_id)
        row = self.conn().execute("SELECT * FROM trials WHERE id = ?", (trial_id,)).fetchone()
        if row is None:
            raise NotFound(f"no trial with id {trial_id}")
        return _decode(row, ("x0", "metrics"))

    def list_trials(self, study_id: int | None = None, participant_id: int | None = None) -> list[dict]:
        q, args = "SELECT * FROM trials WHERE 1=1", []
        if study_id is not None:
            self.get_study(study_id)
            q += " AND study_id = ?"
            args.append(study_id)
        if participant_id is not None:
            q += " AND participant_id = ?"
            args.append(participant_id)
        rows = self.conn().execute(q + " ORDER BY participant_id, idx, attempt", args).fetchall()
        return [_decode(r, ("x0", "metrics")) for r in rows]

    def transition_trial(self, trial_id: int, status: TrialStatus, *, reason: str | None = None,
                         metrics: dict | None = None, conn: sqlite3.Connection | None = None) -> None:
        """Move a trial to ``status`` if the table allows it from its current status."""
        c = conn or self.conn()
        now = time.time()
        sets, args = ["status = ?"], [status.value]
        if status is TrialStatus.RUNNING:
            sets.append("started_at = ?")
            args.append(now)
        else:
            sets += ["ended_at = ?", "end_reason = ?"]
            args += [now, reason]
        if metrics is not None:
            sets.append("metrics = ?")
            args.append(json.dumps(metrics))
        src = sources_of(status)
        sql = f"UPDATE trials SET {', '.join(sets)} WHERE id = ? AND status IN ({', '.join('?' * len(src))})"
        if conn is None:
            with self.tx() as cc:
                n = cc.execute(sql, (*args, trial_id, *src)).rowcount
        else:
            n = c.execute(sql, (*args, trial_id, *src)).rowcount
        if n != 1:
            row = c.execute("SELECT status FROM trials WHERE id = ?", (trial_id,)).fetchone()
            found = "no such trial" if row is None else f"status {row[0]}"
            raise IllegalTransition(f"trial {trial_id} cannot become {status.value}: {found}")

    def recover(self) -> list[int]:
        """After an unclean stop: mark every running trial interrupted. Returns their ids."""
        with self.tx(immediate=True) as c:
            ids = [r[0] for r in c.execute("SELECT id FROM trials WHERE status = ?", (TrialStatus.RUNNING.value,))]
            for tid in ids:
                self.transition_trial(tid, TrialStatus.INTERRUPTED, reason="server restart", conn=c)
        return ids

    # -- ticks and events ----------------------------------------------------------------
    def insert_ticks(self, rows: list[tuple], conn: sqlite3.Connection | None = None) -> None:
        """Store tick rows (tuples in ``TICK_COLUMNS`` order, a trial's ticks in k order):
        each run of consecutive rows of one trial becomes one block, under the trial's own
        participant. Raises ValueError (nothing of the call stored when it runs in the
        caller's transaction) if a trial does not exist or has already ended."""
        c = conn or self.conn()
        owners = self._owners(c, {r[0] for r in rows})
        blocks, start = [], 0
        for i in range(1, len(rows) + 1):
            if i == len(rows) or rows[i][0] != rows[start][0] or rows[i][1] != rows[i - 1][1] + 1:
                run = rows[start:i]
                if any(len(r) != len(TICK_COLUMNS) for r in run):
                    raise ValueError(f"tick rows must have {len(TICK_COLUMNS)} values ({', '.join(TICK_COLUMNS)})")
                data = np.array([r[1:] for r in run], dtype=TICK_DTYPE).tobytes()
                blocks.append((run[0][0], owners.get(run[0][0], 0), run[0][1], len(run), data))
                start = i
        refused = self.insert_tick_bytes(blocks, conn=c)
        if refused:
            raise ValueError(f"{refused} block(s) of ticks refused: ticks are stored only under an existing trial "
                             f"that is created or running (trials {sorted(owners)} of {sorted({r[0] for r in rows})} "
                             "exist); create the trial and mark it running first")

    @staticmethod
    def _owners(c: sqlite3.Connection, trial_ids: set[int]) -> dict[int, int]:
        """trial id -> participant id, for those of ``trial_ids`` that exist."""
        ids = sorted(trial_ids)
        out: dict[int, int] = {}
        for i in range(0, len(ids), 500):
            part = ids[i:i + 500]
            out.update(c.execute(f"SELECT id, participant_id FROM trials WHERE id IN ({', '.join('?' * len(part))})",
                                 part).fetchall())
        return out

    def insert_tick_bytes(self, blocks: list[tuple[int, int, int, int, bytes]],
                          conn: sqlite3.Connection | None = None) -> int:
        """Store encoded blocks ``(trial_id, participant_id, k0, n, data)``: ticks k0 .. k0 + n - 1
        of the trial, ``data`` as :func:`tick_table` rows (``8 * TICK_WIDTH`` bytes per tick).

        Returns how many blocks were refused (see ``TRIGGERS``: the trial does not exist, is not
        the participant's, or has ended); the others are stored.
        """
        for _, _, _, n, data in blocks:
            if len(data) != 8 * TICK_WIDTH * n:
                raise ValueError(f"a block of {n} ticks must hold {8 * TICK_WIDTH * n} bytes, found {len(data)}")
        if not blocks:
            return 0
        cur = (conn or self.conn()).executemany(INSERT_BLOCK, blocks)
        return len(blocks) - cur.rowcount

    def count_ticks(self, trial_id: int) -> int:
        return self.conn().execute("SELECT COALESCE(SUM(n), 0) FROM tick_blocks WHERE trial_id = ?",
                                   (trial_id,)).fetchone()[0]

    def iter_ticks(self, trial_id: int, batch: int = 100) -> Iterator[dict]:
        """Ticks of a trial in k order, as dicts with list-valued x, x_next, u_h, u_a, u."""
        self.get_trial(trial_id)
        c = sqlite3.connect(self.path, timeout=30.0)  # own cursor: safe to stream across threads
        try:
            cur = c.execute("SELECT data FROM tick_blocks WHERE trial_id = ? ORDER BY k0", (trial_id,))
            last_k = -1
            while blocks := cur.fetchmany(batch):
                for (data,) in blocks:
                    for r in np.frombuffer(data, dtype=TICK_DTYPE).reshape(-1, TICK_WIDTH).tolist():
                        k = int(r[0])
                        if k <= last_k:  # a re-stored tick: the first copy is kept
                            continue
                        last_k = k
                        yield {"k": k, "t": r[1], "lateness": r[2], "x": r[3:9], "x_next": r[9:15],
                               "u_h": r[15:17], "u_a": r[17:19], "u": r[19:21], "theta": r[21],
                               "mode": int(r[22]), "stale": bool(r[23])}
        finally:
            c.close()

    def get_ticks(self, trial_id: int) -> list[dict]:
        return list(self.iter_ticks(trial_id))

    def insert_events(self, rows: list[tuple], conn: sqlite3.Connection | None = None) -> None:
        (conn or self.conn()).executemany(INSERT_EVENT, rows)

    def list_events(self, participant_id: int) -> list[dict]:
        rows = self.conn().execute("SELECT * FROM events WHERE participant_id = ? ORDER BY id",
                                   (participant_id,)).fetchall()
        return [_decode(r, ("data",)) for r in rows]

    def events_json(self, participant_id: int) -> bytes:
        """The participant's events as a JSON array, each ``data`` copied as stored (no parse):
        what the REST route sends, whatever a client once managed to store."""
        rows = self.conn().execute("SELECT id, participant_id, trial_id, t_wall, kind, data FROM events "
                                   "WHERE participant_id = ? ORDER BY id", (participant_id,)).fetchall()
        parts = []
        for eid, pid, tid, t, kind, data in rows:
            head = orjson.dumps({"id": eid, "participant_id": pid, "trial_id": tid, "t_wall": t, "kind": kind})
            parts.append(head[:-1] + b',"data":' + (data.encode() if data is not None else b"null") + b"}")
        return b"[" + b",".join(parts) + b"]"

    def event_bytes(self, participant_id: int, kinds: tuple[str, ...]) -> int:
        """Stored size of the participant's events of ``kinds`` (their data plus ``EVENT_ROW_BYTES`` a row)."""
        return self.conn().execute(
            f"SELECT COALESCE(SUM(COALESCE(length(CAST(data AS BLOB)), 0) + {EVENT_ROW_BYTES}), 0) FROM events "
            f"WHERE participant_id = ? AND kind IN ({', '.join('?' * len(kinds))})",
            (participant_id, *kinds)).fetchone()[0]


class _Tx:
    def __init__(self, conn: sqlite3.Connection, immediate: bool) -> None:
        self.c, self.immediate = conn, immediate

    def __enter__(self) -> sqlite3.Connection:
        self.c.execute("BEGIN IMMEDIATE" if self.immediate else "BEGIN")
        return self.c

    def __exit__(self, exc_type, exc, tb) -> None:
        self.c.execute("ROLLBACK" if exc_type else "COMMIT")

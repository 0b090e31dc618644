"""The store's queries of trial attempts, their ticks and the session events (see :mod:`records.store`).

:class:`TrialQueries` is a part of :class:`records.store.Store`: it runs on the store's
per-thread connections (``self.conn()``, ``self.tx()``).
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterator

from . import ticks
from .row_types import TrialRow
from .rows import NotFound, check_id, decode
from .schema import INSERT_BLOCK
from .status import IllegalTransition, TrialStatus, sources_of

INSERT_EVENT = "INSERT INTO events (participant_id, trial_id, t_wall, kind, data) VALUES (?, ?, ?, ?, ?)"
EVENT_ROW_BYTES = 48  # what an event row costs the database besides its data (ids, time, kind, b-tree)
#: The event a session stores when a participant connects (a participant who never did has
#: never started).
CONNECT_EVENT = "connect"


class TrialQueries:
    """Trials (created, transitioned, recovered), their tick blocks, and session events."""

    dialect: object  # the store's (records.db.Dialect)
    leases: object  # the store's participant leases (records.leases)
    shared: bool  # several processes share the store (records.store.Store.shared)

    # -- trials --------------------------------------------------------------------------
    def create_trial(self, participant_id: int, idx: int, block: int, condition: str,
                     x0: list[float], seed: int, T: int, dt: float,
                     conn: sqlite3.Connection | None = None) -> TrialRow:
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
        tid = c.execute(
            "INSERT INTO trials (participant_id, study_id, idx, attempt, block, condition, status, x0,"
            " seed, \"T\", dt, created_at) VALUES (?,?,?,?,?,?,?,?,?,?,?,?) RETURNING id",
            (participant_id, p[0], idx, attempt, block, condition, TrialStatus.CREATED.value,
             json.dumps([float(v) for v in x0]), int(seed), int(T), float(dt), time.time())).fetchone()[0]
        return decode(c.execute("SELECT * FROM trials WHERE id = ?", (tid,)).fetchone(), ("x0", "metrics", "latency"))

    def get_trial(self, trial_id: int) -> TrialRow:
        check_id("trial", trial_id)
        row = self.conn().execute("SELECT * FROM trials WHERE id = ?", (trial_id,)).fetchone()
        if row is None:
            raise NotFound(f"no trial with id {trial_id}")
        return decode(row, ("x0", "metrics", "latency"))

    def list_trials(self, study_id: int | None = None, participant_id: int | None = None) -> list[TrialRow]:
        q, args = "SELECT * FROM trials WHERE 1=1", []
        if study_id is not None:
            self.get_study(study_id)
            q += " AND study_id = ?"
            args.append(study_id)
        if participant_id is not None:
            q += " AND participant_id = ?"
            args.append(participant_id)
        rows = self.conn().execute(q + " ORDER BY participant_id, idx, attempt", args).fetchall()
        return [decode(r, ("x0", "metrics", "latency")) for r in rows]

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

    def recover(self, participant_id: int | None = None, reason: str = "server restart") -> list[int]:
        """Mark interrupted the running trials no live session owns; returns their ids.

        Those are the trials whose participant's lease (:mod:`records.leases`) nobody holds: on
        SQLite at a start, every running trial; on PostgreSQL, the trials of processes that
        stopped or died, never another live worker's (nor a participant whose session a worker
        published within ``records.live.LIVE_S``: a live worker still taking its leases again
        after an outage). Their leases are held meanwhile.
        ``participant_id``: only that participant's, whose lease the caller holds (a session
        that resumes them).
        """
        q, args = "SELECT id, participant_id FROM trials WHERE status = ?", [TrialStatus.RUNNING.value]
        if participant_id is not None:
            q += " AND participant_id = ?"
            args.append(participant_id)
        running = self.conn().execute(q + " ORDER BY id", args).fetchall()
        if participant_id is not None:
            taken: list[int] = []
            owned = {participant_id}
        else:
            free = self.leases.unheld({r[1] for r in running})
            if self.shared and free:  # the heartbeat: published recently, so perhaps alive
                free -= self.live_participants()
            taken = [p for p in sorted(free) if self.leases.take(p)]
            owned = set(taken)
        try:
            ids = []
            with self.tx(immediate=True) as c:
                for tid, pid in running:
                    if pid not in owned:
                        continue
                    try:
                        self.transition_trial(tid, TrialStatus.INTERRUPTED, reason=reason, conn=c)
                        ids.append(tid)
                    except IllegalTransition:  # it ended meanwhile
                        pass
        finally:
            for p in taken:
                self.leases.release(p)
        return ids

    # -- ticks and events ----------------------------------------------------------------
    def insert_ticks(self, rows: list[tuple], conn: sqlite3.Connection | None = None) -> None:
        """Store tick rows (tuples in ``records.ticks.COLUMNS`` order, a trial's ticks in k order):
        each run of consecutive rows of one trial becomes one block, under the trial's own
        participant. Raises ValueError (nothing of the call stored when it runs in the
        caller's transaction) if a trial does not exist or has already ended."""
        c = conn or self.conn()
        owners = self._owners(c, {r[0] for r in rows})
        blocks, start = [], 0
        for i in range(1, len(rows) + 1):
            if i == len(rows) or rows[i][0] != rows[start][0] or rows[i][1] != rows[i - 1][1] + 1:
                run = rows[start:i]
                blocks.append((run[0][0], owners.get(run[0][0], 0), run[0][1], len(run), ticks.encode_rows(run)))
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
        of the trial, ``data`` in the layout of :mod:`records.ticks` (``ticks.BYTES`` per tick).

        Returns how many blocks were refused (see ``records.schema.TRIGGERS``: the trial does not exist, is not
        the participant's, or has ended); the others are stored.
        """
        for _, _, _, n, data in blocks:
            ticks.check_block(n, data)
        if not blocks:
            return 0
        return len(blocks) - self._store_blocks(conn or self.conn(), blocks)

    def _store_blocks(self, conn, blocks: list[tuple]) -> int:
        """Insert checked blocks; returns how many the database stored (PostgreSQL: COPY)."""
        return conn.executemany(INSERT_BLOCK, blocks).rowcount

    def add_dropped_ticks(self, trial_id: int, n: int, conn=None) -> None:
        """Count ``n`` ticks of the trial lost before they were stored (the writer's memory bound,
        ``server.writer``): the trial says so in ``dropped_ticks``, whatever its status."""
        (conn or self.conn()).execute("UPDATE trials SET dropped_ticks = dropped_ticks + ? WHERE id = ?",
                                      (int(n), trial_id))

    def count_ticks(self, trial_id: int) -> int:
        return self.conn().execute("SELECT COALESCE(SUM(n), 0) FROM tick_blocks WHERE trial_id = ?",
                                   (trial_id,)).fetchone()[0]

    def iter_ticks(self, trial_id: int, batch: int = 100, conn=None) -> Iterator[dict]:
        """Ticks of a trial in k order, as dicts with list-valued x, x_next, u_h, u_a, u.

        ``conn``: read on that connection only (a stream's, :meth:`records.store.Store.stream`:
        one export reads every trial it listed on one connection); else the trial is looked up
        (NotFound) and read on a stream of its own."""
        if conn is None:
            self.get_trial(trial_id)
            with self.stream() as c:  # own cursor: safe to stream across threads
                yield from self.iter_ticks(trial_id, batch, conn=c)
            return
        cur = conn.execute("SELECT n, data FROM tick_blocks WHERE trial_id = ? ORDER BY k0", (trial_id,))
        last_k = -1
        while blocks := cur.fetchmany(batch):
            for n, data in blocks:
                for r in ticks.decode_block(n, bytes(data)).tolist():
                    if r[0] <= last_k:  # a re-stored tick: the first copy is kept
                        continue
                    last_k = r[0]
                    yield ticks.tick_dict(r)

    def get_ticks(self, trial_id: int) -> list[dict]:
        return list(self.iter_ticks(trial_id))

    def insert_events(self, rows: list[tuple], conn: sqlite3.Connection | None = None) -> None:
        (conn or self.conn()).executemany(INSERT_EVENT, rows)

    def list_events(self, participant_id: int) -> list[dict]:
        rows = self.conn().execute("SELECT * FROM events WHERE participant_id = ? ORDER BY id",
                                   (participant_id,)).fetchall()
        return [decode(r, ("data",)) for r in rows]

    def event_rows(self, participant_id: int) -> list[tuple]:
        """The participant's events as stored, ``(id, participant_id, trial_id, t_wall, kind, data)``
        with ``data`` the JSON text as stored (not parsed), in id order."""
        return self.conn().execute("SELECT id, participant_id, trial_id, t_wall, kind, data FROM events "
                                   "WHERE participant_id = ? ORDER BY id", (participant_id,)).fetchall()

    def event_bytes(self, participant_id: int, kinds: tuple[str, ...]) -> int:
        """Stored size of the participant's events of ``kinds`` (their data plus ``EVENT_ROW_BYTES`` a row)."""
        return self.conn().execute(
            f"SELECT COALESCE(SUM(COALESCE({self.dialect.octet_length.format('data')}, 0) + {EVENT_ROW_BYTES}), 0) "
            "FROM events "
            f"WHERE participant_id = ? AND kind IN ({', '.join('?' * len(kinds))})",
            (participant_id, *kinds)).fetchone()[0]

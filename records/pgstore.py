"""The store on PostgreSQL: the queries of :class:`records.store.Store`, shared by any number of
server processes on any number of machines.

What differs from SQLite is here and only here:

- connections: one psycopg connection per thread (:class:`records.db.PgConnection`, reopened
  when the server dropped it), autocommit with explicit transactions, as on SQLite;
- ``tx(immediate=True)`` takes a transaction-level advisory lock: immediate transactions of
  every process run one at a time, as SQLite's ``BEGIN IMMEDIATE`` does within a file (an
  enrollment's count-then-insert stays balanced across workers);
- the tick writer's batch is a plain transaction (it does not wait for other processes'
  batches; one trial is only ever written by the one process that holds its participant's
  lease, :mod:`records.leases`), and tick blocks go in by binary ``COPY``; the
  ``tick_blocks_own_trial`` trigger refuses blocks not of their own live trial, as on SQLite;
- migrations run under a session-level advisory lock (N processes starting at once apply each
  one once).
"""

from __future__ import annotations

import contextlib
import os
import threading

from .db import PG_DIALECT, PgConnection, Target, redact
from .leases import PgLeases
from .store import Store, _Tx

#: Advisory lock keys (two-int form): hsc's class, then what is locked.
LOCK_CLASS = 0x6873  # "hs"
MIGRATE_LOCK, IMMEDIATE_LOCK = 1, 2
COPY_BLOCKS = "COPY tick_blocks (trial_id, participant_id, k0, n, data) FROM STDIN (FORMAT BINARY)"
BLOCK_TYPES = ("int8", "int8", "int8", "int8", "bytea")


class PgStore(Store):
    """The platform database at the PostgreSQL URL ``url`` (its schema created or migrated)."""

    dialect = PG_DIALECT
    shared = True

    def __init__(self, url: str, application_name: str | None = None) -> None:
        self.url, self.path = url, None
        self.target = Target("postgresql", url=url)
        # Which process a connection (and a lease) is: pg_stat_activity.application_name.
        self.application_name = application_name or f"hsc pid {os.getpid()}"
        self._local = threading.local()
        self._all: list = []
        self._lock = threading.Lock()
        self.leases = PgLeases(self.connect)
        try:
            self.conn()
        except Exception as exc:
            raise ConnectionError(f"cannot connect to the PostgreSQL store {redact(url)}: {exc}".strip()) from exc
        from . import migrations

        migrations.apply(self)

    def __repr__(self) -> str:
        return f"PgStore({redact(self.url)!r})"

    def connect(self) -> PgConnection:
        """A new connection of its own (the caller closes it)."""
        return PgConnection(self.url, self.application_name)

    def conn(self) -> PgConnection:
        """This thread's connection (a new one if the server dropped the last)."""
        c = getattr(self._local, "conn", None)
        if c is None or not c.usable:
            c = self.connect()
            self._local.conn = c
            with self._lock:
                self._all = [x for x in self._all if x.usable] + [c]
        return c

    def tx(self, immediate: bool = True):
        begin = ("BEGIN", f"SELECT pg_advisory_xact_lock({LOCK_CLASS}, {IMMEDIATE_LOCK})") if immediate else ("BEGIN",)
        return _Tx(self.conn(), *begin)

    def begin_write(self, conn) -> None:
        conn.execute("BEGIN")

    @contextlib.contextmanager
    def exclusive(self):
        c = self.conn()
        c.execute(f"SELECT pg_advisory_lock({LOCK_CLASS}, {MIGRATE_LOCK})")
        try:
            yield
        finally:
            c.execute(f"SELECT pg_advisory_unlock({LOCK_CLASS}, {MIGRATE_LOCK})")

    def stream_conn(self) -> PgConnection:
        return self.connect()

    def _store_blocks(self, conn: PgConnection, blocks: list[tuple]) -> int:
        """Binary COPY: ~5x fewer round trips and parses than an INSERT a block. The trigger
        skips refused rows, and COPY's row count is the rows stored."""
        with conn.raw.cursor() as cur:
            with cur.copy(COPY_BLOCKS) as copy:
                copy.set_types(BLOCK_TYPES)
                for b in blocks:
                    copy.write_row(b)
            return cur.rowcount

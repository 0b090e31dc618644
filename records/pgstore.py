"""The store on PostgreSQL: the queries of :class:`records.store.Store`, shared by any number of
server processes on any number of machines.

What differs from SQLite is here and only here:

- connections: a bounded pool per process (:mod:`records.pool`: checked before use, replaced
  when the server dropped them, a read retried once), autocommit with explicit transactions,
  as on SQLite; the leases and the cross-worker notices have a connection each of their own;
- ``tx(immediate=True)`` takes a transaction-level advisory lock: immediate transactions of
  every process run one at a time, as SQLite's ``BEGIN IMMEDIATE`` does within a file (an
  enrollment's count-then-insert stays balanced across workers);
- the tick writer's batch is a plain transaction (it does not wait for other processes'
  batches; one trial is only ever written by the one process that holds its participant's
  lease, :mod:`records.leases`), and tick blocks go in by binary ``COPY``; the
  ``tick_blocks_own_trial`` trigger refuses blocks not of their own live trial, as on SQLite;
- migrations run under a session-level advisory lock (N processes starting at once apply each
  one once);
- :meth:`PgStore.notify` sends a cross-worker notice (``NOTIFY``, :mod:`records.notices`).
"""

from __future__ import annotations

import contextlib
import os

from . import notices
from .db import PG_DIALECT, PgConnection, Target, redact
from .leases import PgLeases
from .pool import PgPool
from .store import Store, _Tx

#: Advisory lock keys (two-int form): hsc's class, then what is locked.
LOCK_CLASS = 0x6873  # "hs"
MIGRATE_LOCK, IMMEDIATE_LOCK = 1, 2
COPY_BLOCKS = "COPY tick_blocks (trial_id, participant_id, k0, n, data) FROM STDIN (FORMAT BINARY)"
BLOCK_TYPES = ("int8", "int8", "int8", "int8", "bytea")
POOL_SIZE = 10  # connections of one process's pool (docs/scaling.md: what a worker needs)
POOL_TIMEOUT_S = 5.0  # a request waits this long for a connection, then answers 503
WRITE_TIMEOUT_S = 1.0  # the tick writer's batch waits this long, then fails (and is retried)


class PgStore(Store):
    """The platform database at the PostgreSQL URL ``url`` (its schema created or migrated)."""

    dialect = PG_DIALECT
    shared = True

    def __init__(self, url: str, application_name: str | None = None, pool_size: int = POOL_SIZE,
                 pool_timeout: float = POOL_TIMEOUT_S) -> None:
        self.url, self.path = url, None
        self.target = Target("postgresql", url=url)
        # Which process a connection (and a lease) is: pg_stat_activity.application_name.
        self.application_name = application_name or f"hsc pid {os.getpid()}"
        try:
            self.connect().close()  # the server's own reason, before any pool waits on it
        except Exception as exc:
            raise ConnectionError(f"cannot connect to the PostgreSQL store {redact(url)}: {exc}".strip()) from exc
        self.pool = PgPool(url, self.application_name, pool_size, pool_timeout)
        self.pool.open()
        self.leases = PgLeases(lambda: self.connect("leases"))
        from . import migrations

        migrations.apply(self)

    def __repr__(self) -> str:
        return f"PgStore({redact(self.url)!r})"

    @property
    def unreachable_errors(self) -> tuple[type[Exception], ...]:
        import psycopg  # PoolTimeout is an OperationalError

        return (psycopg.OperationalError, psycopg.InterfaceError)

    def connect(self, purpose: str | None = None) -> PgConnection:
        """A new connection of its own, outside the pool (the caller closes it); ``purpose``
        names it in ``pg_stat_activity.application_name`` after the process."""
        return PgConnection(self.url, self.application_name + (f" {purpose}" if purpose else ""))

    def conn(self):
        """This thread's connection inside a transaction (or :meth:`holding`), else one that runs
        each statement on a pooled connection (:mod:`records.pool`)."""
        return self.pool.conn()

    def holding(self, timeout: float | None = WRITE_TIMEOUT_S):
        return self.pool.hold(timeout)

    @contextlib.contextmanager
    def tx(self, immediate: bool = True):
        begin = ("BEGIN", f"SELECT pg_advisory_xact_lock({LOCK_CLASS}, {IMMEDIATE_LOCK})") if immediate else ("BEGIN",)
        with self.pool.hold() as c, _Tx(c, *begin) as cc:
            yield cc

    def begin_write(self, conn) -> None:
        conn.execute("BEGIN")

    @contextlib.contextmanager
    def exclusive(self):
        with self.pool.hold() as c:  # a session-level lock: taken and freed on one connection
            c.execute(f"SELECT pg_advisory_lock({LOCK_CLASS}, {MIGRATE_LOCK})")
            try:
                yield
            finally:
                c.execute(f"SELECT pg_advisory_unlock({LOCK_CLASS}, {MIGRATE_LOCK})")

    def stream_conn(self) -> PgConnection:
        return self.connect()

    def stream(self):
        return self.pool.stream()

    def notify(self, kind: str, **fields) -> None:
        self.conn().execute("SELECT pg_notify(?, ?)", (notices.CHANNEL, notices.encode(kind, **fields)))

    def close(self) -> None:
        self.leases.close()
        self.pool.close()

    def _store_blocks(self, conn: PgConnection, blocks: list[tuple]) -> int:
        """Binary COPY: ~5x fewer round trips and parses than an INSERT a block. The trigger
        skips refused rows, and COPY's row count is the rows stored."""
        if not isinstance(conn, PgConnection):  # outside a transaction: a pooled connection for the COPY
            with self.pool.hold() as c:
                return self._store_blocks(c, blocks)
        with conn.raw.cursor() as cur:
            with cur.copy(COPY_BLOCKS) as copy:
                copy.set_types(BLOCK_TYPES)
                for b in blocks:
                    copy.write_row(b)
            return cur.rowcount

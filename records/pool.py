"""A PostgreSQL store's connections in one process: a bounded pool whose connections come back.

Every query of :class:`records.pgstore.PgStore` runs on a connection of this pool
(``psycopg_pool.ConnectionPool``, at most ``size`` connections), checked before each use
(``ConnectionPool.check_connection``: a connection the server closed, by a restart or a
failover, is replaced rather than handed out; the first broken one found has every idle one
checked at once):

- a statement outside a transaction takes a connection for that statement only (its rows are
  read into the cursor before the connection goes back); a ``SELECT`` whose connection broke
  under it is run once more on a fresh one (a read is safe to repeat; a write is not);
- a transaction (``Store.tx``), the writer's batch and the migrations take one connection for
  the whole block and bind it to the thread, so every query inside sees the same transaction;
- a stream (an export, a trial's ticks) takes one connection for all it reads; at most half
  the pool streams at once, so that the writer and short requests always find a connection.

When no connection can be had (PostgreSQL down, or every connection busy for ``timeout``
seconds) the caller gets ``psycopg_pool.PoolTimeout`` (a ``psycopg.OperationalError``): the
server answers 503 with ``Retry-After``, the writer keeps its batch. The pool tries a new
connection whenever one is asked for after ``RECONNECT_S`` of failures, so it is back within
about a second of the database (psycopg_pool's own back-off, doubling without a cap, could
wait a minute after a 30 s outage).
"""

from __future__ import annotations

import contextlib
import logging
import threading

from .db import PgConnection, row_factory, timeout_of

#: Give up one reconnection attempt after this long; the next request starts another at once.
RECONNECT_S = 2.0


class PgPool:
    def __init__(self, url: str, application_name: str, size: int, timeout: float) -> None:
        from psycopg_pool import ConnectionPool  # only a PostgreSQL store needs it

        if int(size) < 2:
            raise ValueError(f"a store's connection pool needs at least 2 connections (the tick writer's and one "
                             f"for everything else), found {size}")
        self.size, self.timeout = int(size), float(timeout)
        self.pool = ConnectionPool(
            url, min_size=1, max_size=self.size, open=False, timeout=self.timeout, name=application_name,
            kwargs={"autocommit": True, "row_factory": row_factory, "application_name": application_name,
                    **timeout_of(url)},
            check=self._check, reconnect_timeout=RECONNECT_S)
        self._bound = threading.local()
        self._free = _Unbound(self)
        # Streams hold a connection for as long as a client reads: at most half the pool, so that
        # the writer, the heartbeat and short requests always find one.
        self.max_streams = max(1, self.size // 2)
        self._streams = threading.BoundedSemaphore(self.max_streams)
        # psycopg_pool warns at every failed attempt while the database is down; the server says
        # it once (server.peers), and psycopg_pool's errors still show.
        logging.getLogger("psycopg.pool").setLevel(logging.ERROR)

    def open(self) -> None:
        self.pool.open(wait=False)

    def _check(self, raw) -> None:
        """``ConnectionPool.check_connection`` before each use; when one connection is broken the
        server has likely closed them all (a restart): every idle one is checked now, so that the
        pool's wait after a failed check (1 s, then doubling) is paid once, not once a connection."""
        from psycopg_pool import ConnectionPool

        try:
            ConnectionPool.check_connection(raw)
        except Exception:
            self.pool.check()
            raise

    def close(self) -> None:
        self.pool.close(timeout=5.0)

    def stats(self) -> dict:
        """The pool's size now and its counters (``psycopg_pool``'s ``get_stats``)."""
        return {"max_size": self.size, **self.pool.get_stats()}

    # -- connections ---------------------------------------------------------------------------
    def conn(self):
        """The connection bound to this thread (inside :meth:`hold`), else one that takes a pooled
        connection for each statement."""
        return getattr(self._bound, "conn", None) or self._free

    @contextlib.contextmanager
    def hold(self, timeout: float | None = None):
        """One connection for the block, bound to this thread (already bound: that one)."""
        bound = getattr(self._bound, "conn", None)
        if bound is not None:
            yield bound
            return
        raw = self.pool.getconn(timeout)
        try:
            self._bound.conn = c = PgConnection(raw=raw)
            yield c
        finally:
            self._bound.conn = None
            self.pool.putconn(raw)  # rolls back what a failed block left open; replaces it if broken

    def stream(self) -> "Stream":
        """A connection taken now (so that none is a 503 before a response starts), for one reader
        that may run on several threads in turn; :meth:`Stream.close` gives it back. At most
        :attr:`max_streams` at once (more wait ``timeout``, then fail like a busy pool)."""
        from psycopg_pool import PoolTimeout

        if not self._streams.acquire(timeout=self.timeout):
            raise PoolTimeout(f"{self.max_streams} exports are being streamed already (at most half of the "
                              f"{self.size} connections); retry once one has finished")
        try:
            return Stream(self, self.pool.getconn())
        except BaseException:
            self._streams.release()
            raise


class Stream:
    """A pooled connection held by one streaming reader (``with stream as conn: ...``)."""

    def __init__(self, owner: PgPool, raw) -> None:
        self._owner, self._raw = owner, raw
        self.conn = PgConnection(raw=raw)

    def __enter__(self) -> PgConnection:
        return self.conn

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        raw, self._raw = self._raw, None
        if raw is not None:
            try:
                self._owner.pool.putconn(raw)
            finally:
                self._owner._streams.release()

    def __del__(self) -> None:  # a response that never started streaming must not keep it
        try:
            self.close()
        except Exception:
            pass


class _Unbound:
    """``conn()`` outside a transaction: each statement on a pooled connection of its own."""

    in_transaction = False

    def __init__(self, owner: PgPool) -> None:
        self._owner = owner

    def _run(self, method: str, sql: str, *args):
        import psycopg
        from psycopg_pool import PoolTimeout

        for attempt in (1, 2):
            raw = self._owner.pool.getconn()
            try:
                return getattr(PgConnection(raw=raw), method)(sql, *args)
            except (psycopg.OperationalError, psycopg.InterfaceError) as exc:
                # Only a read whose connection broke is repeated (PoolTimeout: none to be had).
                if attempt == 2 or isinstance(exc, PoolTimeout) or not raw.broken or not _is_read(sql):
                    raise
            finally:
                self._owner.pool.putconn(raw)

    def execute(self, sql: str, params=None):
        return self._run("execute", sql, params)

    def executemany(self, sql: str, rows):
        return self._run("executemany", sql, rows)

    def executescript(self, sql: str) -> None:
        self._run("executescript", sql)


def _is_read(sql: str) -> bool:
    return sql.lstrip()[:6].upper() == "SELECT"

"""Rate-limit counters that every worker of a shared store counts in: ``rate_buckets``.

A bucket is a row ``(kind, key) -> (tokens, at)``: ``kind`` names the limit (``auth`` for
wrong experimenter tokens, ``visit`` for the public study link), ``key`` what is counted
(a client address). What a request does to a bucket is the caller's rule (``step``, a token
bucket in ``server.throttle``); this module only makes the read-change-write of one row atomic
across processes: the row is locked (an ``UPDATE`` that changes nothing, ``RETURNING`` it) for
the transaction, so two workers counting the same address at once count twice, never once.
A count is not worth a disk flush: on PostgreSQL its commit does not wait for one
(``synchronous_commit`` off for that transaction alone; a crash may forget the last counts).
On SQLite the file has one server, which counts in memory instead; the queries work there too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from .db import POSTGRESQL

R = TypeVar("R")
State = tuple[float, float]  # (tokens, at): what is left, and when (s since the epoch) it was counted

LOCK = "UPDATE rate_buckets SET at = at WHERE kind = ? AND key = ? RETURNING tokens, at"
INSERT = "INSERT INTO rate_buckets (kind, key, tokens, at) VALUES (?, ?, ?, ?) ON CONFLICT (kind, key) DO NOTHING"
UPDATE = "UPDATE rate_buckets SET tokens = ?, at = ? WHERE kind = ? AND key = ?"


def take(store, kind: str, key: str, step: Callable[[State | None], tuple[State, R]]) -> R:
    """Apply ``step`` to the stored state of ``(kind, key)`` (None: no row yet) and store the
    state it returns, in one transaction; returns what ``step`` returned beside the state."""
    with store.tx(immediate=False) as c:
        if store.dialect.name == POSTGRESQL:  # a count lost to a crash costs nothing: no wait for the WAL flush
            c.execute("SET LOCAL synchronous_commit TO OFF")
        for _ in range(2):  # a row another worker inserted meanwhile is locked and read on the second pass
            row = c.execute(LOCK, (kind, key)).fetchone()
            if row is not None:
                (tokens, at), result = step((float(row[0]), float(row[1])))
                c.execute(UPDATE, (tokens, at, kind, key))
                return result
            (tokens, at), result = step(None)
            if c.execute(INSERT, (kind, key, tokens, at)).rowcount == 1:
                return result
    raise RuntimeError(f"the rate_buckets row {kind}/{key} could neither be inserted nor locked")


def prune(store, kind: str, before: float) -> int:
    """Delete the ``kind`` buckets last counted before ``before`` (full again by then); returns how many."""
    with store.tx(immediate=False) as c:
        return c.execute("DELETE FROM rate_buckets WHERE kind = ? AND at < ?", (kind, before)).rowcount

"""Participant leases: at most one live session per participant, across every process of a store.

A session takes its participant's lease before it says hello and gives it back when it ends.
On SQLite the data folder has one server (its flock), so the leases are this process's own
(:class:`LocalLeases`). On PostgreSQL (:class:`PgLeases`) a lease is a session-level advisory
lock ``pg_try_advisory_lock(participant_id)`` held on one connection of the process: when the
process dies, its connection closes and the server frees every lease it held, so the
participant can resume on another worker at once, without heartbeats or time-outs.

Recovery uses the same rule: a running trial whose participant's lease nobody holds belongs to
no live session (its process stopped or died); :meth:`records.store.Store.recover` marks only
those interrupted, holding their leases meanwhile.
"""

from __future__ import annotations

import logging
import threading

log = logging.getLogger("hsc.store")


class LocalLeases:
    """Leases held in this process (one server per SQLite data folder)."""

    def __init__(self) -> None:
        self._held: set[int] = set()
        self._lock = threading.Lock()

    def take(self, participant_id: int) -> bool:
        """Take the participant's lease; False if a session (of any process) holds it."""
        with self._lock:
            if participant_id in self._held or not self._acquire(participant_id):
                return False
            self._held.add(participant_id)
            return True

    def release(self, participant_id: int) -> None:
        with self._lock:
            if participant_id in self._held:
                self._held.discard(participant_id)
                self._free(participant_id)

    def held(self) -> set[int]:
        with self._lock:
            return set(self._held)

    def unheld(self, participant_ids: set[int]) -> set[int]:
        """Those of ``participant_ids`` whose lease no process holds (as far as can be seen
        without taking them: the caller takes them to be sure)."""
        return set(participant_ids) - self.held()

    def close(self) -> None:
        with self._lock:
            self._held.clear()

    def _acquire(self, participant_id: int) -> bool:
        return True

    def _free(self, participant_id: int) -> None:
        pass


class PgLeases(LocalLeases):
    """Advisory locks on one connection of this process (``connect()`` makes it)."""

    def __init__(self, connect) -> None:
        super().__init__()
        self._connect = connect
        self._conn = None

    def _c(self):
        if self._conn is None or not self._conn.usable:
            lost = self._conn is not None
            self._conn = self._connect()
            if lost and self._held:  # the server freed them with the old connection: take them again
                for pid in list(self._held):
                    if not self._try(pid):
                        self._held.discard(pid)
                        log.error("the lease of participant %d was lost with the store connection and is now "
                                  "another session's", pid)
        return self._conn

    def _try(self, participant_id: int) -> bool:
        return bool(self._conn.execute("SELECT pg_try_advisory_lock(?)", (participant_id,)).fetchone()[0])

    def _acquire(self, participant_id: int) -> bool:
        self._c()
        return self._try(participant_id)

    def _free(self, participant_id: int) -> None:
        try:
            self._c().execute("SELECT pg_advisory_unlock(?)", (participant_id,))
        except Exception as exc:  # the connection is gone: the server has freed it already
            log.warning("could not release the lease of participant %d: %s", participant_id, exc)

    def unheld(self, participant_ids: set[int]) -> set[int]:
        """One query of the server's lock table (a recovery must not try every live session's lease)."""
        if not participant_ids:
            return set()
        with self._lock:
            rows = self._c().execute(
                "SELECT p FROM unnest(?::bigint[]) AS p WHERE NOT EXISTS (SELECT 1 FROM pg_locks l WHERE "
                "l.locktype = 'advisory' AND l.objsubid = 1 AND l.granted AND l.database = "
                "(SELECT oid FROM pg_database WHERE datname = current_database()) AND "
                "((l.classid::bigint << 32) | l.objid::bigint) = p)", (sorted(participant_ids),)).fetchall()
        return {r[0] for r in rows} - self.held()

    def close(self) -> None:
        with self._lock:
            self._held.clear()
            if self._conn is not None:
                try:
                    self._conn.close()
                except Exception:
                    pass
                self._conn = None

"""Participant leases: at most one live session per participant, across every process of a store.

A session takes its participant's lease before it says hello and gives it back when it ends.
On SQLite the data folder has one server (its flock), so the leases are this process's own
(:class:`LocalLeases`). On PostgreSQL (:class:`PgLeases`) a lease is a session-level advisory
lock ``pg_try_advisory_lock(participant_id)`` held on one connection of the process: when the
process dies, its connection closes and the server frees every lease it held, so the
participant can resume on another worker at once, without waiting for a time-out.

A live process can lose that connection too (PostgreSQL restarted, failed over, or the
backend was terminated): the server then frees its leases while its sessions go on. The
process notices within a second (:meth:`PgLeases.refresh`, called by the server every second)
and takes every lease again on a new connection; a lease that another session took meanwhile
(the participant connected elsewhere) is reported, and the server ends the local session
(close 1012: the page reconnects and is told where it stands).

Recovery uses the same rule, plus a heartbeat: a running trial whose participant's lease
nobody holds *and* whose session no worker has published for :data:`records.live.LIVE_S`
seconds belongs to no live session (its process stopped or died);
:meth:`records.store.Store.recover` marks only those interrupted, holding their leases
meanwhile. The heartbeat covers the seconds in which a live worker has not yet taken its
leases again after an outage.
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

    def refresh(self) -> set[int]:
        """Make sure every held lease is still held; returns those lost to another session
        (no longer held here). Local leases cannot be lost."""
        return set()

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
        self._retake = False  # the connection was lost: take the held leases again on the next one
        self._lost: set[int] = set()  # leases another session took while ours were gone

    def _c(self):
        if self._conn is not None and self._conn.usable:
            return self._conn
        if self._conn is not None:  # the server closed it, and freed our leases with it
            self._retake = bool(self._held)
            try:
                self._conn.close()
            except Exception:
                pass
            self._conn = None
        self._conn = self._connect()  # raises while the server is down: the leases stay to re-take
        if self._retake:
            self._take_again()
        return self._conn

    def _take_again(self) -> None:
        kept = []
        for pid in sorted(self._held):
            if self._try(pid):
                kept.append(pid)
                continue
            self._held.discard(pid)
            self._lost.add(pid)
            log.error("the lease of participant %d was lost with the store connection and is now another "
                      "session's: its session here ends", pid)
        self._retake = False
        log.warning("took %d lease(s) again on a new store connection", len(kept))

    def _run(self, sql: str, params=None):
        """``sql`` on the lease connection; once more on a new one if the server had closed it."""
        try:
            return self._c().execute(sql, params)
        except Exception:
            if self._conn is not None and self._conn.usable:
                raise  # not the connection
            return self._c().execute(sql, params)

    def refresh(self) -> set[int]:
        """One round trip on the lease connection; if the server closed it, a new one with every
        held lease taken again (raises while the server cannot be reached: call again later)."""
        with self._lock:
            self._run("SELECT 1")
            lost, self._lost = self._lost, set()
            return lost

    def _try(self, participant_id: int) -> bool:
        return bool(self._conn.execute("SELECT pg_try_advisory_lock(?)", (participant_id,)).fetchone()[0])

    def _acquire(self, participant_id: int) -> bool:
        return bool(self._run("SELECT pg_try_advisory_lock(?)", (participant_id,)).fetchone()[0])

    def _free(self, participant_id: int) -> None:
        if self._conn is None or not self._conn.usable:
            return  # the connection is gone, and the server freed the lease with it
        try:
            self._conn.execute("SELECT pg_advisory_unlock(?)", (participant_id,))
        except Exception as exc:  # the connection is gone: the server has freed it already
            log.warning("could not release the lease of participant %d: %s", participant_id, exc)

    def unheld(self, participant_ids: set[int]) -> set[int]:
        """One query of the server's lock table (a recovery must not try every live session's lease)."""
        if not participant_ids:
            return set()
        with self._lock:
            rows = self._run(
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

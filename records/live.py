"""What every worker of a shared store is doing now: its live sessions, published ~1 Hz.

A worker replaces its rows of ``live_sessions`` (one a live session: the participant, the
worker, the session's live view as JSON, when it was published) every second; the dashboard's
``GET /api/sessions`` on any worker shows its own sessions and the other workers' fresh rows. A
dead worker's rows go stale (older than :data:`FRESH_S`) and are no longer shown; the next
worker to start or publish deletes rows older than a minute.

The rows are also the sessions' heartbeat: recovery (:meth:`records.store.Store.recover`)
leaves alone the trials of participants published within :data:`LIVE_S`, even when their
lease is free (a live worker taking its leases again after an outage). Times are each worker's
``time.time()``: the machines' clocks must agree to well within ``LIVE_S`` (NTP does).

Each worker also publishes a row of ``workers`` (its live sessions' count and a fresh link to
its 3D monitor), so that any worker can list every worker's monitor.
"""

from __future__ import annotations

import json
import time

FRESH_S = 3.0  # rows older than this are a dead (or stalled) worker's
STALE_S = 60.0  # rows older than this are deleted
LIVE_S = 10.0  # a session published this recently may be alive: recovery leaves its trials alone


class LiveQueries:
    """A part of :class:`records.store.Store`."""

    def publish_live(self, worker: str, views: list[dict], now: float | None = None) -> None:
        """Replace ``worker``'s rows with ``views`` (each a session's live view, with ``participant_id``)."""
        now = time.time() if now is None else now
        with self.tx(immediate=False) as c:
            c.execute("DELETE FROM live_sessions WHERE worker = ? OR seen_at < ?", (worker, now - STALE_S))
            if views:
                c.executemany("INSERT INTO live_sessions (participant_id, worker, data, seen_at) VALUES (?, ?, ?, ?) "
                              "ON CONFLICT (participant_id) DO UPDATE SET worker = excluded.worker, "
                              "data = excluded.data, seen_at = excluded.seen_at",
                              [(v["participant_id"], worker, json.dumps(v), now) for v in views])

    def live_elsewhere(self, worker: str, now: float | None = None) -> list[dict]:
        """The other workers' fresh live views, each with its ``worker``."""
        now = time.time() if now is None else now
        rows = self.conn().execute("SELECT worker, data FROM live_sessions WHERE worker <> ? AND seen_at >= ? "
                                   "ORDER BY participant_id", (worker, now - FRESH_S)).fetchall()
        return [{**json.loads(data), "worker": w} for w, data in rows]

    def live_participants(self, within: float = LIVE_S, now: float | None = None) -> set[int]:
        """Participants whose session some worker published within the last ``within`` seconds."""
        now = time.time() if now is None else now
        return {r[0] for r in self.conn().execute("SELECT participant_id FROM live_sessions WHERE seen_at >= ?",
                                                  (now - within,)).fetchall()}

    def still_enrolled(self, participant_ids: set[int]) -> set[int]:
        """Those of ``participant_ids`` that exist and are not withdrawn."""
        ids = sorted(participant_ids)
        if not ids:
            return set()
        return {r[0] for r in self.conn().execute(
            f"SELECT id FROM participants WHERE withdrawn_at IS NULL AND id IN ({', '.join('?' * len(ids))})",
            ids).fetchall()}

    def publish_worker(self, worker: str, sessions: int, monitor_link: str | None, now: float | None = None) -> None:
        """``worker``'s row of ``workers``: its live sessions and its 3D monitor's link (None: off)."""
        now = time.time() if now is None else now
        with self.tx(immediate=False) as c:
            c.execute("DELETE FROM workers WHERE seen_at < ?", (now - STALE_S,))
            c.execute("INSERT INTO workers (worker, sessions, monitor_link, seen_at) VALUES (?, ?, ?, ?) "
                      "ON CONFLICT (worker) DO UPDATE SET sessions = excluded.sessions, "
                      "monitor_link = excluded.monitor_link, seen_at = excluded.seen_at",
                      (worker, sessions, monitor_link, now))

    def forget_worker(self, worker: str) -> None:
        """A worker stopping: its rows go at once."""
        with self.tx(immediate=False) as c:
            c.execute("DELETE FROM workers WHERE worker = ?", (worker,))
            c.execute("DELETE FROM live_sessions WHERE worker = ?", (worker,))

    def live_workers(self, now: float | None = None) -> list[dict]:
        """Every worker that published within :data:`FRESH_S`: ``worker``, ``sessions``,
        ``monitor_link``, ``seen_at``, by name."""
        now = time.time() if now is None else now
        rows = self.conn().execute("SELECT worker, sessions, monitor_link, seen_at FROM workers WHERE seen_at >= ? "
                                   "ORDER BY worker", (now - FRESH_S,)).fetchall()
        return [dict(zip(("worker", "sessions", "monitor_link", "seen_at"), r)) for r in rows]

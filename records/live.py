"""What every worker of a shared store is doing now: its live sessions, published ~1 Hz.

A worker replaces its rows of ``live_sessions`` (one a live session: the participant, the
worker, the session's live view as JSON, when it was published) every second; the dashboard's
``GET /api/sessions`` on any worker shows its own sessions and the other workers' fresh rows. A
dead worker's rows go stale (older than :data:`FRESH_S`) and are no longer shown; the next
worker to start or publish deletes rows older than a minute.
"""

from __future__ import annotations

import json
import time

FRESH_S = 3.0  # rows older than this are a dead (or stalled) worker's
STALE_S = 60.0  # rows older than this are deleted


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

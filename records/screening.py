"""The store's queries of the device and connection check and of the page's latency figures
(see :mod:`records.store`; docs/latency.md).

A check attempt is one ``screenings`` row: the reasons it failed (``[]``: passed) and the figures
the page measured. A participant who fails the last allowed attempt is *screened out*
(``participants.screened_out_at`` and ``screened_out_reason``): in the same transaction their
session events (the connection's address, user agent, device description) are erased, so
that nothing but the reasons and the figures is kept for them (and the participant row
itself: its token, its panel ID and consent, which the panel needs to pay them).
"""

from __future__ import annotations

import json
import time

from .rows import NotFound, check_id, decode
from .status import TrialStatus

INSERT_SCREENING = ("INSERT INTO screenings (participant_id, study_id, attempt, passed, reasons, figures, t_wall) "
                    "SELECT id, study_id, ?, ?, ?, ?, ? FROM participants WHERE id = ?")


class ScreeningQueries:
    """Check attempts, screening out, and each trial's latency summary from the page."""

    def save_screening(self, participant_id: int, attempt: int, reasons: list, figures: dict, conn=None) -> None:
        """Store one check attempt (passed when ``reasons`` is empty)."""
        c = conn or self.conn()
        n = c.execute(INSERT_SCREENING, (attempt, int(not reasons), json.dumps(reasons), json.dumps(figures),
                                         time.time(), participant_id)).rowcount
        if n != 1:
            raise NotFound(f"no participant with id {participant_id}")

    def screen_out(self, participant_id: int, attempt: int, reasons: list, figures: dict, conn=None) -> None:
        """The last allowed attempt failed: store it, mark the participant screened out (the first
        reason's code as ``screened_out_reason``), erase their session events."""
        if conn is None:
            with self.tx(immediate=True) as c:
                return self.screen_out(participant_id, attempt, reasons, figures, conn=c)
        self.save_screening(participant_id, attempt, reasons, figures, conn=conn)
        why = ", ".join(r["code"] for r in reasons) or "failed"
        conn.execute("UPDATE participants SET screened_out_at = ?, screened_out_reason = ? WHERE id = ? "
                     "AND screened_out_at IS NULL", (time.time(), why, participant_id))
        conn.execute("DELETE FROM events WHERE participant_id = ?", (participant_id,))

    def screenings(self, participant_id: int) -> list[dict]:
        """The participant's check attempts, oldest first (``reasons``, ``figures`` decoded)."""
        rows = self.conn().execute("SELECT * FROM screenings WHERE participant_id = ? ORDER BY attempt, id",
                                   (participant_id,)).fetchall()
        return [decode(r, ("reasons", "figures")) for r in rows]

    def list_screenings(self, study_id: int) -> list[dict]:
        self.get_study(study_id)
        rows = self.conn().execute("SELECT * FROM screenings WHERE study_id = ? ORDER BY participant_id, attempt",
                                   (study_id,)).fetchall()
        return [decode(r, ("reasons", "figures")) for r in rows]

    def set_trial_latency(self, trial_id: int, participant_id: int, summary: dict, conn=None) -> bool:
        """The page's latency summary of its trial, sent after the trial's last tick, before or
        after the trial's end is committed (its own column); the first one sent is kept. False if
        the trial is not the participant's, has not run, or already has one."""
        check_id("trial", trial_id)
        c = conn or self.conn()
        return c.execute("UPDATE trials SET latency = ? WHERE id = ? AND participant_id = ? AND status IN (?, ?) "
                         "AND latency IS NULL", (json.dumps(summary), trial_id, participant_id,
                                                 TrialStatus.RUNNING.value, TrialStatus.COMPLETED.value)
                         ).rowcount == 1

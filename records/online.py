"""The store's queries of a study run online (see :mod:`records.store`): its public link, the
panel IDs and consent of participants, declines, questionnaire answers, deletion with its audit.

:class:`OnlineQueries` is a part of :class:`records.store.Store` (its ``conn()`` and ``tx()``).
Deleting erases every row of the participant (or study) and leaves one ``audit`` row that
names the action, the ids and how many rows went, and nothing personal (no token, no panel ID).
"""

from __future__ import annotations

import json
import time

from .rows import NotFound, check_id, decode

#: Tables a participant's rows live in, in the order they are erased (children first).
PARTICIPANT_TABLES = ("tick_blocks", "events", "answers", "screenings", "trials")
ANSWER_COLUMNS = ("participant_id", "study_id", "questionnaire", "block", "condition", "item", "value", "text",
                  "t_wall")


class OnlineQueries:
    """Public links, panel participants, consent, declines, answers, deletion."""

    # -- the public link -------------------------------------------------------------------
    def set_link(self, study_id: int, slug: str | None, is_open: bool) -> dict:
        """Open or close the study's public link; ``slug`` is kept once set (None: keep)."""
        check_id("study", study_id)
        with self.tx(immediate=True) as c:
            n = c.execute("UPDATE studies SET slug = COALESCE(slug, ?), link_open = ? WHERE id = ?",
                          (slug, int(is_open), study_id)).rowcount
            if n != 1:
                raise NotFound(f"no study with id {study_id}")
        return self.get_study(study_id)

    def study_by_slug(self, slug: str) -> dict | None:
        row = self.conn().execute("SELECT * FROM studies WHERE slug = ?", (slug,)).fetchone()
        return decode(row, ("protocol", "expert"))

    # -- participants of a panel ---------------------------------------------------------------
    def participant_by_external(self, study_id: int, external_id: str) -> dict | None:
        row = self.conn().execute("SELECT * FROM participants WHERE study_id = ? AND external_id = ?",
                                  (study_id, external_id)).fetchone()
        return decode(row, ("condition_order", "panel"))

    def set_panel(self, participant_id: int, external_id: str | None, panel: dict, consented_at: float | None,
                  consent_digest: str | None) -> None:
        """The panel IDs and consent of a participant just enrolled (inside the enrollment's transaction)."""
        self.conn().execute(
            "UPDATE participants SET external_id = ?, panel = ?, consented_at = ?, consent_digest = ? WHERE id = ?",
            (external_id, json.dumps(panel) if panel else None, consented_at, consent_digest, participant_id))

    def answer_consent(self, participant_id: int, agree: bool, consent_digest: str) -> bool:
        """A participant enrolled by hand answers the consent page: agreed (consent stored) or
        declined (``declined_at``, and withdrawn: out of the balancing, the link runs nothing).
        False if they had already answered (nothing changes)."""
        now = time.time()
        with self.tx(immediate=True) as c:
            if agree:
                sql = "UPDATE participants SET consented_at = ?, consent_digest = ? WHERE id = ?"
                args = (now, consent_digest, participant_id)
            else:
                sql = ("UPDATE participants SET declined_at = ?, consent_digest = ?, withdrawn_at = ?, "
                       "withdrawn_reason = 'declined consent' WHERE id = ?")
                args = (now, consent_digest, now, participant_id)
            return c.execute(sql + " AND consented_at IS NULL AND declined_at IS NULL", args).rowcount == 1

    def mark_completion_shown(self, participant_id: int, conn=None) -> None:
        """The completion code (or redirect) was shown: the first time is kept."""
        c = conn or self.conn()
        c.execute("UPDATE participants SET completion_shown_at = ? WHERE id = ? AND completion_shown_at IS NULL",
                  (time.time(), participant_id))

    def add_decline(self, study_id: int, consent_digest: str) -> int:
        """A visitor declined consent: one row, nothing else (no participant is enrolled)."""
        with self.tx(immediate=True) as c:
            return c.execute("INSERT INTO declines (study_id, t_wall, consent_digest) VALUES (?, ?, ?) RETURNING id",
                             (study_id, time.time(), consent_digest)).fetchone()[0]

    def count_declines(self, study_id: int) -> int:
        return self.conn().execute("SELECT COUNT(*) FROM declines WHERE study_id = ?", (study_id,)).fetchone()[0]

    def participant_progress(self, study_id: int, completed: str, connect_event: str) -> dict[int, tuple[int, bool]]:
        """participant id -> (distinct trials of status ``completed``, started: a trial or a connect event)."""
        return {pid: (n, bool(started)) for pid, n, started in
                self.conn().execute(_progress_sql(), (completed, connect_event, study_id))}

    # -- questionnaire answers ------------------------------------------------------------------
    def save_answers(self, rows: list[tuple], conn=None) -> int:
        """Store one questionnaire's answers, tuples in :data:`ANSWER_COLUMNS` order without the
        last (``t_wall``, now); an item already answered (a resent message) is kept as first
        stored. Returns the rows stored."""
        now = time.time()
        c = conn or self.conn()
        cur = c.executemany(f"INSERT INTO answers ({', '.join(ANSWER_COLUMNS)}) "
                            f"VALUES ({', '.join('?' * len(ANSWER_COLUMNS))}) ON CONFLICT DO NOTHING",
                            [(*r, now) for r in rows])
        return cur.rowcount

    def answered(self, participant_id: int) -> set[tuple[str, int]]:
        """``(questionnaire, block)`` pairs the participant has answered."""
        return {(q, b) for q, b in self.conn().execute(
            "SELECT DISTINCT questionnaire, block FROM answers WHERE participant_id = ?", (participant_id,))}

    def list_answers(self, study_id: int) -> list[dict]:
        self.get_study(study_id)
        rows = self.conn().execute("SELECT * FROM answers WHERE study_id = ? ORDER BY participant_id, id",
                                   (study_id,)).fetchall()
        return [dict(r) for r in rows]

    # -- deletion ------------------------------------------------------------------------------
    def delete_participant(self, participant_id: int, reason: str | None = None) -> dict:
        """Erase the participant and every row of theirs; returns the audit row."""
        check_id("participant", participant_id)
        with self.tx(immediate=True) as c:
            row = c.execute("SELECT study_id FROM participants WHERE id = ?", (participant_id,)).fetchone()
            if row is None:
                raise NotFound(f"no participant with id {participant_id}")
            counts = self._erase_participants(c, "participant_id = ?", (participant_id,))
            return self._audit(c, "delete_participant", row[0], participant_id, {**counts, "reason": reason})

    def delete_study(self, study_id: int, reason: str | None = None) -> dict:
        """Erase the study, its participants and all their rows; returns the audit row."""
        check_id("study", study_id)
        with self.tx(immediate=True) as c:
            if c.execute("SELECT 1 FROM studies WHERE id = ?", (study_id,)).fetchone() is None:
                raise NotFound(f"no study with id {study_id}")
            counts = self._erase_participants(
                c, "participant_id IN (SELECT id FROM participants WHERE study_id = ?)", (study_id,))
            for table in ("declines", "expert_models", "enrollment_counters"):
                counts[table] = c.execute(f"DELETE FROM {table} WHERE study_id = ?", (study_id,)).rowcount
            c.execute("DELETE FROM studies WHERE id = ?", (study_id,))
            return self._audit(c, "delete_study", study_id, None, {**counts, "reason": reason})

    @staticmethod
    def _erase_participants(c, where: str, args: tuple) -> dict:
        counts = {t: c.execute(f"DELETE FROM {t} WHERE {where}", args).rowcount for t in PARTICIPANT_TABLES}
        counts["participants"] = c.execute(f"DELETE FROM participants WHERE {where.replace('participant_id', 'id')}",
                                           args).rowcount
        return counts

    @staticmethod
    def _audit(c, action: str, study_id: int | None, participant_id: int | None, detail: dict) -> dict:
        aid = c.execute("INSERT INTO audit (t_wall, action, study_id, participant_id, detail) VALUES (?,?,?,?,?)"
                        " RETURNING id", (time.time(), action, study_id, participant_id, json.dumps(detail))).fetchone()[0]
        return decode(c.execute("SELECT * FROM audit WHERE id = ?", (aid,)).fetchone(), ("detail",))

    def list_audit(self) -> list[dict]:
        return [decode(r, ("detail",)) for r in self.conn().execute("SELECT * FROM audit ORDER BY id")]


def _progress_sql() -> str:
    return ("SELECT p.id, (SELECT COUNT(DISTINCT t.idx) FROM trials t WHERE t.participant_id = p.id AND t.status = ?),"
            " (EXISTS (SELECT 1 FROM trials t WHERE t.participant_id = p.id) OR EXISTS (SELECT 1 FROM events e"
            " WHERE e.participant_id = p.id AND e.kind = ?)) FROM participants p WHERE p.study_id = ?")

"""A participant's life on a running platform: enrolled (by the experimenter or through the
public link), withdrawn, deleted; a study deleted with all its participants.

Mixed into :class:`server.runtime.Runtime`. The assignment itself is
:mod:`studies.enrollment`'s (one store transaction); what is the server's here is the live
session: a withdrawn or deleted participant's connection is closed (4403), on this worker or,
on a shared store, on another (a notice, :mod:`records.notices`), and everything it wrote is
stored before the rows change.
"""

from __future__ import annotations

import asyncio

from records.status import Role
from studies.enrollment import enroll, enroll_visitor

from .admin_token import new_token


class Participation:
    """Mixed in: the runtime's ``store``, ``sessions`` (the live ones), ``peers``, ``writer``,
    ``default_study_id`` and ``forget_study``."""

    def enroll(self, study_id: int, role: str = Role.NOVICE) -> dict:
        return enroll(self.store, study_id, new_token(), role)

    def enroll_visitor(self, study_id: int, panel: dict, consent_digest: str | None) -> tuple[dict, bool]:
        """A consenting visitor of the public link: ``(participant, resumed)`` (studies.enrollment)."""
        return enroll_visitor(self.store, study_id, new_token(), panel, consent_digest)

    async def _end_session(self, participant_id: int, reason: str = "withdrawn") -> None:
        """Close a live session of the participant (4403), on this worker or any other (a notice,
        records.notices), and wait until all it wrote is stored."""
        p = await asyncio.to_thread(self.store.get_participant, participant_id)
        if p["token"] in self.sessions:
            await self.sessions[p["token"]].end_participation()
        elif self.peers is not None:
            await self.peers.end_elsewhere(participant_id, reason)
        await self.writer.flush()

    async def withdraw(self, participant_id: int, reason: str | None = None) -> dict:
        """Mark a participant withdrawn: out of the balancing counts from now on; a live session is
        closed (its page shows the refusal) and the link runs nothing more."""
        p = await asyncio.to_thread(self.store.withdraw_participant, participant_id, reason)
        await self._end_session(participant_id)
        return p

    async def delete_participant(self, participant_id: int, reason: str | None = None) -> dict:
        """Erase the participant's rows (after closing a live session); returns the audit row."""
        await asyncio.to_thread(self.store.withdraw_participant, participant_id, "deleting")
        await self._end_session(participant_id, "deleted")
        return await asyncio.to_thread(self.store.delete_participant, participant_id, reason)

    async def delete_study(self, study_id: int, reason: str | None = None) -> dict:
        """Erase a study (not the default one) and everything of its participants."""
        if study_id == self.default_study_id:
            raise ValueError("the default study cannot be deleted (hsc serve's participant links use it); "
                             "delete its participants one by one instead")
        people = await asyncio.to_thread(self.store.list_participants, study_id)
        for p in people:
            if p["withdrawn_at"] is None:
                await asyncio.to_thread(self.store.withdraw_participant, p["id"], "deleting")
            await self._end_session(p["id"], "deleted")
        audit = await asyncio.to_thread(self.store.delete_study, study_id, reason)
        self.forget_study(study_id)
        return audit

"""Enrollment: a new participant's index, condition order and seed, assigned in one transaction.

The order comes from :func:`studies.ordering.assign_order` with the counts of the study's
active participants (:func:`studies.ordering.active_order_counts`), all inside one
``BEGIN IMMEDIATE`` transaction: concurrent enrollments never share an index or a count.
"""

from __future__ import annotations

import time

from records.store import Store

from . import ordering
from .protocol import coerce

ROLES = ("novice", "expert", "pilot")


def enroll(store: Store, study_id: int, token: str, role: str = "novice", now: float | None = None) -> dict:
    """Enroll a participant with the next enrollment index of (study, role); returns their row.

    ``now``: the time the abandonment rule is judged at (default: the clock).
    """
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, found {role!r}")
    with store.tx(immediate=True):
        study = store.get_study(study_id)
        protocol = coerce(study["protocol"])
        index = store.count_participants(study_id, role)
        counts = ordering.active_order_counts(store.participant_starts(study_id), protocol.abandon_after,
                                              time.time() if now is None else now)
        order, seed = ordering.assign_order(protocol, index, study["seed"], counts)
        pid = store.add_participant(study_id, token, role, index, order, seed)
    return store.get_participant(pid)

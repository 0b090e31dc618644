"""Enrollment: a new participant's index, condition order and seed, assigned in one transaction.

The order comes from :func:`studies.ordering.assign_order` with the counts of the study's
active participants (:func:`studies.ordering.active_order_counts`), all inside one
``BEGIN IMMEDIATE`` transaction: concurrent enrollments never share an index or a count.
"""

from __future__ import annotations

import time

from records.status import Role
from records.store import Store

from . import ordering
from .protocol import coerce

ROLES = tuple(r.value for r in Role)


def enroll(store: Store, study_id: int, token: str, role: str = Role.NOVICE, now: float | None = None) -> dict:
    """Enroll a participant with the next enrollment index of (study, role); returns their row.

    ``now``: the time the abandonment rule is judged at (default: the clock).
    """
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, found {role!r}")
    role = Role(role)
    with store.tx(immediate=True):
        pid = _add(store, study_id, token, role, now)
    return store.get_participant(pid)


def _add(store: Store, study_id: int, token: str, role: str, now: float | None) -> int:
    """(inside the caller's transaction) The next participant of (study, role): index, order, seed."""
    study = store.get_study(study_id)
    protocol = coerce(study["protocol"])
    index = store.next_enrollment_index(study_id, role)
    counts = ordering.active_order_counts(store.participant_starts(study_id), protocol.abandon_after,
                                          time.time() if now is None else now)
    order, seed = ordering.assign_order(protocol, index, study["seed"], counts)
    return store.add_participant(study_id, token, role, index, order, seed)


def enroll_visitor(store: Store, study_id: int, token: str, panel: dict[str, str],
                   consent_digest: str | None, now: float | None = None) -> tuple[dict, bool]:
    """A visitor of the study's public link who consented: ``(participant, resumed)``.

    ``panel``: the protocol's panel parameters of the visit; a visitor whose external ID (the
    protocol's ``[panel] id_param``) is already enrolled in the study gets that participant back
    (``resumed``), else a new novice is enrolled, in the same transaction as the balanced count.
    """
    protocol = coerce(store.get_study(study_id)["protocol"])
    id_param = protocol.pages.panel.id_param
    external = panel.get(id_param) if id_param else None
    with store.tx(immediate=True):
        if external:
            found = store.participant_by_external(study_id, external)
            if found is not None:
                return found, True
        pid = _add(store, study_id, token, Role.NOVICE, now)
        store.set_panel(pid, external or None, panel, time.time() if consent_digest else None, consent_digest)
    return store.get_participant(pid), False

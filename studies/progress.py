"""How far a study is: its novices by status and by block order against the target, and the
order the next novice gets (``GET /api/studies/{id}/progress``, the dashboard's progress panel).

The counts are the balancing's own (:func:`studies.ordering.active_order_counts`: novices who
are not withdrawn nor abandoned); the next order is :func:`studies.ordering.assign_order` of
those counts at the next enrollment index - what an enrollment now would give (a concurrent one
may take it first). Pilots and experts are counted apart: they are in no balancing or analysis.
"""

from __future__ import annotations

import math
import time

from records.status import ParticipantStatus, Role
from records.store import Store

from . import lifecycle, ordering
from .protocol import coerce


def progress(store: Store, study_id: int, now: float | None = None) -> dict:
    study = store.get_study(study_id)
    protocol = coerce(study["protocol"])
    now = time.time() if now is None else now
    people = lifecycle.participants(store, study_id, now)
    novices = [p for p in people if p["role"] in ordering.BALANCED_ROLES]
    by_status = {s: sum(p["status"] == s for p in novices) for s in lifecycle.STATUSES}
    others = {r: sum(p["role"] == r for p in people) for r in sorted({p["role"] for p in people} - set(ordering.BALANCED_ROLES))}
    active = ordering.active_order_counts(store.participant_starts(study_id), protocol.abandon_after, now)
    orders = ordering.block_orders(protocol.condition_names) if protocol.ordering == "balanced" else sorted(
        {tuple(p["condition_order"]) for p in novices})
    rows = [{"order": list(o), "active": active.get(o, 0),
             "completed": sum(tuple(p["condition_order"]) == o and p["status"] == ParticipantStatus.COMPLETED for p in novices),
             "in_progress": sum(tuple(p["condition_order"]) == o and p["status"] == ParticipantStatus.IN_PROGRESS
                                for p in novices)}
            for o in orders]
    index = store.peek_enrollment_index(study_id, Role.NOVICE)
    next_order, _ = ordering.assign_order(protocol, index, study["seed"], active)
    target = protocol.target_participants
    k = math.factorial(len(protocol.conditions))
    return {"study_id": study_id, "ordering": protocol.ordering, "target": target or None,
            "target_per_order": (target / k if target and protocol.ordering == "balanced" else None),
            "completed": by_status["completed"], "remaining": max(0, target - by_status["completed"]) if target else None,
            "by_status": by_status, "other_roles": others, "by_order": rows,
            "next": {"enrollment_index": index, "order": next_order,
                     "rule": {"balanced": "one of the least-used orders among the active novices (ties: seeded)",
                              "blocked-random": "a seeded random order of the blocks",
                              "interleaved": "a seeded first round; conditions alternate trial by trial"}[protocol.ordering]}}

"""Counterbalancing and trial sequences: pure functions of (protocol, enrollment index, seed, counts).

The database write is elsewhere (:func:`studies.enrollment.enroll` calls :func:`assign_order`
inside one ``BEGIN IMMEDIATE`` transaction with the counts of the orders of the study's
*active* participants, :func:`active_order_counts`). Reference: docs/studies.md.

* ``blocked-random`` (the paper): the condition blocks in a seeded random order.
* ``balanced``: all k! block orders; a new participant gets one of the least used orders
  (ties broken by a seeded draw), so every k! consecutive active enrollments cover each
  order once and 2 k! cover each exactly twice.
* ``interleaved``: conditions alternate trial by trial in rounds; each round holds every
  condition once in a seeded order, never repeating a condition across a round boundary.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from records.status import Role

from .conditions import PRACTICE  # noqa: F401 - the condition name of practice trials (block -1)
from .protocol import Protocol

X0_SAME_STREAM = 0x5A4E  # seed stream of the shared x0 set (same_x0_across_conditions)
X0_PRACTICE_STREAM = 0x5052  # seed stream of the practice trials' x0
#: Roles whose participants are counterbalanced (pilots and experts are kept out).
BALANCED_ROLES = (Role.NOVICE,)
#: Roles that go through the participant's whole flow: the consent page, the questionnaires and
#: the end screen with its code (a pilot previews it; an expert records demonstrations only).
FLOW_ROLES = (Role.NOVICE, Role.PILOT)


def derive_seed(*parts: int) -> int:
    """A 63-bit seed from integers, stable across runs and platforms."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(2, np.uint64)[0] >> np.uint64(1))


def block_orders(conditions) -> list[tuple[str, ...]]:
    """Every order of the conditions (k! of them), in lexicographic order of positions."""
    return list(itertools.permutations(tuple(conditions)))


def participant_seed(study_seed: int, enrollment_index: int) -> int:
    return derive_seed(study_seed, enrollment_index)


def assign_order(protocol: Protocol, enrollment_index: int, study_seed: int,
                 counts: Mapping[tuple[str, ...], int] | None = None) -> tuple[list[str], int]:
    """The condition order of a new participant and their seed.

    Parameters
    ----------
    counts
        Number of active participants (completed or in progress; not pilots, not
        withdrawn or abandoned) per block order. Only ``balanced`` uses it.
    """
    seed = participant_seed(study_seed, enrollment_index)
    conds = list(protocol.condition_names)
    rng = np.random.default_rng(derive_seed(study_seed, enrollment_index, 1))
    if protocol.ordering == "balanced":
        orders = block_orders(conds)
        counts = counts or {}
        low = min(counts.get(o, 0) for o in orders)
        candidates = [o for o in orders if counts.get(o, 0) == low]
        return list(candidates[int(rng.integers(len(candidates)))]), seed
    return [conds[i] for i in rng.permutation(len(conds))], seed


def is_active(participant: Mapping, cutoff: float) -> bool:
    """Whether a participant counts for the balancing: a counterbalanced role, not withdrawn, not
    screened out by the device check, and not abandoned - abandoned means enrolled before
    ``cutoff`` (now minus the protocol's ``abandon_after``) and never started (no trial, never
    connected).

    ``participant``: ``role``, ``withdrawn_at``, ``screened_out_at`` (optional), ``created_at`` and
    ``started`` (``records.store.Store.participant_starts``).
    """
    abandoned = participant["created_at"] < cutoff and not participant["started"]
    return (participant["role"] in BALANCED_ROLES and participant["withdrawn_at"] is None
            and participant.get("screened_out_at") is None and not abandoned)


def active_order_counts(participants, abandon_after: float, now: float) -> dict[tuple[str, ...], int]:
    """Block orders of the active participants (:func:`is_active`): order -> how many use it."""
    cutoff = now - abandon_after
    counts: dict[tuple[str, ...], int] = {}
    for p in participants:
        if is_active(p, cutoff):
            key = tuple(p["condition_order"])
            counts[key] = counts.get(key, 0) + 1
    return counts


@dataclass(frozen=True)
class Slot:
    """One trial in a participant's sequence."""

    index: int  # 0-based over the whole sequence (practice first)
    block: int  # block position (-1: practice; interleaved: the round)
    condition: str
    rep: int  # repetition of this condition (0-based)
    seed: int  # seeds the trial's x0


def trial_number(index: int, condition: str, practice_trials: int) -> int:
    """The number a participant sees for trial ``index`` (0-based over the whole sequence):
    practice trials from 1 ("Practice 2 of 3"), scored trials from 1 after them ("Trial 1 of 30";
    ``practice_trials``: the participant's practice block, 0 for an expert). As web/flow.js."""
    return index + 1 if condition == PRACTICE else index - practice_trials + 1


def interleaved_sequence(order: list[str], rounds: int, seed: int) -> list[str]:
    """``rounds`` rounds, each every condition once in a seeded order; the first round is
    ``order``; no condition twice in a row across a round boundary (when k > 1)."""
    rng = np.random.default_rng(derive_seed(seed, 2))
    seq, prev = [], None
    for r in range(rounds):
        rnd = list(order) if r == 0 else [order[i] for i in rng.permutation(len(order))]
        if len(rnd) > 1 and rnd[0] == prev:
            rnd[0], rnd[-1] = rnd[-1], rnd[0]
        seq += rnd
        prev = rnd[-1]
    return seq


def trial_sequence(protocol: Protocol, order: list[str], seed: int, role: str = Role.NOVICE) -> list[Slot]:
    """Every trial of a participant, in the order they are run.

    ``seed`` is the participant's seed. Each scored trial's x0 seed is derived from it and
    the trial's position among the scored trials (so the length of the practice block does
    not change them), or - with ``same_x0_across_conditions`` - from the repetition number
    only, so the same x0 set repeats in every condition. Practice trials draw from their own
    stream.
    """
    slots: list[tuple[int, str, int]] = []
    if role == Role.EXPERT:
        slots = [(0, "manual", j) for j in range(protocol.expert_trials)]
    else:
        slots += [(-1, PRACTICE, j) for j in range(protocol.practice_trials)]
        n = protocol.trials_per_condition
        if protocol.ordering == "interleaved":
            reps: dict[str, int] = {}
            for i, c in enumerate(interleaved_sequence(order, n, seed)):
                slots.append((i // len(order), c, reps.get(c, 0)))
                reps[c] = reps.get(c, 0) + 1
        else:
            slots += [(b, c, j) for b, c in enumerate(order) for j in range(n)]
    out = []
    n_practice = sum(cond == PRACTICE for _, cond, _ in slots)
    for i, (block, cond, rep) in enumerate(slots):
        if cond == PRACTICE:
            s = derive_seed(seed, X0_PRACTICE_STREAM, rep)
        elif protocol.same_x0_across_conditions:
            s = derive_seed(seed, X0_SAME_STREAM, rep)
        else:
            s = derive_seed(seed, i - n_practice)
        out.append(Slot(i, block, cond, rep, s))
    return out

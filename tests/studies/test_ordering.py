"""studies.ordering: pure counterbalancing and trial sequences."""

from collections import Counter
from itertools import permutations

import numpy as np

from core.plant import PlanarQuadrotor
from studies import plan
from studies import ordering
from studies.protocol import load


def test_balanced_covers_all_six_orders_twice_in_twelve():
    p = load().with_overrides({"ordering": "balanced"})
    counts: Counter = Counter()
    for i in range(12):
        order, _ = ordering.assign_order(p, i, 123, counts)
        counts[tuple(order)] += 1
    assert set(counts) == set(permutations(("manual", "mda", "hybrid")))
    assert set(counts.values()) == {2}


def test_blocked_random_is_seeded_and_pure():
    p = load()
    a = [ordering.assign_order(p, i, 5)[0] for i in range(20)]
    assert a == [ordering.assign_order(p, i, 5)[0] for i in range(20)]
    assert len({tuple(o) for o in a}) > 1 and all(sorted(o) == sorted(p.condition_names) for o in a)


def test_interleaved_alternates_and_balances():
    p = load().with_overrides({"ordering": "interleaved", "trials_per_condition": 10, "practice_trials": 0})
    order, seed = ordering.assign_order(p, 0, 9)
    seq = [s.condition for s in ordering.trial_sequence(p, order, seed)]
    assert Counter(seq) == {c: 10 for c in p.condition_names}
    assert all(a != b for a, b in zip(seq, seq[1:]))  # never twice in a row
    for r in range(10):  # each round holds every condition once
        assert sorted(seq[3 * r:3 * r + 3]) == sorted(p.condition_names)


def test_same_x0_across_conditions_and_practice():
    plant = PlanarQuadrotor()
    p = load().with_overrides({"same_x0_across_conditions": True, "trials_per_condition": 4,
                               "practice_trials": 2})
    part = {"condition_order": ["mda", "hybrid", "manual"], "seed": 77, "role": "novice"}
    trials = plan.participant_plan(plant, p, part)
    assert [t.condition for t in trials[:2]] == ["practice", "practice"] and trials[0].block == -1
    by_cond = {c: [t.x0 for t in trials if t.condition == c] for c in p.condition_names}
    assert by_cond["mda"] == by_cond["hybrid"] == by_cond["manual"]
    assert len(set(by_cond["mda"])) == 4
    other = plan.participant_plan(plant, p, {**part, "seed": 78})
    assert [t.x0 for t in other if t.condition == "mda"] != by_cond["mda"]  # seeded per participant
    off = plan.participant_plan(plant, p.with_overrides({"same_x0_across_conditions": False}), part)
    assert len({t.x0 for t in off}) == len(off)
    assert np.all(np.array([t.x0 for t in trials])[:, 1] > 0)


def test_practice_block_length_leaves_the_scored_trials_x0_alone():
    """Practice trials draw their x0 from their own stream: a study that changes its practice
    block keeps the same scored starting positions (and a practice x0 repeats none of them)."""
    plant = PlanarQuadrotor()
    part = {"condition_order": ["hybrid", "manual", "mda"], "seed": 31, "role": "novice"}
    plans = {n: plan.participant_plan(plant, load().with_overrides({"practice_trials": n}), part) for n in (0, 3, 5)}
    scored = {n: [(t.condition, t.x0) for t in pl if t.condition != "practice"] for n, pl in plans.items()}
    assert scored[0] == scored[3] == scored[5] and len(scored[0]) == 30
    practice = [t for t in plans[5] if t.condition == "practice"]
    assert [t.index for t in practice] == list(range(5)) and [t.block for t in practice] == [-1] * 5
    assert [t.x0 for t in practice[:3]] == [t.x0 for t in plans[3][:3]]
    assert not {t.x0 for t in practice} & {x0 for _, x0 in scored[0]}


def test_the_active_rule_counts_started_or_recent_counterbalanced_participants():
    def p(order, role="novice", created=100.0, withdrawn=None, started=False):
        return {"condition_order": list(order), "role": role, "created_at": created, "withdrawn_at": withdrawn,
                "started": started}

    a, b = ("manual", "mda", "hybrid"), ("mda", "manual", "hybrid")
    people = [p(a), p(a, created=10.0), p(a, created=10.0, started=True), p(b, withdrawn=50.0, started=True),
              p(b, role="pilot", started=True), p(b, role="expert", started=True), p(b, created=150.0), p(b, created=99.0)]
    # now 200, abandon_after 100: the cutoff is 100; created at 10 and never started = abandoned
    assert ordering.active_order_counts(people, 100.0, 200.0) == {a: 2, b: 1}
    assert [ordering.is_active(x, 100.0) for x in people] == [True, False, True, False, False, False, True, False]
    assert ordering.active_order_counts(people, 1000.0, 200.0) == {a: 3, b: 2}  # nobody abandoned yet

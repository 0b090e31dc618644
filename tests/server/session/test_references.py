"""A session's J_ratio denominators (server/session/references.py): each planned trial's is the
expert reference's cost from its x0, as computed one trial at a time; they are computed ten
trials to a stacked call."""

from __future__ import annotations

import numpy as np
import pytest

import server.session.references as references
from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from core.trial import expert_reference, reference_cost
from studies import plan
from studies.protocol import load
from studies.study import LoadedStudy

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def test_each_trials_cost_is_its_own_reference_and_a_chunk_is_one_call(monkeypatch):
    protocol = load().with_overrides({"trials_per_condition": 8, "practice_trials": 0})
    study = LoadedStudy(1, "refs", protocol, PLANT, EXPERT)
    trials = plan.participant_plan(PLANT, protocol, {"condition_order": ["manual", "mda", "hybrid"], "seed": 11,
                                                     "role": "novice"})
    assert len(trials) == 24 and len({tuple(t.x0) for t in trials}) > 8  # premise: the x0s differ
    calls = []
    real = references.reference_costs
    monkeypatch.setattr(references, "reference_costs", lambda *a: calls.append(len(a[2])) or real(*a))
    costs = references.ReferenceCosts(study, trials)
    got = [costs.cost(t) for t in trials]
    want = [reference_cost(PLANT, EXPERT, np.array(t.x0), protocol.trial_steps,
                           expert_reference(PLANT, EXPERT, np.array(t.x0), protocol.trial_steps)) for t in trials]
    assert got == pytest.approx(want, rel=1e-12, abs=0)
    assert calls == [10, 10, 4]  # the plan in chunks of CHUNK, in its order
    assert costs.cost(trials[3]) == pytest.approx(want[3], rel=1e-12)  # a trial again (a new attempt): computed again

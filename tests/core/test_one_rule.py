"""One rule, one home: each scalar path is its batched path of one (issue 25, acceptance 1).

Each test shows two things: the scalar call goes through the batched one (a spy on the batched
method sees it), and its result is the batch-of-one result bit for bit (the same code). That the
rules themselves are right is checked against independent references elsewhere: the plant in
test_plant.py (closed-form ZOH, walls, ceiling, touchdowns), the estimator in test_skill.py (gain
recovery, censoring), the controller in test_arbiter.py and test_recoverability.py, the expert
reference in test_trial.py (the step-by-step rollout and an independently coded one).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

import core.trial
from core.arbiter import HybridSharedController
from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor
from core.skill import RobustSkillEstimator
from core.trial import TrialRun, expert_reference, expert_references, run_trial, trial_metrics

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


class Spy:
    """Wraps a callable and counts the calls that reach it."""

    def __init__(self, f):
        self.f, self.calls = f, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.f(*args, **kwargs)


def edge_states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """States and inputs that cross the walls, the ceiling and the ground, and some that cross nothing."""
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-520, 520, n), rng.uniform(-5, 775, n), rng.normal(0, 300, n),
                         rng.normal(0, 300, n), rng.normal(0, 0.3, n), rng.normal(0, 1, n)])
    return X, rng.uniform(-2, 2, (n, 2))


def test_plant_step_is_step_many_of_one():
    plant = PlanarQuadrotor()
    plant.step_many = spy = Spy(plant.step_many)
    X, U = edge_states(300, 3)
    kinds = set()
    for x, u in zip(X, U):
        got = plant.step(x, u)
        Xn, Un, td = PlanarQuadrotor.step_many(plant, x[None].copy(), u[None].copy())
        assert got.x.tobytes() == Xn[0].tobytes() and got.u.tobytes() == Un[0].tobytes()
        assert got.touchdown == td.get(0)
        kinds.add("ground" if got.touchdown else "wall" if abs(got.x[0]) == 512 else
                  "ceiling" if got.x[1] == 768 else "free")
    assert spy.calls == len(X)
    assert kinds == {"ground", "wall", "ceiling", "free"}


@pytest.mark.parametrize("lag,skip", [(0, True), (3, True), (3, False)])
def test_estimator_update_is_update_many_of_one(lag, skip):
    rng = np.random.default_rng(10 + lag)
    alone = RobustSkillEstimator(PLANT, EXPERT.K, lag=lag, skip_saturated=skip)
    batched = copy.deepcopy(alone)
    alone.update_many = spy = Spy(RobustSkillEstimator.update_many)
    for _ in range(60):
        x = rng.normal(0, 1, 6) * np.array([200, 200, 50, 50, 0.2, 0.5])
        u = np.clip(rng.normal(0, 0.8, 2), -1, 1)  # many saturated samples
        alone.update(x, u)
        K, commit = RobustSkillEstimator.update_many([batched], x[None], u[None])
        commit()
        assert alone.K.tobytes() == batched.K.tobytes() == K[0].tobytes()
    assert spy.calls == 60
    assert not np.allclose(alone.K, EXPERT.K)  # the samples moved the estimate


def test_hybrid_step_is_decide_many_of_one():
    rng = np.random.default_rng(4)
    x0 = PLANT.sample_initial_state(rng)
    alone = HybridSharedController(PLANT, EXPERT)
    alone.reset(x0, steps=300)
    batched = copy.deepcopy(alone)
    alone._decide = spy = Spy(HybridSharedController._decide)
    human = SimulatedNovice(PLANT, EXPERT.K, 0.4, rng)
    human.reset(x0)
    x, thetas = x0, set()
    for _ in range(150):
        u_h = human.act(x)
        d = alone.step(x, u_h)
        b, commit = HybridSharedController.decide_many([batched], x[None], np.asarray(u_h, float)[None])
        commit()
        for f in ("u", "u_a", "u_h"):
            assert getattr(d, f).tobytes() == getattr(b, f)[0].tobytes()
        assert (d.theta, d.mode) == (b.theta[0], b.mode[0])
        thetas.add(d.theta)
        x = PLANT.step(x, d.u).x
    assert spy.calls == 150
    assert len(thetas) > 1  # the guard switched: the compared decisions are not all alike


def test_expert_reference_is_expert_references_of_one(monkeypatch):
    spy = Spy(expert_references)
    monkeypatch.setattr(core.trial, "expert_references", spy)
    rng = np.random.default_rng(8)
    x0s = np.array([PLANT.sample_initial_state(rng) for _ in range(6)])
    x0s[0] = [500.0, 700.0, 80.0, 0.0, 0.0, 0.0]  # into the wall
    for x0 in x0s:
        xs, us = expert_reference(PLANT, EXPERT, x0, 300)
        xs1, us1 = expert_references(PLANT, EXPERT, x0[None], 300)[0]
        assert xs.tobytes() == xs1.tobytes() and us.tobytes() == us1.tobytes()
    assert spy.calls == len(x0s)  # the direct calls above use the unpatched name


def test_trial_metrics_are_the_summary_with_the_session_fields():
    """The one assembly of a finished trial's stored metrics (server/session/protocol.py and
    studies/simulate.py both call it)."""
    rng = np.random.default_rng(2)
    x0 = PLANT.sample_initial_state(rng)
    run = run_trial(PLANT, HybridSharedController(PLANT, EXPERT), SimulatedNovice(PLANT, EXPERT.K, 0.5, rng), x0)
    m = trial_metrics(run, EXPERT, None, stale_ticks=3, expert_model="shipped")
    assert m == {**run.summary(EXPERT).to_record(), "stale_ticks": 3, "expert_model": "shipped"}
    ref = expert_reference(PLANT, EXPERT, x0, run.T)
    assert trial_metrics(run, EXPERT, ref, 0, None)["j_expert"] == m["j_expert"]
    with pytest.raises(ValueError, match="no ticks"):
        trial_metrics(TrialRun(PLANT, HybridSharedController(PLANT, EXPERT), x0), EXPERT, None, 0, None)

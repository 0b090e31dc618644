"""core.batch and the stacked methods under it: the same ticks as stepping each trial alone.

The one-at-a-time methods (PlanarQuadrotor.step, RobustSkillEstimator.update, arbiter.step)
are checked against closed forms and references in their own test files; here every stacked
method must reproduce them row by row, including walls, ceiling, touchdowns, saturated and
lagged estimator samples, dwell and hysteresis, and a failure half-way through a batch.
"""

import copy

import numpy as np
import pytest

from core.arbiter import HybridSharedController, Manual, MaxwellsDemon
from core.batch import step_many
from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor
from core.skill import RobustSkillEstimator
from core.trial import TrialRun

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def test_plant_step_many_matches_step_on_walls_ceiling_and_ground():
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-520, 520, 400), rng.uniform(-5, 775, 400), rng.normal(0, 300, 400),
                         rng.normal(0, 300, 400), rng.normal(0, 0.3, 400), rng.normal(0, 1, 400)])
    U = rng.uniform(-2, 2, (400, 2))
    Xn, Uc, touchdowns = PLANT.step_many(X, U)
    kinds = set()
    for s in range(len(X)):
        ref = PLANT.step(X[s], U[s])
        np.testing.assert_allclose(Xn[s], ref.x, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(Uc[s], ref.u)
        td = touchdowns.get(s)
        assert (td is None) == (ref.touchdown is None)
        if td is not None:
            assert (td.landed, td.crashed) == (ref.touchdown.landed, ref.touchdown.crashed)
            np.testing.assert_allclose([td.speed, td.x, td.tilt, td.forfeit],
                                       [ref.touchdown.speed, ref.touchdown.x, ref.touchdown.tilt,
                                        ref.touchdown.forfeit], rtol=1e-12, atol=1e-9)
        kinds.add("ground" if ref.touchdown else "wall" if abs(ref.x[0]) == 512 else
                  "ceiling" if ref.x[1] == 768 else "free")
    assert kinds == {"ground", "wall", "ceiling", "free"}  # every rule was exercised


@pytest.mark.parametrize("lag,skip", [(0, True), (3, True), (3, False)])
def test_robust_update_many_matches_update(lag, skip):
    rng = np.random.default_rng(lag)
    ests = [RobustSkillEstimator(PLANT, EXPERT.K, lag=lag, skip_saturated=skip) for _ in range(5)]
    alone = copy.deepcopy(ests)
    for step in range(40):
        live = [i for i in range(5) if step >= i]  # staggered starts: histories of every length
        X = rng.normal(0, 1, (len(live), 6)) * np.array([200, 200, 50, 50, 0.2, 0.5])
        U = np.clip(rng.normal(0, 0.8, (len(live), 2)), -1, 1)  # many saturated samples
        K, commit = RobustSkillEstimator.update_many([ests[i] for i in live], X, U)
        for j, i in enumerate(live):
            alone[i].update(X[j], U[j])
            np.testing.assert_allclose(K[j], alone[i].K, rtol=1e-10, atol=1e-12)
        commit()
        for i in live:
            np.testing.assert_allclose(ests[i].K, alone[i].K, rtol=1e-10, atol=1e-12)
            assert len(ests[i]._history) == len(alone[i]._history)


def test_update_many_changes_nothing_before_commit():
    est = RobustSkillEstimator(PLANT, EXPERT.K, lag=0)
    before = est.K.copy()
    K, _ = RobustSkillEstimator.update_many([est], np.array([[100.0, 300, 10, -20, 0.1, 0.0]]),
                                            np.array([[0.5, -0.5]]))
    assert not np.allclose(K[0], before)
    np.testing.assert_array_equal(est.K, before)
    assert len(est._history) == 0


def mixed_arbiters():
    return [HybridSharedController(PLANT, EXPERT), Manual(PLANT), HybridSharedController(PLANT, EXPERT),
            MaxwellsDemon(PLANT, EXPERT), HybridSharedController(PLANT, EXPERT, preset="paper"),
            MaxwellsDemon(PLANT, EXPERT, rule="per-axis"), HybridSharedController(PLANT, EXPERT),
            HybridSharedController(PLANT, EXPERT, min_dwell=0.0, hysteresis=0.0)]


@pytest.mark.slow
def test_step_many_gives_the_ticks_of_separate_steps():
    rng = np.random.default_rng(3)
    arbiters = mixed_arbiters()
    x0s = [PLANT.sample_initial_state(rng) for _ in arbiters]
    batched = [TrialRun(PLANT, a, x0, 150) for a, x0 in zip(arbiters, x0s)]
    single = [TrialRun(PLANT, copy.deepcopy(a), x0, 150) for a, x0 in zip(arbiters, x0s)]
    humans = [SimulatedNovice(PLANT, EXPERT.K, s, np.random.default_rng(i)) for i, s in
              enumerate([0.0, 0.3, 0.1, 0.7, 0.2, 0.5, 0.05, 0.0])]
    modes_seen = set()
    while not all(r.done for r in batched):
        live = [i for i, r in enumerate(batched) if not r.done]
        u_hs = np.array([humans[i].act(batched[i].x) for i in live])
        batch = step_many([batched[i] for i in live], u_hs)
        rows = batch.rows()
        for j, i in enumerate(live):
            ref = single[i].step(u_hs[j])
            rec = batch.record(j)
            assert rec.k == ref.k == rows[j].k
            for field in ("x", "u_h", "u_a", "u", "x_next"):
                np.testing.assert_allclose(getattr(rec, field), getattr(ref, field), rtol=1e-12, atol=1e-9)
                np.testing.assert_allclose(getattr(rows[j], field), getattr(ref, field), rtol=1e-12, atol=1e-9)
            assert rec.theta == ref.theta == rows[j].theta and rec.mode == ref.mode == rows[j].mode
            modes_seen.add((getattr(arbiters[i], "rule", type(arbiters[i]).__name__), rec.mode))
    for b, s in zip(batched, single):
        assert b.k == s.k and (b.touchdown is None) == (s.touchdown is None)
        assert b.thetas == s.thetas
    # Assistance was used, MDA blocked inputs, and the per-axis rule passed one axis.
    assert {("HybridSharedController", 1), ("half-plane", 1), ("per-axis", 1)} <= modes_seen


class _Broken(Manual):
    """An arbiter whose batched decision fails (stands in for any bug in a batch)."""

    @property
    def batch_key(self):
        return ("broken",)

    @staticmethod
    def decide_many(arbiters, X, U_h):
        raise ArithmeticError("broken on purpose")


def test_a_failing_batch_changes_no_run_and_no_arbiter():
    rng = np.random.default_rng(5)
    arbiters = mixed_arbiters()[:4] + [_Broken(PLANT)]
    runs = [TrialRun(PLANT, a, PLANT.sample_initial_state(rng), 100) for a in arbiters]
    for _ in range(30):  # past warm-up, estimators holding history
        step_many(runs[:4], rng.uniform(-1, 1, (4, 2)))
    snapshot = copy.deepcopy(runs)
    with pytest.raises(ArithmeticError):
        step_many(runs, rng.uniform(-1, 1, (5, 2)))
    for r, s in zip(runs, snapshot):
        assert r.k == s.k and len(r.xs) == len(s.xs)
        np.testing.assert_array_equal(r.x, s.x)
        a, b = r.arbiter, s.arbiter
        if isinstance(a, HybridSharedController):
            assert (a.k, a.mode, a._since_switch) == (b.k, b.mode, b._since_switch)
            np.testing.assert_array_equal(a.estimator.K, b.estimator.K)
            if isinstance(a.estimator, RobustSkillEstimator):
                assert len(a.estimator._history) == len(b.estimator._history)


def test_step_many_refuses_a_finished_run():
    run = TrialRun(PLANT, Manual(PLANT), np.array([0.0, 1.0, 0, -50, 0, 0]), 5)
    step_many([run], [[0.0, -1.0]])
    assert run.done
    with pytest.raises(RuntimeError, match="over"):
        step_many([run], [[0.0, 0.0]])

"""The hybrid guard's point of no return: the recoverability veto, the evidence it stores, and
the guarantee docs/arbitration.md states - if the human acts as the guard predicts, a trial
whose start the expert lands from lands, whatever the human's gain."""

import numpy as np
import pytest

from core import over_reaction
from core.arbiter import HybridSharedController, Manual
from core.expert import ExpertModel
from core.humans import SimulatedHuman
from core.novices import NoviceProfile
from core.plant import PlanarQuadrotor
from core.trial import TrialRun, expert_reference, run_trial

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


class KnownHuman:
    """An estimator that knows the human's gain exactly (the guard's model is then exact)."""

    def __init__(self, K):
        self.K, self.ready = np.array(K, float), True

    def reset(self):
        pass

    def update(self, x, u_h):
        pass


def guarded(K_h, **params):
    ctrl = HybridSharedController(PLANT, EXPERT, **params)
    ctrl.estimator = KnownHuman(K_h)
    return ctrl


def evidence_run(ctrl, human, x0):
    """Play a trial step by step through decide_many, keeping each step's BatchDecision."""
    run = TrialRun(PLANT, ctrl, x0)
    human.reset(x0)
    decisions = []
    while not run.done:
        batch, commit = HybridSharedController.decide_many([ctrl], run.x[None], human.act(run.x)[None])
        commit()
        decisions.append(batch)
        run.apply(batch.row(0))
    return run, decisions


GAINS = {f"{name} s{skill}": NoviceProfile(shape=shape).gain(EXPERT.K, skill)
         for name, shape in (("pad+height", over_reaction.PAD_AND_HEIGHT), ("bang-bang", over_reaction.BANG_BANG),
                             ("steer+descent", over_reaction.STEER_AND_DESCENT))
         for skill in (0.0, 0.5)}
GAINS["sign-reversed expert"] = -EXPERT.K
GAINS["5x the expert"] = 5 * EXPERT.K


@pytest.mark.slow
def test_a_human_who_acts_as_predicted_always_lands():
    """The guarantee: the guard's human model exact (the human's own gain, no delay, no tremor),
    from starts the expert lands from, every trial lands and every step's chosen mode passed
    the test (or kept the plan verified the step before), although these humans alone crash."""
    crashed_alone = landed = trials = 0
    for name, K_h in GAINS.items():
        for seed in range(9600, 9606):
            x0 = PLANT.sample_initial_state(np.random.default_rng(seed))
            assert PLANT.classify_touchdown(expert_reference(PLANT, EXPERT, x0)[0][-1]).landed  # the premise
            alone = run_trial(PLANT, Manual(PLANT), SimulatedHuman(PLANT, K_h, np.random.default_rng(0), 0.0, 0.0), x0)
            crashed_alone += bool(alone.touchdown and alone.touchdown.crashed)
            run, decisions = evidence_run(guarded(K_h), SimulatedHuman(PLANT, K_h, np.random.default_rng(0), 0.0, 0.0),
                                          x0)
            assert run.touchdown is not None and run.touchdown.landed, (name, seed, run.touchdown, run.k)
            assert all(d.recoverable[0] == 1.0 for d in decisions), (name, seed)
            landed += 1
            trials += 1
    print(f"\n[guarantee] {landed}/{trials} landed with the guard; {crashed_alone}/{trials} crash alone")
    assert crashed_alone >= trials // 2  # the premise: the guard had something to prevent


def test_the_recoverability_veto_overrides_warmup_and_dwell():
    """A human who pushes full thrust down from low: theta = 1 cannot be let past the point of no
    return, so the guard leaves it inside the warm-up; the evidence says why (loss_1 = inf)."""
    K_down = np.zeros((2, 6))
    K_down[1, 1] = -1.0  # u_y = -y px: the stick held down from y >= 1 px
    x0 = np.array([0.0, 120.0, 0.0, 0.0, 0.0, 0.0])
    human = SimulatedHuman(PLANT, K_down, np.random.default_rng(1), 0.0, 0.0)
    ctrl = guarded(K_down, warmup=1.0)
    run, decisions = evidence_run(ctrl, human, x0)
    warm = ctrl._warmup_steps
    vetoed = [k for k, d in enumerate(decisions) if d.theta[0] < 1.0]
    assert vetoed and vetoed[0] < warm  # inside the warm-up
    first = decisions[vetoed[0]]
    assert first.losses[0, 0] == np.inf and np.isfinite(first.losses[0, 2]) and first.recoverable[0] == 1.0
    assert run.touchdown is not None and run.touchdown.landed
    # The same human with the test off: theta = 1 through the warm-up, into a crash.
    plain, _ = evidence_run(HybridSharedController(PLANT, EXPERT, recovery_steps=0, loss="task", warmup=1.0), human, x0)
    assert plain.touchdown is not None and plain.touchdown.crashed


def test_evidence_columns_follow_theta_not_the_modes_order():
    rng = np.random.default_rng(3)
    X = np.array([PLANT.sample_initial_state(rng) for _ in range(4)])
    U = rng.uniform(-1, 1, (4, 2))
    for modes in ((1.0, 0.5, 0.0), (0.0, 1.0, 0.5), (0.5, 0.0, 1.0)):
        group = [HybridSharedController(PLANT, EXPERT, modes=modes) for _ in range(4)]
        for a, x in zip(group, X):
            a.reset(x)
        batch, commit = HybridSharedController.decide_many(group, X, U)
        commit()  # the estimates the decision used
        direct = group[0].losses.evaluate(X, np.array([a.K_n for a in group]), np.array([x @ EXPERT.Q @ x for x in X]),
                                          np.full((4, 3), group[0]._recovery_after))[0]
        for col, theta in enumerate((1.0, 0.5, 0.0)):
            q = group[0].thetas.tolist().index(theta)
            np.testing.assert_allclose(batch.losses[:, col], direct[:, q], rtol=1e-14)
    # A mode that is not theta = 1, 0.5 or 0 has no column: its theta's column is empty.
    group = [HybridSharedController(PLANT, EXPERT, modes=(1.0, 0.25, 0.0))]
    group[0].reset(X[0])
    batch, _ = HybridSharedController.decide_many(group, X[:1], U[:1])
    assert np.isnan(batch.losses[0, 1]) and np.isfinite(batch.losses[0, [0, 2]]).all()
    # Not evaluated (the previous guard outside warm-up): empty losses, no recoverability.
    group = [HybridSharedController(PLANT, EXPERT, loss="task")]
    group[0].reset(X[0])
    batch, _ = HybridSharedController.decide_many(group, X[:1], U[:1])
    assert np.isnan(batch.losses).all() and batch.recoverable is None


def test_when_no_mode_passes_the_losses_decide_alone():
    """A state the expert cannot land from (falling fast, tilted, low): no mode is recoverable,
    none is excluded, the guard follows the losses, and the evidence shows them (not inf)."""
    x = np.array([0.0, 40.0, 0.0, -250.0, 0.8, 0.0])
    ctrl = HybridSharedController(PLANT, EXPERT)
    ctrl.reset(x)
    batch, _ = HybridSharedController.decide_many([ctrl], x[None], np.zeros((1, 2)))
    assert batch.recoverable[0] == 0.0
    assert np.isfinite(batch.losses).all()

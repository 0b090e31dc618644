"""core.arbiter: Manual, MaxwellsDemon (both rules), HybridSharedController mechanics."""

import numpy as np
import pytest

from core.arbiter import HybridParams, HybridSharedController, Manual, MaxwellsDemon
from core.expert import ExpertModel
from core.plant import PlanarQuadrotor

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def u_auto(x):
    return np.clip(EXPERT.K @ x, -1, 1)


def random_states(seed, count=200):
    rng = np.random.default_rng(seed)
    return [PLANT.sample_initial_state(rng) * rng.uniform(0, 1)
            + rng.standard_normal(6) * [50, 50, 50, 50, 0.3, 1.0] for _ in range(count)]


def test_manual_passes_clipped_human_input():
    d = Manual(PLANT).step(np.zeros(6), np.array([2.0, -0.3]))
    np.testing.assert_array_equal(d.u, [1.0, -0.3])
    assert d.theta == 1.0


def test_mda_half_plane_rule():
    mda = MaxwellsDemon(PLANT, EXPERT)
    rng = np.random.default_rng(5)
    agree = oppose = 0
    for x in random_states(1):
        ua = u_auto(x)
        if np.linalg.norm(ua) < 1e-3:
            continue
        u_h = rng.uniform(-1, 1, 2)
        d = mda.step(x, u_h)
        np.testing.assert_allclose(d.u_a, ua, rtol=1e-12)
        if u_h @ ua >= 0:
            agree += 1
            np.testing.assert_array_equal(d.u, u_h)
            assert d.theta == 1.0
        else:
            oppose += 1
            np.testing.assert_array_equal(d.u, np.zeros(2))
            assert d.theta == 0.0
        # explicit agreeing and opposing inputs
        np.testing.assert_array_equal(mda.step(x, 0.5 * ua).u, 0.5 * ua)
        np.testing.assert_array_equal(mda.step(x, -0.5 * ua).u, np.zeros(2))
    assert agree > 20 and oppose > 20


def test_mda_per_axis_rule():
    mda = MaxwellsDemon(PLANT, EXPERT, rule="per-axis")
    rng = np.random.default_rng(6)
    counts = np.zeros(3)
    for x in random_states(2):
        ua = u_auto(x)
        u_h = rng.uniform(-1, 1, 2)
        d = mda.step(x, u_h)
        expected = np.array([u_h[i] if np.sign(u_h[i]) == np.sign(ua[i]) else 0.0 for i in range(2)])
        np.testing.assert_array_equal(d.u, expected)
        passed = sum(np.sign(u_h[i]) == np.sign(ua[i]) for i in range(2))
        assert d.theta == passed / 2
        counts[passed] += 1
        # one axis agreeing, the other opposing
        mixed = np.array([ua[0], -ua[1]]) * 0.5
        if np.all(np.abs(ua) > 1e-6):
            np.testing.assert_array_equal(mda.step(x, mixed).u, [mixed[0], 0.0])
    assert np.all(counts > 10)


def test_mda_unknown_rule():
    with pytest.raises(ValueError, match="rule"):
        MaxwellsDemon(PLANT, EXPERT, rule="quarter-plane")


def test_unknown_parameters_are_named():
    with pytest.raises(ValueError) as exc:
        HybridSharedController(PLANT, EXPERT, alpah=3.0, horizn=100)
    assert "alpah" in str(exc.value) and "horizn" in str(exc.value)
    with pytest.raises(ValueError, match="sigmaa"):
        HybridParams.from_dict({"sigmaa": 0.9})
    with pytest.raises(ValueError, match="preset"):
        HybridSharedController(PLANT, EXPERT, preset="fancy")
    with pytest.raises(ValueError):
        HybridSharedController(PLANT, EXPERT, modes=(1.0, 1.5))
    p = HybridParams.preset("paper")
    assert (p.estimator, p.sigma, p.alpha, p.min_dwell, p.hysteresis, p.horizon, p.warmup, p.modes) == \
        ("dmd", 0.9, 10.0, 0.0, 0.0, 200, 1.7, (1.0, 0.5, 0.0))


@pytest.mark.parametrize("preset,extra,warmup", [("default", {"recovery_steps": 0}, None),
                                                  ("default", {"recovery_steps": 0, "warmup": 1.7}, 1.7),
                                                  ("default", {"loss": "task"}, None), ("paper", {}, 1.7)])
def test_warmup_and_shared_input(preset, extra, warmup):
    """Warm-up keeps theta = 1 for round(warmup / dt) steps (the guard's losses; the
    recoverability test, off here, may override it: test_the_recoverability_veto_overrides_*);
    u = clip(theta u_h + (1 - theta) u_a) always."""
    ctrl = HybridSharedController(PLANT, EXPERT, preset=preset, **extra)
    warmup = ctrl.params.warmup if warmup is None else warmup
    assert ctrl.params.warmup == warmup
    warm = int(round(warmup / PLANT.dt))
    if warmup == 1.7:
        assert warm == 52
    rng = np.random.default_rng(77)
    # a small start keeps the bad human's stick mostly unsaturated, so the robust estimator sees it
    x = np.array([30.0, 60, 0, 0, 0, 0])
    K_bad = -EXPERT.K  # a destabilising "human": the guard must take over after warm-up
    thetas = []
    ctrl.reset(x)
    for k in range(120):
        u_h = np.clip(K_bad @ x + 0.1 * rng.standard_normal(2), -1, 1)
        d = ctrl.step(x, u_h)
        ua = u_auto(x)
        np.testing.assert_allclose(d.u_a, ua, rtol=1e-12)
        np.testing.assert_allclose(d.u, np.clip(d.theta * u_h + (1 - d.theta) * ua, -1, 1), rtol=1e-12)
        assert np.all(np.abs(d.u) <= 1)
        if k < warm:
            assert d.theta == 1.0 and d.losses is None
        thetas.append(d.theta)
        x = PLANT.step(x, d.u).x
        x[1] = max(x[1], 1.0)
    assert thetas[warm - 1] == 1.0
    assert min(thetas[warm:]) < 1.0  # it assists the destabilising human once warm-up is over


def test_losses_are_reported_in_mode_order():
    ctrl = HybridSharedController(PLANT, EXPERT, modes=(0.0, 1.0, 0.5))
    x = np.array([200.0, 500, 10, -20, 0.05, 0.0])
    for _ in range(60):
        d = ctrl.step(x, EXPERT.K @ x)
    assert d.losses is not None and d.losses.shape == (3,)
    assert ctrl.thetas.tolist() == [1.0, 0.5, 0.0]  # losses are ordered by decreasing authority


class _FixedEstimator:
    """Stand-in estimator whose estimate is exactly the given gain."""

    def __init__(self, K):
        self.K, self.ready = np.array(K, float), True

    def reset(self):
        pass

    def update(self, x, u_h):
        pass


def _tie_thetas(modes, seeds):
    out = []
    for seed in seeds:
        ctrl = HybridSharedController(PLANT, EXPERT, modes=modes, alpha=0.0, hysteresis=0.0,
                                      min_dwell=0.0, warmup=0.0)
        ctrl.estimator = _FixedEstimator(EXPERT.K)  # K_n = K_e and alpha = 0: every mode has the same loss
        x = PLANT.sample_initial_state(np.random.default_rng(seed))
        d = ctrl.step(x, EXPERT.K @ x)
        np.testing.assert_allclose(d.losses, d.losses[0], rtol=1e-12)
        out.append(d.theta)
    return out


def test_ties_break_toward_human_among_varying_modes():
    assert _tie_thetas((0.5, 1.0, 0.25), range(10)) == [1.0] * 10


def test_ties_break_toward_human_with_cached_theta0_mode():
    assert _tie_thetas((1.0, 0.5, 0.0), range(10)) == [1.0] * 10


@pytest.mark.parametrize("estimator", ["censored", "robust"])
def test_hybrid_reset_restarts_warmup(estimator):
    ctrl = HybridSharedController(PLANT, EXPERT, estimator=estimator)
    x = np.array([100.0, 600, 0, 0, 0, 0])
    for _ in range(80):
        ctrl.step(x, -EXPERT.K @ x)
    assert np.linalg.norm(ctrl.K_n - EXPERT.K) > 1e-3 * np.linalg.norm(EXPERT.K)  # the premise: it had moved
    ctrl.reset(x)
    assert ctrl.k == 0 and ctrl.mode == 0
    np.testing.assert_allclose(ctrl.K_n, EXPERT.K, rtol=1e-12, atol=1e-15)  # estimator back at its prior
    d = ctrl.step(x, np.zeros(2))
    # The estimate is the prior again: theta = 1 predicts the expert's own flight, which lands.
    assert d.theta == 1.0 and d.recoverable == 1.0
    plain = HybridSharedController(PLANT, EXPERT, estimator=estimator, recovery_steps=0)
    for _ in range(80):
        plain.step(x, -EXPERT.K @ x)
    plain.reset(x)
    assert plain.step(x, -EXPERT.K @ x).losses is None  # the guard's losses wait for the warm-up


def _replay_guard(decisions, margin_take, margin_return, dwell_steps, floor):
    """The documented guard rule, written out independently: after warm-up, outside the dwell,
    switch to the least-loss mode (ties to more authority) if it beats the current mode's loss
    by ``margin_take`` (toward less human authority) or ``margin_return`` (toward more) of it,
    and by ``floor`` (switch_floor times the trial's initial step cost)."""
    mode, since, modes, counts = 0, 0, [], {"take": 0, "return": 0, "held by the return margin": 0}
    for d in decisions:
        if d.losses is not None and since >= dwell_steps:
            best = int(np.flatnonzero(d.losses <= d.losses.min() * (1 + 1e-12))[0])
            if best != mode:
                margin = margin_return if best < mode else margin_take
                gain = d.losses[mode] - d.losses[best]
                if gain > max(margin * d.losses[mode], floor):
                    counts["take" if best > mode else "return"] += 1
                    mode, since = best, 0
                elif best < mode and gain > max(margin_take * d.losses[mode], floor):
                    counts["held by the return margin"] += 1
        modes.append(mode)
        since += 1
    return modes, counts


@pytest.mark.parametrize("take,give_back,floor", [(0.05, 0.15, 0.01), (0.05, 0.15, 0.0), (0.0, 0.1, 0.0),
                                                   (0.1, None, 0.01)])
def test_guard_takes_authority_at_hysteresis_and_gives_it_back_at_return_hysteresis(take, give_back, floor):
    from core.humans import SimulatedNovice
    from core.novices import FAST_DESCENT_FACTORS, NoviceProfile
    from core.trial import TrialRun

    profile = NoviceProfile(kind="fast-descent", shape=FAST_DESCENT_FACTORS, vertical_damping=0.3, delay=0.13,
                            tremor_std=0.05)
    margin_return = take if give_back is None else give_back
    totals = {"take": 0, "return": 0, "held by the return margin": 0}
    for seed in range(8):
        rng = np.random.default_rng(300 + seed)
        x0 = PLANT.sample_initial_state(rng)
        # the margins alone: no recoverability test (its vetoes: test_the_recoverability_veto_*);
        # the robust estimator's estimates of these novices cross the margins both ways often
        ctrl = HybridSharedController(PLANT, EXPERT, hysteresis=take, return_hysteresis=give_back, recovery_steps=0,
                                      switch_floor=floor, estimator="robust")
        human = SimulatedNovice(PLANT, EXPERT.K, (0.5, 0.9)[seed % 2], rng, profile=profile)
        run = TrialRun(PLANT, _Recorder(ctrl), x0)
        human.reset(x0)
        while not run.done:
            run.step(human.act(run.x))
        decisions = run.arbiter.decisions
        floor = ctrl.params.switch_floor * float(x0 @ EXPERT.Q @ x0)
        modes, counts = _replay_guard(decisions, take, margin_return, ctrl._dwell_steps, floor)
        assert [d.mode for d in decisions] == modes
        for key in totals:
            totals[key] += counts[key]
    assert totals["take"] > 0 and totals["return"] > 0, totals
    if margin_return > take:  # the return margin kept authority away at least once
        assert totals["held by the return margin"] > 0, totals


class _Recorder:
    """An arbiter that records the decisions of the one it wraps."""

    def __init__(self, arbiter):
        self.arbiter, self.decisions = arbiter, []

    def reset(self, x0, steps=None):
        self.arbiter.reset(x0, steps)

    def step(self, x, u_h):
        d = self.arbiter.step(x, u_h)
        self.decisions.append(d)
        return d


def test_hysteresis_margins_are_checked():
    for bad in (-0.1, 1.0, 2.0):
        with pytest.raises(ValueError, match="return_hysteresis must be a relative margin"):
            HybridParams(return_hysteresis=bad).validate()
        with pytest.raises(ValueError, match="hysteresis must be a relative margin"):
            HybridParams(hysteresis=bad).validate()
    assert HybridParams.preset("paper").return_hysteresis is None  # eq. (19): no margin either way

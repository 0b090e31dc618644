"""core.trial: TrialRun stepping and summary against independently coded rollouts and costs."""

import numpy as np
import pytest

from core.arbiter import HybridSharedController, Manual, MaxwellsDemon
from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor
from core.trial import TrialRun, run_trial

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def independent_rollout(x0, T, policy):
    """x_{k+1} = A x + B clip(u) with walls/ceiling ignored (never reached here); stops at y <= 0."""
    x = np.array(x0, float)
    xs, us = [x], []
    for _ in range(T):
        u = np.clip(policy(x), -1, 1)
        x = PLANT.A @ x + PLANT.B @ u
        assert -512 < x[0] < 512 and x[1] < 768
        ended = x[1] <= 0
        if ended:
            x = x.copy()
            x[1] = 0.0
        xs.append(x)
        us.append(u)
        if ended:
            break
    return np.array(xs), np.array(us)


def forfeit_of(x_contact):
    p = PLANT.params
    speed, tilt = max(-x_contact[3], 0.0), abs(x_contact[4])
    if tilt > p.max_landing_tilt:
        return 1.0
    return float(np.clip((speed - 50.0) / 100.0, 0.0, 1.0))  # 0 at 50 px/s, 1/2 at 100, 1 at 150


def independent_cost(xs, us, T, Q, R):
    k = len(xs) - 1
    J = sum(x @ Q @ x for x in xs) + sum(u @ R @ u for u in us)
    if k < T:
        f = forfeit_of(xs[-1])
        J += (T - k) * ((1 - f) * xs[-1] @ Q @ xs[-1] + f * xs[0] @ Q @ xs[0])
    return J


@pytest.mark.parametrize("seed", [9100, 9101, 9102])
def test_summary_matches_independent_expert_rollout(seed):
    rng = np.random.default_rng(seed)
    x0 = PLANT.sample_initial_state(rng)
    T = 300
    human = SimulatedNovice(PLANT, EXPERT.K, 0.3, rng)
    run = run_trial(PLANT, Manual(PLANT), human, x0, T)
    s = run.summary(EXPERT)
    xs_e, us_e = independent_rollout(x0, T, lambda x: EXPERT.K @ x)
    j_expert = independent_cost(xs_e, us_e, T, EXPERT.Q, EXPERT.R)
    assert s.j_expert == pytest.approx(j_expert, rel=1e-9)
    xs, us = np.array(run.xs), np.array(run.us)
    assert s.j_e == pytest.approx(independent_cost(xs, us, T, EXPERT.Q, EXPERT.R), rel=1e-9)
    assert s.j_ratio == pytest.approx(s.j_e / s.j_expert, rel=1e-12)
    assert s.steps == run.k == len(run.us) == len(run.xs) - 1
    assert s.theta_avg == 1.0 and s.mode_switches == 0
    if s.touched_down:
        assert s.steps <= T and run.xs[-1][1] == 0.0
        assert s.touchdown_speed == pytest.approx(max(-run.xs[-1][3], 0.0))
        assert s.landing_error == pytest.approx(abs(run.xs[-1][0]))
        assert s.time_to_land == pytest.approx(s.steps * PLANT.dt)
        assert s.landed == run.touchdown.landed and s.crashed == run.touchdown.crashed
    else:
        assert s.steps == T and s.touchdown_speed is None and s.time_to_land is None
    # the manual trajectory replays through an independent loop with the recorded inputs
    x = x0.copy()
    for k, u in enumerate(us):
        x = PLANT.A @ x + PLANT.B @ u
        if k == len(us) - 1 and s.touched_down:
            x[1] = 0.0
        np.testing.assert_allclose(run.xs[k + 1], x, rtol=1e-10, atol=1e-9)


def test_trial_runs_T_steps_when_hovering():
    x0 = np.array([0.0, 400, 0, 0, 0, 0])
    run = TrialRun(PLANT, Manual(PLANT), x0, T=50)
    while not run.done:
        run.step(np.zeros(2))  # zero thrust deviation holds the hover
    assert run.k == 50 and run.touchdown is None
    with pytest.raises(RuntimeError):
        run.step(np.zeros(2))
    s = run.summary(EXPERT)
    assert s.steps == 50 and not s.touched_down
    # hovering at x0 pays x0's cost every step (plus nothing for inputs)
    assert s.j_e == pytest.approx(51 * x0 @ EXPERT.Q @ x0, rel=1e-12)


def test_trial_ends_at_touchdown_and_records_theta():
    x0 = np.array([10.0, 30, 0, 0, 0, 0])
    arb = MaxwellsDemon(PLANT, EXPERT)
    run = TrialRun(PLANT, arb, x0, T=300)
    recs = []
    while not run.done:
        recs.append(run.step(np.array([0.0, -1.0])))  # dive
    assert run.touchdown is not None and run.k < 300
    assert [r.k for r in recs] == list(range(run.k))
    for r in recs:
        d_u = r.u_h if r.u_h @ r.u_a >= 0 else np.zeros(2)
        np.testing.assert_array_equal(r.u, d_u)
        assert r.theta == (1.0 if r.u_h @ r.u_a >= 0 else 0.0)
    assert run.summary(EXPERT).theta_avg == pytest.approx(np.mean([r.theta for r in recs]))


def test_trial_validation_and_hybrid_reset():
    with pytest.raises(ValueError):
        TrialRun(PLANT, Manual(PLANT), np.zeros(5))
    with pytest.raises(ValueError):
        TrialRun(PLANT, Manual(PLANT), np.zeros(6), T=0)
    run = TrialRun(PLANT, Manual(PLANT), np.array([0.0, 100, 0, 0, 0, 0]))
    with pytest.raises(ValueError):
        run.summary(EXPERT)
    hyb = HybridSharedController(PLANT, EXPERT)
    for _ in range(100):
        hyb.step(np.array([50.0, 300, 0, 0, 0, 0]), np.zeros(2))
    TrialRun(PLANT, hyb, np.array([50.0, 300, 0, 0, 0, 0]))
    assert hyb.k == 0  # TrialRun resets the arbiter


def test_step_many_gives_the_records_of_separate_steps():
    """Batched ticks (the server steps a group of sessions at once) change nothing."""
    import copy

    from core.arbiter import HybridSharedController, Manual, MaxwellsDemon
    from core.humans import SimulatedNovice
    from core.batch import step_many

    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    rng = np.random.default_rng(3)
    arbiters = [HybridSharedController(plant, expert), Manual(plant), HybridSharedController(plant, expert),
                MaxwellsDemon(plant, expert), HybridSharedController(plant, expert, preset="paper"),
                HybridSharedController(plant, expert)]
    x0s = [plant.sample_initial_state(rng) for _ in arbiters]
    batched = [TrialRun(plant, a, x0, 120) for a, x0 in zip(arbiters, x0s)]
    single = [TrialRun(plant, copy.deepcopy(a), x0, 120) for a, x0 in zip(arbiters, x0s)]
    humans = [SimulatedNovice(plant, expert.K, s, np.random.default_rng(i)) for i, s in
              enumerate([0.0, 0.3, 0.5, 0.7, 0.2, 0.9])]
    switched = 0
    while not all(r.done for r in batched):
        live = [i for i, r in enumerate(batched) if not r.done]
        u_hs = [humans[i].act(batched[i].x) for i in live]
        batch = step_many([batched[i] for i in live], u_hs)
        recs = [batch.record(j) for j in range(len(batch))]
        for i, u, rec in zip(live, u_hs, recs):
            ref = single[i].step(u)
            np.testing.assert_allclose(rec.x_next, ref.x_next, rtol=0, atol=1e-9)
            assert rec.theta == ref.theta and rec.mode == ref.mode
            switched += rec.theta != 1.0
    assert switched > 0  # the hybrid controllers did use the losses


def test_expert_reference_equals_the_step_by_step_rollout():
    """The closed-loop jumps of expert_reference change nothing: saturation, walls, any T."""
    from core.trial import expert_reference

    rng = np.random.default_rng(11)
    shapes = set()
    for i in range(120):
        x0 = PLANT.sample_initial_state(rng)
        if i % 3 == 0:  # fast sideways starts that reach the walls
            x0[0], x0[2] = rng.uniform(-512, 512), rng.normal(0, 400)
        T = int(rng.integers(1, 400))
        x, xs, us = x0, [x0], []
        for _ in range(T):
            res = PLANT.step(x, EXPERT.K @ x)
            x = res.x
            xs.append(x)
            us.append(res.u)
            if res.touchdown is not None:
                break
        got_xs, got_us = expert_reference(PLANT, EXPERT, x0, T)
        assert got_xs.shape == (len(xs), 6) and got_us.shape == (len(us), 2)
        np.testing.assert_allclose(got_xs, xs, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(got_us, us, rtol=1e-9, atol=1e-9)
        shapes.add("landed" if len(us) < T else "ran out")
        shapes.add("wall" if np.any(np.abs(np.array(xs)[:, 0]) == 512) else "no wall")
    assert shapes == {"landed", "ran out", "wall", "no wall"}


def test_expert_references_equal_one_by_one():
    from core.trial import expert_reference, expert_references
    rng = np.random.default_rng(31)
    x0s = np.array([PLANT.sample_initial_state(rng) for _ in range(25)])
    x0s[3] = [500.0, 700.0, 80.0, 0.0, 0.0, 0.0]  # pushed into the wall
    for T in (300, 40):
        many = expert_references(PLANT, EXPERT, x0s, T)
        for x0, (xs, us) in zip(x0s, many):
            xs1, us1 = expert_reference(PLANT, EXPERT, x0, T)
            assert xs.shape == xs1.shape and us.shape == us1.shape
            np.testing.assert_allclose(xs, xs1, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(us, us1, rtol=1e-9, atol=1e-12)

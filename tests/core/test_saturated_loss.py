"""core.saturated_loss: the saturated prediction and the recoverability test against the plant itself.

The reference rolls each mode out with ``PlanarQuadrotor.step`` (its clipping, walls, ceiling
and touchdown rule) and the inputs written out, then the expert alone from the state after
the mode's commitment with the same ``step``: nothing of the kernel is reused.
"""

import numpy as np
import pytest

from core import over_reaction
from core.expert import ExpertModel
from core.novices import FAST_DESCENT_FACTORS, NoviceProfile
from core.loss import TaskModeLosses
from core.plant import PlanarQuadrotor, PlantParams
from core.saturated_loss import SaturatedModeLosses

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)
Q, R, K_E = EXPERT.Q, EXPERT.R, EXPERT.K
THETAS = (1.0, 0.5, 0.0)
PROFILES = [NoviceProfile(shape=f) for f in (over_reaction.PAD_AND_HEIGHT, over_reaction.BANG_BANG,
                                             over_reaction.STEER_AND_DESCENT, over_reaction.EAGER_TOWARD_PAD)]
PROFILES += [NoviceProfile(), NoviceProfile(shape=FAST_DESCENT_FACTORS, vertical_damping=0.3)]


def reference(x, x0, K_n, theta, alpha, N, look, budget, kinds):
    """Loss and recoverability of one mode, step by step through the plant (see the module)."""
    c_start = x0 @ Q @ x0
    xi, total, x_look = np.array(x, float), 0.0, None
    for i in range(N + 1):
        if i == look:
            x_look = xi.copy()
        u_a = PLANT.clip_input(K_E @ xi)
        u_n = K_n @ xi
        u = PLANT.clip_input(theta * PLANT.clip_input(u_n) + (1 - theta) * u_a)
        if theta > 0 and np.any(np.abs(u_n) > 1):
            kinds.add("human saturates")
        if np.any(np.abs(K_E @ xi) > 1):
            kinds.add("expert saturates")
        total += xi @ Q @ xi + u @ R @ u + alpha * (1 - theta) ** 2 * (u_a @ R @ u_a)
        step = PLANT.step(xi, u)
        free = PLANT.A @ xi + PLANT.B @ u
        if abs(step.x[0]) == 512 and abs(free[0]) > 512:
            kinds.add("wall")
        if step.x[1] == 768 and free[1] > 768:
            kinds.add("ceiling")
        xi = step.x
        if step.touchdown is not None and i + 1 <= N:  # the trial's rule for the rest of the horizon
            c, td = i + 1, step.touchdown
            c_td = xi @ Q @ xi
            total += c_td + (N - c) * ((1 - td.forfeit) * c_td + td.forfeit * c_start)
            kinds.add("crash" if td.crashed else "soft touchdown")
            if c <= look:
                kinds.add("touchdown in the commitment")
                return total, td.landed
            break
    else:
        kinds.add("no touchdown")
    w = x_look
    for _ in range(budget):  # the expert alone after the commitment
        step = PLANT.step(w, K_E @ w)
        w = step.x
        if step.touchdown is not None:
            kinds.add("expert lands" if step.touchdown.landed else "expert fails")
            return total, step.touchdown.landed
    kinds.add("expert out of time")
    return total, False


def random_case(rng):
    x = PLANT.sample_initial_state(rng) * rng.uniform(0.05, 1.0) + rng.standard_normal(6) * [80, 0, 120, 80, 0.4, 1.5]
    x[1] = rng.choice([rng.uniform(0.5, 60), rng.uniform(60, 700), rng.uniform(700, 767)])
    if rng.uniform() < 0.15:  # heading for a wall
        x[0], x[2] = np.sign(x[0]) * rng.uniform(420, 511), np.sign(x[0]) * rng.uniform(100, 400)
    profile = PROFILES[rng.integers(len(PROFILES))]
    K_n = profile.gain(K_E, rng.uniform(0, 1)) * np.exp(rng.normal(0, 0.15, K_E.shape))
    return x, PLANT.sample_initial_state(rng), K_n


@pytest.mark.slow
def test_the_prediction_is_the_plant_step_by_step():
    """100 states and human-like gains: the losses to 1e-9 relative, the recoverability exactly,
    with every kind of prediction exercised (saturation, walls, ceiling, touchdowns; with seed 21
    the last kind is first met at the 71st state)."""
    rng = np.random.default_rng(21)
    alpha, N, H = 2.0, 200, 240
    sl = SaturatedModeLosses(PLANT, Q, R, K_E, THETAS, alpha, N, H)
    kinds, worst, recs = set(), 0.0, []
    for _ in range(100):
        x, x0, K_n = random_case(rng)
        looks = rng.integers(0, 40, 3)
        left = int(rng.choice([10_000, rng.integers(5, 300)]))
        got, rec = sl.evaluate(x[None], K_n[None], np.array([x0 @ Q @ x0]), looks[None], np.array([left]))
        for q, theta in enumerate(THETAS):
            budget = int(np.clip(left - looks[q], 0, H))
            ref, ref_rec = reference(x, x0, K_n, theta, alpha, N, looks[q], budget, kinds)
            worst = max(worst, abs(got[0, q] - ref) / ref)
            assert got[0, q] == pytest.approx(ref, rel=1e-9), (x, theta, looks[q])
            assert bool(rec[0, q]) == ref_rec, (x, theta, looks[q], left)
            recs.append(ref_rec)
    print(f"\n[saturated loss] max rel err vs the plant's own step {worst:.2e}; kinds {sorted(kinds)}; "
          f"recoverable {np.mean(recs):.2f}")
    assert kinds >= {"human saturates", "expert saturates", "wall", "ceiling", "crash", "soft touchdown",
                     "no touchdown", "touchdown in the commitment", "expert lands", "expert fails",
                     "expert out of time"}, kinds
    assert 0.2 < np.mean(recs) < 0.95  # both verdicts are common


def test_without_saturation_or_walls_it_is_the_linear_task_loss():
    """Where no predicted input saturates and no wall or ceiling is touched, the prediction is
    the linear closed loop: the task-aware loss of core.loss, to 1e-9."""
    rng = np.random.default_rng(5)
    sl = SaturatedModeLosses(PLANT, Q, R, K_E, THETAS, 2.0, 200, 0)
    tl = TaskModeLosses(PLANT, Q, R, K_E, THETAS, 2.0, 200)
    checked = 0
    while checked < 40:
        x = np.array([rng.uniform(-60, 60), rng.uniform(20, 300), rng.normal(0, 10), rng.normal(-20, 10),
                      rng.normal(0, 0.02), rng.normal(0, 0.05)])
        K_n = PROFILES[4].gain(K_E, rng.uniform(0.3, 1.0))
        kinds = set()
        for theta in THETAS:
            reference(x, x, K_n, theta, 2.0, 200, 0, 0, kinds)
        if kinds & {"human saturates", "expert saturates", "wall", "ceiling"}:
            continue
        c = x @ Q @ x
        np.testing.assert_allclose(sl(x, K_n, c), tl(x, K_n, c), rtol=1e-9)
        checked += 1


def test_many_sessions_at_once_equal_one_at_a_time():
    rng = np.random.default_rng(8)
    sl = SaturatedModeLosses(PLANT, Q, R, K_E, THETAS, 2.0, 200)
    cases = [random_case(rng) for _ in range(37)]  # more lanes than one compiled block
    xs = np.array([c[0] for c in cases])
    K_ns = np.array([c[2] for c in cases])
    c0 = np.array([c[1] @ Q @ c[1] for c in cases])
    looks = rng.integers(0, 30, (37, 3))
    left = rng.integers(20, 400, 37)
    L, rec = sl.evaluate(xs, K_ns, c0, looks, left)
    for s in range(37):
        L1, r1 = sl.evaluate(xs[s:s + 1], K_ns[s:s + 1], c0[s:s + 1], looks[s:s + 1], left[s:s + 1])
        np.testing.assert_allclose(L[s], L1[0], rtol=1e-14)
        np.testing.assert_array_equal(rec[s], r1[0])
    assert np.all(np.isfinite(L)) and np.all(L >= 0)


def test_the_expert_mode_does_not_depend_on_the_novice_and_stays_finite():
    sl = SaturatedModeLosses(PLANT, Q, R, K_E, THETAS, 2.0, 200)
    x = np.array([300.0, 600, 0, 0, 0, 0])
    for K_n in (K_E, 50 * K_E, -50 * K_E, np.zeros((2, 6))):
        L, rec = sl.evaluate(x[None], K_n[None], np.array([x @ Q @ x]))
        assert np.all(np.isfinite(L)) and L[0, 2] > 0
        assert L[0, 2] == pytest.approx(sl(x, K_E, x @ Q @ x)[2], rel=1e-14)
        assert rec[0, 2]  # the expert lands from the start


def test_bad_inputs_are_refused_with_what_was_expected():
    sl = SaturatedModeLosses(PLANT, Q, R, K_E, THETAS, 2.0, 20)
    x, K = np.zeros((2, 6)), np.zeros((2, 2, 6))
    with pytest.raises(ValueError, match="looks"):
        sl.evaluate(x, K, np.ones(2), np.full((2, 3), 21))
    with pytest.raises(ValueError, match=r"K_ns \(2, 2, 6\)"):
        sl.evaluate(x, K[:1], np.ones(2))
    with pytest.raises(ValueError, match="left"):
        sl.evaluate(x, K, np.ones(2), None, np.ones(3))
    with pytest.raises(ValueError, match="diagonal"):
        SaturatedModeLosses(PLANT, Q + 1e-6, R, K_E, THETAS, 2.0, 20)
    with pytest.raises(ValueError, match="ground"):
        SaturatedModeLosses(PlanarQuadrotor(PlantParams(y_bounds=(5.0, 768.0))), Q, R, K_E, THETAS, 2.0, 20)
    with pytest.raises(ValueError, match="recovery horizon"):
        SaturatedModeLosses(PLANT, Q, R, K_E, THETAS, 2.0, 20, -1)

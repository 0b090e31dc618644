"""core.plant: closed-form ZOH, controllability, step semantics, initial states."""

import numpy as np
import pytest

from core.plant import PlanarQuadrotor, PlantParams


def closed_form_zoh(g, a_y, b, dt):
    """Hand-derived ZOH of xdd = -g psi, ydd = a_y u_y, psidd = b u_x (exact: nilpotent chain)."""
    A = np.eye(6)
    A[0, 2] = dt
    A[0, 4] = -g * dt**2 / 2
    A[0, 5] = -g * dt**3 / 6
    A[1, 3] = dt
    A[2, 4] = -g * dt
    A[2, 5] = -g * dt**2 / 2
    A[4, 5] = dt
    B = np.zeros((6, 2))
    B[0, 0] = -g * b * dt**4 / 24
    B[2, 0] = -g * b * dt**3 / 6
    B[4, 0] = b * dt**2 / 2
    B[5, 0] = b * dt
    B[1, 1] = a_y * dt**2 / 2
    B[3, 1] = a_y * dt
    return A, B


@pytest.mark.parametrize("params", [PlantParams(), PlantParams(g=300.0, a_y=150.0, b_psi=3.0, dt=0.05)])
def test_zoh_matches_closed_form(params):
    plant = PlanarQuadrotor(params)
    A, B = closed_form_zoh(params.g, params.a_y, params.b_psi, params.dt)
    np.testing.assert_allclose(plant.A, A, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(plant.B, B, rtol=1e-12, atol=1e-14)
    assert plant.dt == params.dt


def test_controllable_rank_6():
    plant = PlanarQuadrotor()
    C = np.hstack([np.linalg.matrix_power(plant.A, i) @ plant.B for i in range(6)])
    # scale rows so the rank test is not fooled by px vs rad units
    C = C / np.linalg.norm(C, axis=1, keepdims=True)
    assert np.linalg.matrix_rank(C) == 6


def test_step_clips_inputs():
    plant = PlanarQuadrotor()
    x = np.array([0.0, 400.0, 0.0, 0.0, 0.0, 0.0])
    res = plant.step(x, np.array([3.0, -7.0]))
    np.testing.assert_array_equal(res.u, [1.0, -1.0])
    np.testing.assert_allclose(res.x, plant.A @ x + plant.B @ np.array([1.0, -1.0]), rtol=1e-14)
    assert res.touchdown is None
    inside = plant.step(x, np.array([0.3, -0.2]))
    np.testing.assert_allclose(inside.x, plant.A @ x + plant.B @ np.array([0.3, -0.2]), rtol=1e-14)


def _touch(plant, xdot=0.0, ydot=-50.0, x=0.0, psi=0.0):
    # start just above the ground so the step reaches y <= 0 with (nearly) the given velocity
    x0 = np.array([x, 0.5, xdot, ydot, psi, 0.0])
    return plant.step(x0, np.zeros(2))


def test_touchdown_classification():
    plant = PlanarQuadrotor()
    p = plant.params
    soft = _touch(plant, ydot=-50.0)
    td = soft.touchdown
    assert td is not None and soft.x[1] == 0.0
    assert td.speed == pytest.approx(50.0)
    assert td.landed and not td.crashed
    fast = _touch(plant, ydot=-(p.max_landing_speed + 5)).touchdown
    assert fast.crashed and not fast.landed
    just_ok = _touch(plant, ydot=-(p.max_landing_speed - 1)).touchdown
    assert not just_ok.crashed and just_ok.landed
    tilted = _touch(plant, psi=p.max_landing_tilt + 0.05).touchdown
    assert tilted.crashed and not tilted.landed
    assert tilted.tilt == pytest.approx(p.max_landing_tilt + 0.05)
    off_pad = _touch(plant, x=p.pad_half_width + 20).touchdown
    assert not off_pad.crashed and not off_pad.landed
    assert off_pad.x == pytest.approx(p.pad_half_width + 20)
    # contact velocities kept in the returned state
    assert soft.x[3] == pytest.approx(-50.0)


def test_no_touchdown_above_ground():
    plant = PlanarQuadrotor()
    assert plant.step(np.array([0, 100.0, 0, -10.0, 0, 0]), np.zeros(2)).touchdown is None


def test_walls_and_ceiling():
    plant = PlanarQuadrotor()
    lo, hi = plant.params.x_bounds
    r = plant.step(np.array([hi - 1, 300.0, 200.0, 0, 0, 0]), np.zeros(2))
    assert r.x[0] == hi and r.x[2] == 0.0
    r = plant.step(np.array([lo + 1, 300.0, -200.0, 0, 0, 0]), np.zeros(2))
    assert r.x[0] == lo and r.x[2] == 0.0
    top = plant.params.y_bounds[1]
    r = plant.step(np.array([0, top - 1, 0, 100.0, 0, 0]), np.zeros(2))
    assert r.x[1] == top and r.x[3] == 0.0
    assert r.touchdown is None


def test_sample_initial_state_ranges():
    plant = PlanarQuadrotor()
    rng = np.random.default_rng(123)
    X = np.array([plant.sample_initial_state(rng) for _ in range(2000)])
    assert X[:, 0].min() >= -412 and X[:, 0].max() <= 412
    assert X[:, 1].min() >= 568 and X[:, 1].max() <= 668
    # the whole range is used (uniform)
    assert X[:, 0].min() < -380 and X[:, 0].max() > 380
    assert X[:, 1].min() < 575 and X[:, 1].max() > 660
    np.testing.assert_array_equal(X[:, 2:], 0.0)
    a = plant.sample_initial_state(np.random.default_rng(5))
    b = plant.sample_initial_state(np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)


def test_params_from_dict_rejects_unknown():
    with pytest.raises(ValueError, match="bogus"):
        PlantParams.from_dict({"bogus": 1.0, "g": 400})
    assert PlantParams.from_dict({"g": 400}).g == 400.0

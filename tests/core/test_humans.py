"""core.humans: novice gain model, delay, motor noise, seeding."""

import numpy as np
import pytest

from core.expert import ExpertModel
from core.humans import POOR_FACTORS, SimulatedHuman, SimulatedNovice, novice_gain, simulated_expert
from core.plant import PlanarQuadrotor

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def test_skill_one_is_expert_and_skill_zero_is_poor():
    rng = np.random.default_rng(0)
    np.testing.assert_allclose(SimulatedNovice(PLANT, EXPERT.K, 1.0, rng).gain(), EXPERT.K, rtol=1e-15)
    np.testing.assert_allclose(SimulatedNovice(PLANT, EXPERT.K, 0.0, rng).gain(), EXPERT.K * POOR_FACTORS,
                               rtol=1e-15)
    # geometric: skill 0.5 is the square root of the factors
    np.testing.assert_allclose(novice_gain(EXPERT.K, 0.5), EXPERT.K * np.sqrt(POOR_FACTORS), rtol=1e-14)
    for s in (0.0, 0.5, 0.9):  # all novices stabilise the plant (they are poor, not unstable)
        assert np.max(np.abs(np.linalg.eigvals(PLANT.A + PLANT.B @ novice_gain(EXPERT.K, s)))) < 1


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.2])
def test_delay_shifts_response(delay):
    d = int(round(delay / PLANT.dt))
    human = SimulatedHuman(PLANT, EXPERT.K, np.random.default_rng(1), delay=delay, noise_std=0.0)
    rng = np.random.default_rng(2)
    xs = [rng.standard_normal(6) * [20, 20, 10, 10, 0.05, 0.1] for _ in range(30)]
    human.reset(xs[0])
    for k, x in enumerate(xs):
        u = human.act(x)
        np.testing.assert_allclose(u, np.clip(EXPERT.K @ xs[max(k - d, 0)], -1, 1), rtol=1e-12, atol=1e-15)


def test_motor_noise_statistics_and_seeding():
    def stream(seed, n=4000):
        h = SimulatedHuman(PLANT, np.zeros((2, 6)), np.random.default_rng(seed), delay=0.0,
                           noise_std=0.05, noise_corr=0.9)
        h.reset(np.zeros(6))
        return np.array([h.act(np.zeros(6)) for _ in range(n)])
    a, b = stream(10), stream(10)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, stream(11))
    assert a.std() == pytest.approx(0.05, rel=0.15)
    lag1 = np.corrcoef(a[:-1, 0], a[1:, 0])[0, 1]
    assert lag1 == pytest.approx(0.9, abs=0.05)


def test_saturation_and_validation():
    h = SimulatedHuman(PLANT, EXPERT.K * 1e3, np.random.default_rng(0), noise_std=0.0)
    h.reset(np.array([300.0, 600, 0, 0, 0, 0]))
    u = h.act(np.array([300.0, 600, 0, 0, 0, 0]))
    assert np.all(np.abs(u) == 1.0)
    with pytest.raises(TypeError):
        SimulatedHuman(PLANT, EXPERT.K, 123)
    with pytest.raises(ValueError):
        SimulatedNovice(PLANT, EXPERT.K, 1.5, np.random.default_rng(0))
    with pytest.raises(ValueError):
        SimulatedHuman(PLANT, EXPERT.K, np.random.default_rng(0), noise_corr=1.0)


def test_learning_closes_gap():
    h = SimulatedNovice(PLANT, EXPERT.K, 0.2, np.random.default_rng(0), learning=0.3)
    for n in range(4):
        assert h.skill == pytest.approx(1 - 0.8 * 0.7**n)
        h.end_trial()


def test_simulated_expert_no_noise_is_clipped_lqr():
    h = simulated_expert(PLANT, EXPERT.K, np.random.default_rng(0), noise_std=0.0)
    x = np.array([120.0, 400, 5, -3, 0.01, 0])
    h.reset(x)
    np.testing.assert_allclose(h.act(x), np.clip(EXPERT.K @ x, -1, 1))

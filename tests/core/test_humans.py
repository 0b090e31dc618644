"""core.humans: novice gain model, delay, motor noise, seeding."""

import numpy as np
import pytest

from core.expert import ExpertModel
from core.humans import SimulatedHuman, SimulatedNovice, simulated_expert
from core.novices import POOR_FACTORS, novice_gain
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


def test_profile_gain_factors_coupling_and_overrides():
    from core.novices import NoviceProfile
    from core.scaling import STATE_SCALE
    C = np.arange(12, dtype=float).reshape(2, 6) / 100
    p = NoviceProfile(shape=(0.5, 0.5, 0.5, 0.5, 0.5, 0.5), vertical_damping=0.2, attitude_gain=2.0,
                      attitude_damping=0.1, coupling=tuple(C.ravel()))
    np.testing.assert_allclose(p.factors(), [0.5, 0.5, 0.5, 0.2, 2.0, 0.1])
    np.testing.assert_allclose(p.gain(EXPERT.K, 1.0), EXPERT.K, rtol=1e-15)  # skill 1: the expert, no coupling
    np.testing.assert_allclose(p.gain(EXPERT.K, 0.0), EXPERT.K * p.factors() + C * STATE_SCALE, rtol=1e-14)
    half = EXPERT.K * np.sqrt(p.factors()) + 0.5 * C * STATE_SCALE
    np.testing.assert_allclose(p.gain(EXPERT.K, 0.5), half, rtol=1e-14)
    for bad in (dict(delay=0.6), dict(delay=-0.1), dict(tremor_corr=1.0), dict(shape=(1, 1, 1)),
                dict(vertical_damping=0.0), dict(coupling=(0.0,) * 6)):
        with pytest.raises(ValueError):
            NoviceProfile(**bad)
    with pytest.raises(ValueError, match="skill"):
        p.gain(EXPERT.K, 1.2)


def test_mixed_population_cycles_kinds_seeded_and_in_range():
    from core.novices import POPULATION_KINDS, mixed_population
    a = mixed_population(12, np.random.default_rng(3))
    assert a == mixed_population(12, np.random.default_rng(3))
    assert a != mixed_population(12, np.random.default_rng(4))
    assert [p.kind for p in a] == [POPULATION_KINDS[i % 5] for i in range(12)]
    assert "over-react" in POPULATION_KINDS
    for p in a:
        assert 0.0 <= p.delay <= 0.25
        f = p.factors()
        if p.kind == "fast-descent":
            assert 0.2 <= f[3] <= 0.35
        if p.kind == "over-steer":
            assert f[4] > 1.5 and f[5] <= 0.5
        if p.kind == "over-react":  # above the expert's toward the pad and in height, weak attitude damping
            assert f[0] >= 2.0 and f[1] >= 1.5 and f[5] <= 0.5 and 0.1 <= p.delay <= 0.2
            g = p.gain(EXPERT.K, 0.0)
            assert np.all(np.abs(g[0, [0]]) >= 2 * np.abs(EXPERT.K[0, [0]]))
        if p.kind == "mixed":
            assert np.any(np.array(p.coupling) != 0)  # not a scaled copy of the expert's gain
            g = p.gain(EXPERT.K, 0.0)
            assert np.abs(g[0, 3]) > 10 * np.abs(EXPERT.K[0, 3]) or np.abs(g[1, 0]) > 10 * np.abs(EXPERT.K[1, 0])
    with pytest.raises(TypeError):
        mixed_population(3, 7)


@pytest.mark.parametrize("delays", [(0.0, 0.1, 0.25, 0.033), (0.2, 0.2, 0.2, 0.2)])
def test_stacked_humans_equal_one_by_one(delays):
    """SimulatedHumans: the arithmetic and random streams of one SimulatedHuman each, also when
    their trials end at different ticks (rows drop out of the acting set)."""
    from core.humans import SimulatedHumans
    S, T = len(delays), 40
    rng = np.random.default_rng(12)
    gains = np.array([EXPERT.K * rng.uniform(0.3, 1.5, (2, 6)) for _ in range(S)])
    std, corr = rng.uniform(0.02, 0.1, S), rng.uniform(0.0, 0.95, S)
    x0s = np.array([PLANT.sample_initial_state(rng) for _ in range(S)])
    many = SimulatedHumans(PLANT, gains, [np.random.default_rng(100 + s) for s in range(S)], delays, std, corr,
                           x0s, T)
    one = [SimulatedHuman(PLANT, gains[s], np.random.default_rng(100 + s), delays[s], std[s], corr[s])
           for s in range(S)]
    for h, x0 in zip(one, x0s):
        h.reset(x0)
    lengths = [T, 25, 31, 7]
    X = x0s.copy()
    for k in range(T):
        rows = np.array([s for s in range(S) if k < lengths[s]])
        got = many.act(X[rows], rows)
        for r, s in enumerate(rows):
            # two routines (a stacked matmul against one gain's product): equal to rounding, as
            # another CPU's BLAS may differ from this one's in the last bit
            np.testing.assert_allclose(got[r], one[s].act(X[s]), rtol=1e-12, atol=1e-12)
        X = X + rng.standard_normal(X.shape) * [5, 5, 3, 3, 0.02, 0.05]


@pytest.mark.parametrize("delay, transport", [(0.1, 0.0), (0.1, 0.1), (0.0, 0.2), (0.25, 0.3)])
def test_a_transport_delay_adds_its_round_trip_to_the_reaction_delay(delay, transport):
    """Online, the human acts on a state half a round trip old, and the input arrives half a round
    trip later: u_k = clip(K x_(k - d)) with d = round((delay + transport) / dt), in both the
    scalar and the stacked human."""
    from core.humans import SimulatedHumans

    d = int(round((delay + transport) / PLANT.dt))
    rng = np.random.default_rng(3)
    xs = [rng.standard_normal(6) * [20, 20, 10, 10, 0.05, 0.1] for _ in range(40)]
    one = SimulatedHuman(PLANT, EXPERT.K, np.random.default_rng(1), delay=delay, noise_std=0.0, transport=transport)
    one.reset(xs[0])
    many = SimulatedHumans(PLANT, EXPERT.K[None], [np.random.default_rng(1)], [delay], [0.0], [0.0],
                           xs[0][None], len(xs), transport=transport)
    for k, x in enumerate(xs):
        want = np.clip(EXPERT.K @ xs[max(k - d, 0)], -1, 1)
        np.testing.assert_allclose(one.act(x), want, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(many.act(x[None], np.array([0]))[0], want, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="transport delay must be in"):
        SimulatedHuman(PLANT, EXPERT.K, np.random.default_rng(1), transport=-0.01)

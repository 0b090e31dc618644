"""core.expert.ExpertModel construction and validation."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from core.expert import DEFAULT_Q, DEFAULT_R, ExpertModel
from core.plant import PlanarQuadrotor

PLANT = PlanarQuadrotor()


def scipy_gain(Q, R):
    P = solve_discrete_are(PLANT.A, PLANT.B, Q, R)
    return -np.linalg.solve(R + PLANT.B.T @ P @ PLANT.B, PLANT.B.T @ P @ PLANT.A)


def test_default_expert_normalised_and_stabilising():
    e = ExpertModel.default(PLANT)
    w = np.concatenate([np.diag(DEFAULT_Q), np.diag(DEFAULT_R)])
    np.testing.assert_allclose(e.w, w / np.linalg.norm(w), rtol=1e-14)
    np.testing.assert_allclose(e.Q, np.diag(e.w[:6]))
    np.testing.assert_allclose(e.R, np.diag(e.w[6:]))
    K = scipy_gain(DEFAULT_Q, DEFAULT_R)  # the gain does not depend on the overall scale of (Q, R)
    np.testing.assert_allclose(e.K, K, rtol=1e-8, atol=1e-12 * np.abs(K).max())
    assert np.max(np.abs(np.linalg.eigvals(PLANT.A + PLANT.B @ e.K))) < 1


def test_default_expert_lands_from_300_600():
    e = ExpertModel.default(PLANT)
    x = np.array([300.0, 600, 0, 0, 0, 0])
    for k in range(400):
        r = PLANT.step(x, e.K @ x)
        x = r.x
        if r.touchdown is not None:
            break
    assert r.touchdown is not None and r.touchdown.landed
    t_land = (k + 1) * PLANT.dt
    print(f"\n[expert] default expert lands from (300, 600) in {t_land:.2f} s")
    assert 2.0 < t_land < 10.0


def test_from_qr_and_from_weights_validation():
    with pytest.raises(ValueError, match="diagonal"):
        ExpertModel.from_qr(PLANT, DEFAULT_Q + 1e-6, DEFAULT_R)
    with pytest.raises(ValueError):
        ExpertModel.from_qr(PLANT, np.eye(5), DEFAULT_R)
    with pytest.raises(ValueError):
        ExpertModel.from_weights(PLANT, np.ones(7))
    with pytest.raises(ValueError):
        ExpertModel.from_weights(PLANT, np.array([1, 1, 1, 1, -1, 1, 1, 1.0]))
    with pytest.raises(ValueError):
        ExpertModel.from_weights(PLANT, np.array([1, 1, 1, 1, 1, 1, 0, 1.0]))


def test_dict_round_trip_keeps_gain():
    e = ExpertModel.from_qr(PLANT, np.diag([1e-4, 5e-5, 3e-6, 2e-6, 0.3, 0.02]), np.eye(2))
    e2 = ExpertModel.from_dict(PLANT, e.to_dict())
    K = scipy_gain(e.Q, e.R)
    np.testing.assert_allclose(e2.K, K, rtol=1e-8, atol=1e-12 * np.abs(K).max())


def test_to_dict_is_strict_json_even_with_kkt_diagnostics():
    import json

    plant = PlanarQuadrotor()
    truth = ExpertModel.default(plant)
    model = ExpertModel(w=truth.w, Q=truth.Q, R=truth.R, K=truth.K,
                        diagnostics={"condition": [{"vertical": np.float64(np.inf)}], "rank": np.int64(4)})
    text = json.dumps(model.to_dict(), allow_nan=False)
    back = ExpertModel.from_dict(plant, json.loads(text))
    np.testing.assert_allclose(back.K, truth.K, rtol=1e-12)
    assert json.loads(text)["diagnostics"] == {"condition": [{"vertical": None}], "rank": 4}

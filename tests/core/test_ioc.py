"""core.ioc / ExpertModel.fit: KKT recovery (eq. 5) exact on clean data, inverse LQR robust to noise."""

import numpy as np
import pytest

from core.expert import DEFAULT_Q, DEFAULT_R, ExpertModel
from core.humans import simulated_expert
from core.ioc import KKTResult, fit_gain, inverse_lqr, recover_weights
from core.lqr import dlqr
from core.plant import PlanarQuadrotor
from core.scaling import STATE_SCALE

PLANT = PlanarQuadrotor()
VERT, HORIZ = [1, 3, 7], [0, 2, 4, 5, 6]
OTHER_Q = np.diag([1e-4, 5e-5, 3e-6, 2e-6, 0.3, 0.02])
OTHER_R = np.diag([1.0, 1.0])


def demo(K, x0, noise_std=0.0, rng=None, T=300):
    """u = clip(K x + noise) through the plant, cut before touchdown (the contact step is dropped)."""
    xs, us = [np.asarray(x0, float)], []
    for _ in range(T):
        x = xs[-1]
        u = K @ x + (rng.standard_normal(2) * noise_std if noise_std else 0.0)
        res = PLANT.step(x, u)
        if res.touchdown is not None:
            break
        # the linear model holds on the recorded part (no wall contact either)
        assert np.allclose(res.x, PLANT.A @ x + PLANT.B @ res.u)
        xs.append(res.x)
        us.append(res.u)
    return np.array(xs), np.array(us)


def rel_gain_err(K, K_true):
    return (np.linalg.norm((K - K_true) / STATE_SCALE) / np.linalg.norm(K_true / STATE_SCALE),
            np.linalg.norm(K - K_true) / np.linalg.norm(K_true))


def cosine(a, b):
    return float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))


def prefix_saturated(us):
    """Each axis saturates (if at all) only in an initial run of steps."""
    sat = PLANT.is_saturated(us)
    return all(not c.any() or np.all(c[: np.flatnonzero(c)[-1] + 1]) for c in sat.T)


def clean_demos(K, seed, count=3):
    """Noise-free demos whose saturation is an initial episode only (mid-demo saturation: below)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        d = demo(K, PLANT.sample_initial_state(rng))
        if prefix_saturated(d[1]):
            out.append(d)
    return out


@pytest.mark.parametrize("QR", [(DEFAULT_Q, DEFAULT_R), (OTHER_Q, OTHER_R)], ids=["default", "other"])
def test_kkt_noise_free_recovers_gain_and_weight_directions(QR):
    Q, R = QR
    truth = ExpertModel.from_qr(PLANT, Q, R)
    w_true = np.concatenate([np.diag(Q), np.diag(R)])
    K_true = dlqr(PLANT.A, PLANT.B, Q, R)
    np.testing.assert_allclose(truth.K, K_true, rtol=1e-9, atol=1e-12 * np.abs(K_true).max())
    demos = clean_demos(K_true, 31)
    for xs, us in demos:
        res = recover_weights(PLANT.A, PLANT.B, xs, us)
        assert isinstance(res, KKTResult)
        assert np.linalg.norm(res.w) == pytest.approx(1.0)
        assert np.all(res.w > 0)
        assert set(res.rank) == {"vertical", "horizontal"} and set(res.condition) == {"vertical", "horizontal"}
        # null space of each block is one-dimensional: rank = unknowns - 1
        assert res.rank["vertical"] == 2 + 1 + 2 - 1
        assert res.rank["horizontal"] == 4 + 1 + 4 - 1
        assert all(np.isfinite(c) and c > 0 for c in res.condition.values())
        assert res.rows_used == 2 * len(us) - int(PLANT.is_saturated(us).sum())
        cv, ch = cosine(res.w[VERT], w_true[VERT]), cosine(res.w[HORIZ], w_true[HORIZ])
        assert cv > 0.999 and ch > 0.999
        K_rec = dlqr(PLANT.A, PLANT.B, np.diag(res.w[:6]), np.diag(res.w[6:]))
        nd, raw = rel_gain_err(K_rec, K_true)
        assert nd < 1e-3 and raw < 1e-3
    fitted = ExpertModel.fit(PLANT, demos, method="kkt")
    nd, raw = rel_gain_err(fitted.K, K_true)
    print(f"\n[ioc] KKT noise-free ({'default' if Q is DEFAULT_Q else 'other'} Q): gain err nondim {nd:.2e}, "
          f"raw {raw:.2e}; block cosines {cosine(fitted.w[VERT], w_true[VERT]):.10f} / "
          f"{cosine(fitted.w[HORIZ], w_true[HORIZ]):.10f}")
    assert nd < 1e-3 and raw < 1e-3
    assert cosine(fitted.w[VERT], w_true[VERT]) > 0.999
    assert cosine(fitted.w[HORIZ], w_true[HORIZ]) > 0.999
    assert fitted.diagnostics["method"] == "kkt"
    # the default (inverse-LQR) fit is exact on clean data too
    nd_i, raw_i = rel_gain_err(ExpertModel.fit(PLANT, demos).K, K_true)
    print(f"[ioc] inverse-LQR noise-free: gain err nondim {nd_i:.2e}, raw {raw_i:.2e}")
    assert nd_i < 1e-3


def test_kkt_exact_when_axis_saturates_twice():
    K_true = dlqr(PLANT.A, PLANT.B, OTHER_Q, OTHER_R)
    w_true = np.concatenate([np.diag(OTHER_Q), np.diag(OTHER_R)])
    rng = np.random.default_rng(31)
    xs, us = demo(K_true, PLANT.sample_initial_state(rng))  # u_x saturates at steps 0-7 and 18-25
    assert not prefix_saturated(us)
    res = recover_weights(PLANT.A, PLANT.B, xs, us)
    # measured: horizontal cosine 0.9948, gain error 2.1 %; cutting the demo after step 25 gives 1e-13
    assert cosine(res.w[HORIZ], w_true[HORIZ]) > 0.999


def test_kkt_drops_saturated_rows():
    truth = ExpertModel.default(PLANT)
    x0 = np.array([400.0, 660.0, 0, 0, 0, 0])
    xs, us = demo(truth.K, x0)
    sat = PLANT.is_saturated(us)
    assert sat[:5].any(), "the demo must saturate early for this test"
    res = recover_weights(PLANT.A, PLANT.B, xs, us)
    n_rows = 2 * len(us) - int(sat.sum())
    assert res.rows_used == n_rows
    w_true = np.concatenate([np.diag(DEFAULT_Q), np.diag(DEFAULT_R)])
    assert cosine(res.w[VERT], w_true[VERT]) > 0.999 and cosine(res.w[HORIZ], w_true[HORIZ]) > 0.999
    K_rec = dlqr(PLANT.A, PLANT.B, np.diag(res.w[:6]), np.diag(res.w[6:]))
    assert rel_gain_err(K_rec, truth.K)[0] < 1e-3
    # keeping the saturated rows (threshold above the bound) breaks the recovery
    bad = recover_weights(PLANT.A, PLANT.B, xs, us, saturation=2.0)
    assert bad.rows_used == 2 * len(us)
    K_bad = None
    try:
        K_bad = dlqr(PLANT.A, PLANT.B, np.diag(np.abs(bad.w[:6])), np.diag(np.abs(bad.w[6:])))
    except Exception:
        pass
    assert K_bad is None or rel_gain_err(K_bad, truth.K)[0] > 1e-2
    # fit_gain also ignores saturated samples: exact gain from a saturating demo
    assert rel_gain_err(fit_gain([(xs, us)]), truth.K)[0] < 1e-6


def test_noisy_demos_default_fit_within_10_percent():
    truth = ExpertModel.default(PLANT)
    rng = np.random.default_rng(2024)
    demos = []
    for _ in range(10):
        human = simulated_expert(PLANT, truth.K, rng, noise_std=0.03)
        x0 = PLANT.sample_initial_state(rng)
        human.reset(x0)
        xs, us = [x0], []
        for _ in range(300):
            res = PLANT.step(xs[-1], human.act(xs[-1]))
            if res.touchdown is not None:
                break
            xs.append(res.x)
            us.append(res.u)
        demos.append((np.array(xs), np.array(us)))
    fitted = ExpertModel.fit(PLANT, demos)
    nd, raw = rel_gain_err(fitted.K, truth.K)
    kkt_msg = ""
    try:
        kkt = ExpertModel.fit(PLANT, demos, method="kkt")
        kkt_msg = "KKT gain err nondim %.3f raw %.3f" % rel_gain_err(kkt.K, truth.K)
    except (ValueError, np.linalg.LinAlgError) as exc:  # fragile under noise (guide, Sec. 2)
        kkt_msg = f"KKT failed: {type(exc).__name__}: {exc}"
    print(f"\n[ioc] noise 0.03, 10 demos: inverse-LQR gain err nondim {nd:.4f}, raw {raw:.4f}; {kkt_msg}")
    assert fitted.diagnostics["method"] == "inverse-lqr"
    assert nd < 0.10 and raw < 0.10
    assert np.max(np.abs(np.linalg.eigvals(PLANT.A + PLANT.B @ fitted.K))) < 1


def test_inverse_lqr_recovers_exact_target():
    K_target = dlqr(PLANT.A, PLANT.B, OTHER_Q, np.eye(2))
    Q, R, info = inverse_lqr(PLANT.A, PLANT.B, K_target)
    assert info["gain_error"] < 1e-4
    K = dlqr(PLANT.A, PLANT.B, Q, R)
    assert rel_gain_err(K, K_target)[0] < 1e-4


def test_bad_shapes_rejected():
    xs, us = demo(ExpertModel.default(PLANT).K, np.array([100.0, 600, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="xs"):
        recover_weights(PLANT.A, PLANT.B, xs[:, :5], us)
    with pytest.raises(ValueError, match="us"):
        recover_weights(PLANT.A, PLANT.B, xs, us[:-1])
    with pytest.raises(ValueError, match="us"):
        recover_weights(PLANT.A, PLANT.B, xs, us[:, :1])
    bad = xs.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        recover_weights(PLANT.A, PLANT.B, bad, us)
    small = demo(ExpertModel.default(PLANT).K, np.array([5.0, 10, 0, 0, 0, 0]))
    assert not PLANT.is_saturated(small[1][:3]).any()
    with pytest.raises(ValueError, match="unsaturated rows"):
        recover_weights(PLANT.A, PLANT.B, small[0][:4], small[1][:3])
    with pytest.raises(ValueError, match="unknown fit method"):
        ExpertModel.fit(PLANT, [(xs, us)], method="magic")
    with pytest.raises(ValueError):
        ExpertModel.fit(PLANT, [])


def test_all_rows_saturated_raises_value_error():
    xs, us = demo(ExpertModel.default(PLANT).K, np.array([100.0, 600, 0, 0, 0, 0]))
    assert PLANT.is_saturated(us[:2, 1]).all()
    with pytest.raises(ValueError):
        recover_weights(PLANT.A, PLANT.B, xs[:3], us[:2])

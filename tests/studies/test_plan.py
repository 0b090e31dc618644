"""studies.plan: the shipped default expert model is the fit it claims to be."""

import json

import numpy as np
import pytest

from core.expert import ExpertModel
from core.ioc import STATE_SCALE, fit_gain
from core.plant import PlanarQuadrotor, PlantParams
from studies import plan


def _rel(K, ref):
    """Relative Frobenius distance in nondimensional units (the fit's own measure, core.ioc.inverse_lqr)."""
    return float(np.linalg.norm((K - ref) / STATE_SCALE) / np.linalg.norm(ref / STATE_SCALE))


def test_shipped_default_expert_is_the_fit_it_claims_to_be():
    """The premise first: the file exists, names the settings it was fitted with, and is what
    fit_default_expert returns (read, not refitted). Then it is checked at the fit's own accuracy,
    not bit for bit (BLAS and the optimiser's path differ across CPUs): the weight of an
    unidentifiable direction (psi, ~1e-49 here, ~1e-12 on another CPU) moves the gain by nothing."""
    plant = PlanarQuadrotor()
    n, seed = plan.DEFAULT_EXPERT_DEMOS, plan.DEFAULT_EXPERT_SEED
    assert plan.SHIPPED_EXPERT.is_file(), f"{plan.SHIPPED_EXPERT} is missing"
    on_disk = json.loads(plan.SHIPPED_EXPERT.read_text())
    assert on_disk["source"] == plan.expert_source(n, seed)
    assert plan.fit_default_expert(plant, n, seed) == on_disk  # the file is what a server reads
    fresh = plan.fit_default_expert(plant, n, seed, use_shipped=False)
    assert fresh["source"] == on_disk["source"]

    K_shipped = ExpertModel.from_dict(plant, on_disk).K  # the gain a session uses: LQR of the weights
    K_fresh = np.array(fresh["K"])
    fit_error = fresh["diagnostics"]["gain_fit_error"]  # the fresh fit's misfit to the demonstrations' gain
    assert 1e-6 < fit_error < 1e-2  # premise: a fit with a residual to compare against
    stale = ("studies/default_expert.json is stale: regenerate it with "
             "python -c 'from studies.plan import write_shipped_expert as w; w()'")
    # The shipped gain equals a fresh fit's to a tenth of the fit's own error ...
    assert _rel(K_shipped, K_fresh) < 0.1 * fit_error, stale
    # ... and fits the demonstrations' least-squares gain as well as the fresh fit does.
    K_ls = fit_gain(plan.expert_demonstrations(plant, n, seed))
    assert abs(_rel(K_shipped, K_ls) - fit_error) < 0.01 * fit_error, stale
    # The stored K is the LQR gain of the stored weights (to rounding).
    np.testing.assert_allclose(on_disk["K"], K_shipped, rtol=1e-9, atol=1e-12 * np.abs(K_shipped).max())


@pytest.mark.slow
def test_other_settings_are_fitted_not_read():
    plant = PlanarQuadrotor()
    other = plan.fit_default_expert(plant, 3, 7)
    assert other["source"] == plan.expert_source(3, 7)
    assert other["w"] != plan.fit_default_expert(plant, 10, 20240601)["w"]
    heavier = PlanarQuadrotor(PlantParams(a_y=150.0))
    assert plan.fit_default_expert(heavier, 10, 20240601)["K"] != plan.fit_default_expert(plant, 10, 20240601)["K"]


def test_every_condition_builds_its_arbiter_from_the_registry():
    """The protocol's parameters where it lists the condition, else the condition's defaults (an
    expert's demonstrations fly manual in a protocol without it); unknown names say the known ones."""
    from core.arbiter import HybridSharedController, Manual, MaxwellsDemon

    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    proto = plan.validate_protocol({"conditions": ["hybrid", "mda"], "condition_params": {"mda": {"rule": "per-axis"}}})
    assert type(plan.make_arbiter("manual", plant, expert, proto)) is Manual
    assert type(plan.make_arbiter("practice", plant, expert, proto)) is Manual
    assert plan.make_arbiter("mda", plant, expert, proto).rule == "per-axis"
    assert isinstance(plan.make_arbiter("hybrid", plant, expert, proto), HybridSharedController)
    assert plan.make_arbiter("mda", plant, expert, plan.validate_protocol({"conditions": ["manual"]})).rule == \
        "half-plane"
    assert isinstance(plan.make_arbiter("mda", plant, expert, proto), MaxwellsDemon)
    with pytest.raises(KeyError, match="unknown condition 'autopilot'.*'manual', 'mda', 'hybrid'"):
        plan.make_arbiter("autopilot", plant, expert, proto)

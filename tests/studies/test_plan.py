"""studies.plan: the shipped default expert model is the fit it claims to be."""

import numpy as np

from core.plant import PlanarQuadrotor, PlantParams
from studies import plan


def test_shipped_default_expert_equals_a_fresh_fit():
    plant = PlanarQuadrotor()
    shipped = plan.fit_default_expert(plant, 10, 20240601)
    fresh = plan.fit_default_expert(plant, 10, 20240601, use_shipped=False)
    assert shipped["source"] == fresh["source"]
    np.testing.assert_allclose(shipped["w"], fresh["w"], rtol=1e-6, atol=1e-12,
                               err_msg="studies/default_expert.json is stale: regenerate it with "
                                       "python -c 'from studies.plan import write_shipped_expert as w; w()'")
    np.testing.assert_allclose(shipped["K"], fresh["K"], rtol=1e-6, atol=1e-12)


def test_other_settings_are_fitted_not_read():
    plant = PlanarQuadrotor()
    other = plan.fit_default_expert(plant, 3, 7)
    assert other["source"]["demos"] == 3 and other["source"]["seed"] == 7
    assert other["w"] != plan.fit_default_expert(plant, 10, 20240601)["w"]
    heavier = PlanarQuadrotor(PlantParams(a_y=150.0))
    assert plan.fit_default_expert(heavier, 10, 20240601)["K"] != plan.fit_default_expert(plant, 10, 20240601)["K"]

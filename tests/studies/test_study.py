"""studies.study: a stored study loaded as the sessions run it, its expert model and its label."""

from __future__ import annotations

import numpy as np
import pytest

from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from records.rows import NotFound
from records.store import Store
from studies import plan
from studies.study import load_study, study_expert


def test_a_study_loads_with_its_protocol_expert_and_label(tmp_path):
    store = Store(tmp_path / "db.sqlite3")
    plant = PlanarQuadrotor()
    fitted = plan.fit_default_expert(plant, plan.DEFAULT_EXPERT_DEMOS, plan.DEFAULT_EXPERT_SEED)
    protocol = plan.default_protocol(trials_per_condition=2)
    with_model = store.create_study("fitted", protocol, seed=1, expert=fitted)["id"]
    without = store.create_study("bare", protocol, seed=1)["id"]
    a, b = load_study(store, with_model), load_study(store, without)
    assert a.name == "fitted" and a.protocol.trials_per_condition == 2 and a.plant.params == plant.params
    np.testing.assert_allclose(a.expert.K, ExpertModel.from_dict(plant, fitted).K)
    np.testing.assert_allclose(b.expert.K, ExpertModel.default(plant).K)  # none stored: the shipped default
    assert a.expert_label.startswith("v0:") and a.expert_label != b.expert_label
    store.add_expert_model(with_model, ExpertModel.default(plant).to_dict())
    again = load_study(store, with_model)
    assert again.expert_label == "v1:" + b.expert_label[3:]  # same gain, same digest; a new version
    np.testing.assert_allclose(study_expert(store.get_study(with_model), plant).K, b.expert.K)
    with pytest.raises(NotFound):
        load_study(store, 999)

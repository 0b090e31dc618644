"""studies.simulate steps every trial of every participant together: each stored trial equals
the same trial played alone (run_trial with the same human, skill and random stream)."""

import numpy as np
import pytest

from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.novices import skill_after
from core.plant import PlanarQuadrotor
from core.trial import run_trial
from studies import plan
from records.store import Store
from studies.ordering import derive_seed
from studies.protocol import load
from studies.simulate import HUMAN_STREAM, population, simulate_study, skills


@pytest.mark.parametrize("kind", ["mixed", "scaled"])
def test_batched_trials_equal_trials_played_alone(tmp_path, kind):
    store = Store(tmp_path / "hsc.sqlite3")
    protocol = load("paper").with_overrides({"trials_per_condition": 2})
    res = simulate_study(store, protocol, participants=5, seed=3, learning=0.05, population_kind=kind)
    plant = PlanarQuadrotor()
    model = ExpertModel.from_dict(plant, res.study["expert"])
    K_true = ExpertModel.default(plant).K
    profiles, s0 = population(5, kind, 3), skills(5)
    people = sorted(store.list_participants(res.study["id"]), key=lambda p: p["enrollment_index"])
    checked = 0
    for i, p in enumerate(people):
        by_index = {t["idx"]: t for t in store.list_trials(participant_id=p["id"])}
        for j, pt in enumerate(plan.participant_plan(plant, protocol, p)):
            stored = by_index[pt.index]
            rng = np.random.default_rng(derive_seed(3, HUMAN_STREAM, i, pt.index))
            human = SimulatedNovice(plant, K_true, skill_after(s0[i], 0.05, j), rng, profile=profiles[i])
            run = run_trial(plant, plan.make_arbiter(pt.condition, plant, model, protocol), human, np.array(pt.x0),
                            protocol.trial_steps)
            alone = run.summary(model)
            m = stored["metrics"]
            assert m["steps"] == alone.steps and m["crashed"] == alone.crashed and m["landed"] == alone.landed
            assert m["j_e"] == pytest.approx(alone.j_e, rel=1e-9)
            assert m["theta_avg"] == pytest.approx(alone.theta_avg, abs=1e-12)
            assert m["human"] == profiles[i].kind and m["skill"] == pytest.approx(skill_after(s0[i], 0.05, j))
            ticks = store.get_ticks(stored["id"])
            assert len(ticks) == run.k
            np.testing.assert_allclose([t["x_next"] for t in ticks], np.array(run.xs[1:]), rtol=1e-9, atol=1e-9)
            checked += 1
    assert checked == res.trials == 5 * (6 + protocol.practice_trials)
    store.close()

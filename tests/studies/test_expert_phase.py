"""Expert phase end to end over the real WebSocket: bot expert demonstrations -> fitted model
(versioned) -> a novice session created afterwards uses it (stored u_a = clip(K_fit x))."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from server.bot import play

pytestmark = pytest.mark.slow  # five trials flown at 30 Hz over the socket, on each backend


def test_expert_demonstrations_fit_and_novice_uses_it(live):
    plant = PlanarQuadrotor()
    with live.api() as c:
        r = c.post("/api/studies", json={"name": "expert-phase", "protocol": "paper", "seed": 3, "overrides": {
            "conditions": ["hybrid", "mda"], "trials_per_condition": 1, "expert_trials": 4,
            "trial_steps": 240, "countdown": 0, "practice_trials": 0}})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        before = c.get(f"/api/studies/{sid}").json()["expert"]  # the shipped default model
        assert c.post(f"/api/studies/{sid}/expert/fit").status_code == 422  # no demonstrations yet
        ex = c.post(f"/api/studies/{sid}/participants", json={"role": "expert"}).json()
        assert ex["role"] == "expert"
        res = asyncio.run(play(live.url, ex["token"], seed=5, keep_states=False))
        assert res.done and len(res.trials) == 4
        assert all(t.end["theta_avg"] == 1.0 for t in res.trials)  # unassisted
        r = c.post(f"/api/studies/{sid}/expert/fit")
        assert r.status_code == 201, r.text
        v1 = r.json()
        assert v1["version"] == 1 and v1["model"]["source"]["demos"] == 4
        assert v1["model"]["diagnostics"]["method"] == "inverse-lqr"
        v2 = c.post(f"/api/studies/{sid}/expert/fit", json={"method": "inverse-lqr"}).json()
        info = c.get(f"/api/studies/{sid}/expert").json()
        assert [v["version"] for v in info["versions"]] == [1, 2]  # every version kept
        assert info["current"]["version"] == v2["version"] == 2
        K_fit = np.array(info["current"]["K"])
        K_old = np.array(before["K"])
        assert np.linalg.norm(K_fit - K_old) / np.linalg.norm(K_old) > 1e-4  # a different model
        # The fitted K is LQR-optimal for its recovered weights (independent check via scipy).
        assert np.allclose(ExpertModel.from_dict(plant, info["current"]).K, K_fit, atol=1e-10)

        nov = c.post(f"/api/studies/{sid}/participants", json={}).json()
        res = asyncio.run(play(live.url, nov["token"], skill=0.2, seed=9, keep_states=False))
        assert res.done
        trials = [t for t in c.get(f"/api/studies/{sid}/trials").json() if t["participant_id"] == nov["id"]]
        assert {t["condition"] for t in trials} == {"hybrid", "mda"}
        for t in trials:
            ticks = [__import__("json").loads(line) for line in
                     c.get(f"/api/trials/{t['id']}/ticks").text.splitlines()]
            x = np.array([k["x"] for k in ticks])
            u_a = np.array([k["u_a"] for k in ticks])
            lim = plant.params.u_max
            assert np.allclose(u_a, np.clip(x @ K_fit.T, -lim, lim), atol=1e-9)
            assert not np.allclose(u_a, np.clip(x @ K_old.T, -lim, lim), atol=1e-9)
            # Provenance: the trial names the model version that assisted it.
            assert t["metrics"]["expert_model"].startswith("v2:")
        expert_trials = [t for t in c.get(f"/api/studies/{sid}/trials").json() if t["participant_id"] == ex["id"]]
        assert all(t["metrics"]["expert_model"].startswith("v0:") for t in expert_trials)

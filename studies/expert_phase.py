"""Expert phase: a study's recorded expert demonstrations -> a fitted, versioned expert model.

Demonstrations are the completed trials of the study's ``expert`` participants (manual
control), read back from their stored ticks and cut at touchdown: the contact state and
the input that led into it are dropped (the ground contact is not part of the linear
model), as ``ExpertModel.fit`` expects.
"""

from __future__ import annotations

import numpy as np

from core.expert import FIT_METHODS, ExpertModel
from core.plant import PlanarQuadrotor
from records.status import Role, TrialStatus
from records.store import Store


def demonstrations(store: Store, study_id: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[int]]:
    """``([(xs (n+1, 6), us (n, 2)), ...], trial_ids)`` of the study's completed expert trials."""
    experts = {p["id"] for p in store.list_participants(study_id) if p["role"] == Role.EXPERT}
    demos, ids = [], []
    for t in store.list_trials(study_id=study_id):
        if t["participant_id"] not in experts or t["status"] != TrialStatus.COMPLETED.value:
            continue
        ticks = store.get_ticks(t["id"])
        if len(ticks) < 2:
            continue
        xs = [k["x"] for k in ticks]
        us = [k["u"] for k in ticks]
        if (t.get("metrics") or {}).get("touched_down"):
            us = us[:-1]  # xs ends at the last airborne state
        else:
            xs.append(ticks[-1]["x_next"])
        demos.append((np.array(xs, float), np.array(us, float)))
        ids.append(t["id"])
    return demos, ids


def fit_expert(store: Store, study_id: int, method: str = "inverse-lqr") -> dict:
    """Fit ``ExpertModel.fit`` on the study's demonstrations, store it as the next version and
    attach it to the study. Returns the stored row (``model`` with ``version``, ``source``)."""
    if method not in FIT_METHODS:
        raise ValueError(f"unknown fit method {method!r}; choose one of {list(FIT_METHODS)}")
    demos, ids = demonstrations(store, study_id)
    if not demos:
        raise ValueError(f"study {study_id} has no completed expert trials yet: enroll a participant with "
                         "role 'expert' and let them (or `hsc bot`) complete their demonstrations first")
    plant = PlanarQuadrotor()
    model = ExpertModel.fit(plant, demos, method=method)
    d = model.to_dict()
    d["source"] = {"kind": "recorded-demonstrations", "trials": ids, "demos": len(demos),
                   "samples": int(sum(len(us) for _, us in demos)), "fit": f"ExpertModel.fit ({method})"}
    default_K = ExpertModel.default(plant).K
    d["diagnostics"] = {**d.get("diagnostics", {}),
                        "gain_difference_to_default": float(np.linalg.norm(model.K - default_K) /
                                                            np.linalg.norm(default_K))}
    return store.add_expert_model(study_id, d)

"""Pure planning: protocols, condition orders, per-trial seeds and x0, arbiters, the expert.

No I/O and no clock; the store and the session call these. The study-manager issue will
replace :func:`assign_order` (counterbalancing) without touching the session.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.arbiter import HybridSharedController, Manual, MaxwellsDemon
from core.expert import ExpertModel
from core.humans import simulated_expert
from core.plant import PlanarQuadrotor

CONDITIONS = ("manual", "mda", "hybrid")
ROLES = ("novice", "expert", "pilot")
PROTOCOL_KEYS = {"conditions", "trials_per_block", "T", "countdown", "expert_trials", "mda_rule",
                 "hybrid_preset", "order"}
ORDERS = ("random-blocks",)


def default_protocol(trials_per_block: int = 10, T: int = 300, countdown: float = 3.0) -> dict:
    """The paper's study: three condition blocks of 10 trials, T = 300 steps."""
    return {"conditions": list(CONDITIONS), "trials_per_block": trials_per_block, "T": T,
            "countdown": countdown, "expert_trials": trials_per_block, "mda_rule": "half-plane",
            "hybrid_preset": "default", "order": "random-blocks"}


def validate_protocol(protocol: dict) -> dict:
    """A complete protocol (defaults filled in) or ValueError saying what is wrong."""
    if not isinstance(protocol, dict):
        raise ValueError(f"protocol must be a JSON object, found {type(protocol).__name__}")
    unknown = sorted(set(protocol) - PROTOCOL_KEYS)
    if unknown:
        raise ValueError(f"unknown protocol key(s) {unknown}; known: {sorted(PROTOCOL_KEYS)}")
    p = {**default_protocol(), **protocol}
    conds = p["conditions"]
    if not isinstance(conds, list) or not conds or any(c not in CONDITIONS for c in conds) or len(set(conds)) != len(conds):
        raise ValueError(f"conditions must be a non-empty list of distinct names from {list(CONDITIONS)}, found {conds!r}")
    for key in ("trials_per_block", "T", "expert_trials"):
        if not isinstance(p[key], int) or isinstance(p[key], bool) or p[key] < 1:
            raise ValueError(f"{key} must be a positive integer, found {p[key]!r}")
    if not isinstance(p["countdown"], (int, float)) or not 0 <= p["countdown"] <= 30:
        raise ValueError(f"countdown must be a number of seconds in [0, 30], found {p['countdown']!r}")
    if p["mda_rule"] not in MaxwellsDemon.RULES:
        raise ValueError(f"mda_rule must be one of {MaxwellsDemon.RULES}, found {p['mda_rule']!r}")
    if p["order"] not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, found {p['order']!r}")
    return p


def derive_seed(*parts: int) -> int:
    """A 63-bit seed from integers, stable across runs and platforms."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(2, np.uint64)[0] >> np.uint64(1))


def assign_order(protocol: dict, enrollment_index: int, study_seed: int) -> tuple[list[str], int]:
    """The paper's ordering: the condition blocks in a seeded random order.

    Returns ``(order, participant_seed)``; the seed also drives the participant's x0.
    """
    seed = derive_seed(study_seed, enrollment_index)
    rng = np.random.default_rng(seed)
    conds = list(protocol["conditions"])
    return [conds[i] for i in rng.permutation(len(conds))], seed


@dataclass(frozen=True)
class PlannedTrial:
    index: int  # 0-based over the whole protocol
    block: int
    condition: str
    seed: int
    x0: tuple[float, ...]


def participant_plan(plant: PlanarQuadrotor, protocol: dict, participant: dict) -> list[PlannedTrial]:
    """Every trial of a participant: condition from the order, x0 from a per-trial seed."""
    if participant["role"] == "expert":
        blocks = [("manual", protocol["expert_trials"])]
    else:
        blocks = [(c, protocol["trials_per_block"]) for c in participant["condition_order"]]
    plan, i = [], 0
    for b, (cond, n) in enumerate(blocks):
        for _ in range(n):
            seed = derive_seed(participant["seed"], i)
            x0 = plant.sample_initial_state(np.random.default_rng(seed))
            plan.append(PlannedTrial(i, b, cond, seed, tuple(float(v) for v in x0)))
            i += 1
    return plan


def make_arbiter(condition: str, plant: PlanarQuadrotor, expert: ExpertModel, protocol: dict):
    if condition == "manual":
        return Manual(plant)
    if condition == "mda":
        return MaxwellsDemon(plant, expert, rule=protocol["mda_rule"])
    if condition == "hybrid":
        return HybridSharedController(plant, expert, preset=protocol["hybrid_preset"])
    raise ValueError(f"unknown condition {condition!r}; choose one of {CONDITIONS}")


def expert_demonstrations(plant: PlanarQuadrotor, n: int, seed: int, T: int = 300):
    """``n`` seeded simulated-expert landings, cut before touchdown (``ExpertModel.fit`` input)."""
    rng = np.random.default_rng(seed)
    teacher = ExpertModel.default(plant)
    demos = []
    for _ in range(n):
        x = plant.sample_initial_state(rng)
        human = simulated_expert(plant, teacher.K, rng)
        human.reset(x)
        xs, us = [x], []
        for _ in range(T):
            res = plant.step(x, human.act(x))
            if res.touchdown is not None:
                break
            xs.append(res.x)
            us.append(res.u)
            x = res.x
        demos.append((np.array(xs), np.array(us)))
    return demos


def fit_default_expert(plant: PlanarQuadrotor, n: int, seed: int) -> dict:
    """The shipped expert model as stored JSON (with how it was obtained)."""
    model = ExpertModel.fit(plant, expert_demonstrations(plant, n, seed))
    d = model.to_dict()
    d["source"] = {"kind": "simulated-expert", "demos": n, "seed": seed, "fit": "ExpertModel.fit"}
    return d

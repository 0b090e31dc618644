"""Pure planning: protocols, a participant's trials (condition, seed, x0), arbiters, the default expert.

No I/O and no clock (the shipped expert fit is read from its file); the server's sessions and
the offline simulation call these. The protocol is one representation,
:class:`studies.protocol.Protocol` (stored as its ``to_dict()`` JSON); counterbalancing and
trial sequences come from :mod:`studies.ordering`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.expert import ExpertModel
from core.humans import simulated_expert
from core.plant import PlanarQuadrotor, PlantParams
from . import conditions, ordering
from .protocol import Protocol, coerce, load

#: Demonstrations and seed of the shipped default expert model (``hsc serve``'s and ``hsc simulate``'s).
DEFAULT_EXPERT_DEMOS = 10
DEFAULT_EXPERT_SEED = 20240601


def default_protocol(trials_per_condition: int | None = None, trial_steps: int | None = None,
                     countdown: float | None = None, **overrides) -> dict:
    """The paper's study (``studies/paper.toml``) with overrides (None: the file's value), in its
    stored dict form: the one default protocol (``hsc serve``'s default study reads it too)."""
    ov = {"trials_per_condition": trials_per_condition, "trial_steps": trial_steps, "countdown": countdown,
          **overrides}
    return load().with_overrides({k: v for k, v in ov.items() if v is not None}).to_dict()


def validate_protocol(protocol: Mapping | None, base: str | Mapping = "paper", directory: Path | None = None) -> dict:
    """The protocol ``base`` (a file of ``directory``, default the shipped ones, or a stored
    protocol: a study's, copied) with ``protocol``'s overrides, validated, as a stored dict.

    Raises :class:`studies.protocol.ProtocolError` (a ValueError) naming the bad key or value.
    """
    start = coerce(base) if isinstance(base, Mapping) else load(base, directory)
    return start.with_overrides(protocol or {}).to_dict()


def keyboard_levelled(protocol: Mapping | Protocol, role: str) -> bool:
    """Whether a released keyboard is levelled for a participant of ``role`` (the protocol's
    ``keyboard_levelling``; never for an expert: their demonstrations are their own)."""
    return coerce(protocol).keyboard_levelling and role != "expert"


def task_description(plant: PlanarQuadrotor, protocol: Mapping | Protocol, role: str = "novice") -> dict:
    """What the participant page tells about the task (``hello.task``, docs/protocol.md).

    The touchdown thresholds are the plant's (px, px/s, rad), with the scale that makes them
    plain units on the page (``px_per_m``: the plant's g is 9.81 m/s^2); the plant's gains let
    the instruction screen animate the real dynamics; ``x_bounds`` are the walls (px; the HUD
    names a wall contact), ``y_bounds`` the ground and the ceiling (px): with ``pad_half_width``
    the field the page draws; ``invert_x`` is the study's mapping and ``keyboard_levelling``
    whether a released keyboard is levelled for this ``role`` (:func:`keyboard_levelled`).
    """
    p, proto = plant.params, coerce(protocol)
    return {"px_per_m": p.g / 9.81, "pad_half_width": p.pad_half_width, "x_bounds": list(p.x_bounds),
            "y_bounds": list(p.y_bounds), "soft_landing_speed": p.soft_landing_speed,
            "max_landing_speed": p.max_landing_speed,
            "max_landing_tilt": p.max_landing_tilt, "g": p.g, "a_y": p.a_y, "b_psi": p.b_psi, "dt": plant.dt,
            "trial_seconds": proto.trial_steps * plant.dt, "practice_trials": proto.practice_trials,
            "invert_x": proto.invert_x, "keyboard_levelling": keyboard_levelled(proto, role)}


@dataclass(frozen=True)
class PlannedTrial:
    index: int  # 0-based over the whole protocol
    block: int  # block position; -1 for practice
    condition: str
    seed: int
    x0: tuple[float, ...]


def participant_plan(plant: PlanarQuadrotor, protocol: Mapping | Protocol, participant: dict) -> list[PlannedTrial]:
    """Every trial of a participant: condition from the order, x0 from a per-trial seed."""
    proto = coerce(protocol)
    slots = ordering.trial_sequence(proto, participant["condition_order"], participant["seed"],
                                    role=participant["role"])
    plan = []
    for s in slots:
        x0 = plant.sample_initial_state(np.random.default_rng(s.seed))
        plan.append(PlannedTrial(s.index, s.block, s.condition, s.seed, tuple(float(v) for v in x0)))
    return plan


def make_arbiter(condition: str, plant: PlanarQuadrotor, expert: ExpertModel, protocol: Mapping | Protocol):
    """The arbiter of ``condition`` (:mod:`studies.conditions`) with the protocol's parameters, or
    the condition's defaults where the protocol does not list it (practice; an expert's
    demonstrations, which fly ``manual`` whatever the protocol's conditions)."""
    proto = coerce(protocol)
    params = proto.condition(condition).params if condition in proto.condition_names else {}
    return conditions.build_arbiter(condition, plant, expert, params)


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


#: The default expert model fitted once (``fit_default_expert(PlanarQuadrotor(), DEFAULT_EXPERT_DEMOS,
#: DEFAULT_EXPERT_SEED)``) and shipped, so that starting a server or a simulation does not refit
#: it (~0.5 s); tests/studies/test_plan.py refits it and fails if the file is stale.
SHIPPED_EXPERT = Path(__file__).resolve().parent / "default_expert.json"


def expert_source(n: int, seed: int) -> dict:
    """How a default expert fit was obtained (stored with it; the shipped file is read only when it matches)."""
    return {"kind": "simulated-expert", "demos": n, "seed": seed, "fit": "ExpertModel.fit"}


def fit_default_expert(plant: PlanarQuadrotor, n: int, seed: int, use_shipped: bool = True) -> dict:
    """The shipped expert model as stored JSON (with how it was obtained).

    Fitted from ``n`` seeded simulated-expert demonstrations; the fit of the default plant with
    :data:`DEFAULT_EXPERT_DEMOS` and :data:`DEFAULT_EXPERT_SEED` is read from
    :data:`SHIPPED_EXPERT` unless ``use_shipped`` is false.
    """
    source = expert_source(n, seed)
    if use_shipped and plant.params == PlantParams() and SHIPPED_EXPERT.is_file():
        shipped = json.loads(SHIPPED_EXPERT.read_text())
        if shipped.get("source") == source:
            return shipped
    model = ExpertModel.fit(plant, expert_demonstrations(plant, n, seed))
    d = model.to_dict()
    d["source"] = source
    return d


def write_shipped_expert() -> Path:
    """Refit the default expert and write :data:`SHIPPED_EXPERT` (after a change to the fit)."""
    d = fit_default_expert(PlanarQuadrotor(), DEFAULT_EXPERT_DEMOS, DEFAULT_EXPERT_SEED, use_shipped=False)
    SHIPPED_EXPERT.write_text(json.dumps(d, indent=1) + "\n")
    return SHIPPED_EXPERT

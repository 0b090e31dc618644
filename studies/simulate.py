"""Offline simulated study: the whole protocol with simulated participants, far faster than real time.

Same code path as a live session, minus the clock and the socket: enrollment through
``Store.enroll_participant`` (same counterbalancing transaction), the trial plan from
``server.plan.participant_plan``, arbiters from ``server.plan.make_arbiter``, each trial a
``core.trial.TrialRun``; trials, metrics and every tick are written to the same tables
(ticks in one batch per trial). Participants are ``core.humans.SimulatedNovice`` of graded
skill (evenly spread over ``skill_range``) who learn across trials.
"""

from __future__ import annotations

import math
import secrets
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor
from core.trial import TrialRun, expert_reference
from server import plan
from server.runtime import expert_label
from server.states import TrialStatus
from server.store import Store

from .ordering import derive_seed
from .protocol import Protocol

#: Demonstrations and seed of the shipped default expert model (= ``hsc serve``'s defaults).
DEFAULT_EXPERT_DEMOS = 10
DEFAULT_EXPERT_SEED = 20240601
HUMAN_STREAM = 0x48554D  # seed stream of the simulated humans


@dataclass
class SimulationResult:
    study: dict
    participants: int
    trials: int
    ticks: int
    wall_s: float  # wall-clock time of the simulation
    simulated_s: float  # trial time simulated (ticks x dt)
    step_s: float  # time spent stepping trials (arbiter + plant), excluding storage

    @property
    def speedup(self) -> float:
        return self.simulated_s / self.wall_s if self.wall_s > 0 else math.inf


def skills(n: int, skill_range: tuple[float, float] = (0.0, 0.9)) -> list[float]:
    """``n`` initial skills evenly spread over ``skill_range`` (inclusive)."""
    lo, hi = skill_range
    if not 0 <= lo <= hi <= 1:
        raise ValueError(f"skill_range must satisfy 0 <= lo <= hi <= 1, found {skill_range}")
    return [float(s) for s in np.linspace(lo, hi, n)] if n > 1 else [float(lo)]


def text_progress(stream=sys.stderr) -> Callable[[int, int, str], None]:
    """A plain-text progress bar on ``stream`` (carriage-return updated)."""
    t0 = time.perf_counter()
    shown = [-1]

    def show(done: int, total: int, label: str) -> None:
        frac = done / total if total else 1.0
        if int(100 * frac) == shown[0] and done < total:
            return  # at most one update per percent
        shown[0] = int(100 * frac)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        end = "\n" if done >= total else ""
        stream.write(f"\rsimulate [{bar}] {done}/{total} trials {frac:4.0%} {label} "
                     f"({time.perf_counter() - t0:.1f} s){end}")
        stream.flush()
    return show


def simulate_study(store: Store, protocol: Protocol, participants: int = 6, seed: int = 0,
                   name: str | None = None, skill_range: tuple[float, float] = (0.0, 0.9),
                   learning: float = 0.003, expert: dict | None = None,
                   progress: Callable[[int, int, str], None] | None = None) -> SimulationResult:
    """Create a study in ``store`` and run ``participants`` simulated novices through it."""
    if participants < 1:
        raise ValueError(f"participants must be >= 1, found {participants}")
    t_wall = time.perf_counter()
    plant = PlanarQuadrotor()
    if expert is None:
        expert = plan.fit_default_expert(plant, DEFAULT_EXPERT_DEMOS, DEFAULT_EXPERT_SEED)
    model = ExpertModel.from_dict(plant, expert)
    K_true = ExpertModel.default(plant).K  # the simulated world's expert (the humans' target)
    name = name or f"simulated-{protocol.name}-seed{seed}"
    study = store.create_study(name, protocol.to_dict(), seed=seed, expert=expert)
    label = expert_label(store, study["id"], model)
    people = [store.enroll_participant(study["id"], f"sim-{secrets.token_urlsafe(12)}", plan.assign_order)
              for _ in range(participants)]
    plans = [plan.participant_plan(plant, protocol, p) for p in people]
    total = sum(len(pl) for pl in plans)
    done = n_ticks = 0
    step_s = 0.0
    for i, (p, pl, skill) in enumerate(zip(people, plans, skills(participants, skill_range))):
        human = SimulatedNovice(plant, K_true, skill, np.random.default_rng(derive_seed(seed, HUMAN_STREAM, i)),
                                learning=learning)
        for pt in pl:
            row = store.create_trial(p["id"], pt.index, pt.block, pt.condition, list(pt.x0), pt.seed,
                                     protocol.trial_steps, plant.dt)
            t0 = time.perf_counter()
            x0 = np.array(pt.x0)
            run = TrialRun(plant, plan.make_arbiter(pt.condition, plant, model, protocol), x0, protocol.trial_steps)
            human.reset(x0)
            tid, rows = row["id"], []
            skill_now = human.skill
            while not run.done:
                rec = run.step(human.act(run.x))
                rows.append((tid, rec.k, rec.k * plant.dt, 0.0, *rec.x.tolist(), *rec.x_next.tolist(),
                             *rec.u_h.tolist(), *rec.u_a.tolist(), *rec.u.tolist(), rec.theta, rec.mode, 0))
            human.end_trial()
            ref = expert_reference(plant, model, x0, protocol.trial_steps)
            metrics = run.summary(model, ref).to_record()
            step_s += time.perf_counter() - t0
            metrics.update(stale_ticks=0, simulated=True, skill=skill_now, expert_model=label)
            with store.tx() as c:
                store.transition_trial(tid, TrialStatus.RUNNING, conn=c)
                store.insert_ticks(rows, conn=c)
                store.transition_trial(tid, TrialStatus.COMPLETED, reason="touchdown" if run.touchdown else "time",
                                       metrics=metrics, conn=c)
            n_ticks += len(rows)
            done += 1
            if progress:
                progress(done, total, f"P{i + 1}/{participants} skill {skill_now:.2f}")
    return SimulationResult(store.get_study(study["id"]), participants, done, n_ticks,
                            time.perf_counter() - t_wall, n_ticks * plant.dt, step_s)

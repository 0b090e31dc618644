"""Offline simulated study: the whole protocol with simulated participants, far faster than real time.

Same code path as a live session, minus the clock and the socket: enrollment through
``studies.enrollment.enroll`` (the same counterbalancing transaction), the trial plan from
``studies.plan.participant_plan``, arbiters from ``studies.plan.make_arbiter``, each trial a
``core.trial.TrialRun``, and every trial of every participant stepped together through the
server's batched path (``core.batch.step_many``: arbiters sharing a batch key decide in stacked
arrays). That is possible offline because a simulated person's skill at their j-th trial is
known in advance (:func:`core.novices.skill_after`) and each trial has its own seeded random
stream, so the trials do not depend on one another. Trials, metrics and every tick are
written to the same tables as a live session's (the ticks of a trial in one block).

Participants: :func:`core.novices.mixed_population` (``population="mixed"``, the default:
novices who come down too fast, over-steer, have gain shapes of their own, over-react, and the
original family), or the original family alone (``population="scaled"``); skills evenly spread over
``skill_range``, closing ``learning`` of their gap after each trial. ``transport``: an online
path's round trip (s), added to every human's reaction delay (:func:`core.motor.delay_steps`)
and stored as the ticks' ``rtt_ms`` (``hsc simulate --rtt-ms``, :mod:`studies.rtt_sweep`).
"""

from __future__ import annotations

import math
import secrets
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core.batch import step_many
from core.expert import ExpertModel
from core.humans import SimulatedHumans
from core.novices import NoviceProfile, mixed_population, skill_after
from core.plant import PlanarQuadrotor
from core.trial import TrialRun, reference_costs, trial_metrics
from records import ticks
from records.status import TrialStatus
from records.store import Store

from . import plan
from .enrollment import enroll
from .ordering import derive_seed
from .protocol import Protocol
from .study import expert_label

HUMAN_STREAM = 0x48554D  # seed stream of the simulated humans
POPULATION_STREAM = 0x504F50  # seed stream of the population's profiles
POPULATIONS = ("mixed", "scaled")
#: Trials stepped together at most (memory: about 60 kB of ticks per trial in flight).
WAVE = 1024


@dataclass
class SimulationResult:
    study: dict
    participants: int
    trials: int
    ticks: int
    wall_s: float  # wall-clock time of the simulation
    simulated_s: float  # trial time simulated (ticks x dt)
    step_s: float  # time spent stepping trials (humans, arbiters, plant), excluding storage

    @property
    def speedup(self) -> float:
        return self.simulated_s / self.wall_s if self.wall_s > 0 else math.inf


def skills(n: int, skill_range: tuple[float, float] = (0.0, 0.6)) -> list[float]:
    """``n`` initial skills evenly spread over ``skill_range`` (inclusive)."""
    lo, hi = skill_range
    if not 0 <= lo <= hi <= 1:
        raise ValueError(f"skill_range must satisfy 0 <= lo <= hi <= 1, found {skill_range}")
    return [float(s) for s in np.linspace(lo, hi, n)] if n > 1 else [float(lo)]


def population(n: int, kind: str, seed: int) -> list[NoviceProfile]:
    """The simulated participants' profiles: ``"mixed"`` (seeded) or ``"scaled"`` (the original family)."""
    if kind not in POPULATIONS:
        raise ValueError(f"unknown population {kind!r}; choose one of {list(POPULATIONS)}")
    if kind == "scaled":
        return [NoviceProfile() for _ in range(n)]
    return mixed_population(n, np.random.default_rng(derive_seed(seed, POPULATION_STREAM)))


#: ``progress(trials_done, trials_total, participant, participant_done)``: called after each
#: stored trial; ``participant`` is the 0-based position of the trial's participant and
#: ``participant_done`` says that this was their last trial.
Progress = Callable[[int, int, int, bool], None]


def text_progress(stream=sys.stderr, participants: int | None = None) -> Progress:
    """Progress on ``stream``: a bar updated in place on a terminal (at most once per percent),
    otherwise one line per participant whose trials are all stored (a pipe or a log file)."""
    t0 = time.perf_counter()
    shown = [-1]
    tty = hasattr(stream, "isatty") and stream.isatty()

    def show(done: int, total: int, participant: int, participant_done: bool) -> None:
        if not tty:
            if participant_done:
                of = f"/{participants}" if participants else ""
                stream.write(f"simulate: participant {participant + 1}{of} done ({done}/{total} trials, "
                             f"{time.perf_counter() - t0:.1f} s)\n")
                stream.flush()
            return
        frac = done / total if total else 1.0
        if int(100 * frac) == shown[0] and done < total:
            return
        shown[0] = int(100 * frac)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        end = "\n" if done >= total else ""
        stream.write(f"\rsimulate [{bar}] {done}/{total} trials {frac:4.0%} ({time.perf_counter() - t0:.1f} s){end}")
        stream.flush()
    return show


@dataclass
class _PlannedRun:
    """One trial to simulate: who, which planned trial, the stored row, the human's skill then."""

    participant: int  # position in the study's enrollment
    participant_id: int
    trial: plan.PlannedTrial
    trial_id: int
    skill: float
    profile: NoviceProfile


def simulate_study(store: Store, protocol: Protocol, participants: int = 6, seed: int = 0,
                   name: str | None = None, skill_range: tuple[float, float] = (0.0, 0.6),
                   learning: float = 0.003, expert: dict | None = None,
                   progress: Progress | None = None,
                   population_kind: str = "mixed", transport: float = 0.0) -> SimulationResult:
    """Create a study in ``store`` and run ``participants`` simulated novices through it
    (behind a path of round trip ``transport`` s)."""
    if participants < 1:
        raise ValueError(f"participants must be >= 1, found {participants}")
    if not 0.0 <= learning < 1.0:
        raise ValueError(f"learning must be in [0, 1), found {learning}")
    initial_skills = skills(participants, skill_range)  # validated before anything is stored
    t_wall = time.perf_counter()
    plant = PlanarQuadrotor()
    if expert is None:
        expert = plan.fit_default_expert(plant, plan.DEFAULT_EXPERT_DEMOS, plan.DEFAULT_EXPERT_SEED)
    model = ExpertModel.from_dict(plant, expert)
    K_true = ExpertModel.default(plant).K  # the simulated world's expert (the humans' target)
    profiles = population(participants, population_kind, seed)
    name = name or f"simulated-{protocol.name}-seed{seed}"
    study = store.create_study(name, protocol.to_dict(), seed=seed, expert=expert)
    label = expert_label(store, study["id"], model)
    people = [enroll(store, study["id"], f"sim-{secrets.token_urlsafe(12)}") for _ in range(participants)]
    planned: list[_PlannedRun] = []
    with store.tx() as c:
        for i, (p, s0) in enumerate(zip(people, initial_skills)):
            for j, pt in enumerate(plan.participant_plan(plant, protocol, p)):
                row = store.create_trial(p["id"], pt.index, pt.block, pt.condition, list(pt.x0), pt.seed,
                                         protocol.trial_steps, plant.dt, conn=c)
                planned.append(_PlannedRun(i, p["id"], pt, row["id"], skill_after(s0, learning, j), profiles[i]))
    n_ticks = 0
    step_s = 0.0
    last_trial = {w.participant: i for i, w in enumerate(planned)}
    counter = iter(range(1, len(planned) + 1))

    def stored(i: int) -> None:
        if progress:
            w = planned[i]
            progress(next(counter), len(planned), w.participant, last_trial[w.participant] == i)

    for start in range(0, len(planned), WAVE):
        n, t_step = _simulate_wave(store, plant, model, K_true, protocol, planned[start:start + WAVE], seed, label,
                                   lambda j: stored(start + j), transport)
        n_ticks += n
        step_s += t_step
    done = len(planned)
    return SimulationResult(store.get_study(study["id"]), participants, done, n_ticks,
                            time.perf_counter() - t_wall, n_ticks * plant.dt, step_s)


def _simulate_wave(store: Store, plant: PlanarQuadrotor, model: ExpertModel, K_true: np.ndarray,
                   protocol: Protocol, wave: list[_PlannedRun], seed: int, label: str,
                   stored: Callable[[int], None], transport: float = 0.0) -> tuple[int, float]:
    """Step the trials of ``wave`` together to their ends and store them; (ticks, stepping seconds)."""
    t0 = time.perf_counter()
    T = protocol.trial_steps
    x0s = np.array([w.trial.x0 for w in wave])
    runs = [TrialRun(plant, plan.make_arbiter(w.trial.condition, plant, model, protocol), x0, T)
            for w, x0 in zip(wave, x0s)]
    humans = SimulatedHumans(
        plant, np.array([w.profile.gain(K_true, w.skill) for w in wave]),
        [np.random.default_rng(derive_seed(seed, HUMAN_STREAM, w.participant, w.trial.index)) for w in wave],
        [w.profile.delay for w in wave], [w.profile.tremor_std for w in wave],
        [w.profile.tremor_corr for w in wave], x0s, T, transport=transport)
    rows = np.empty((len(wave), T, ticks.WIDTH), dtype=ticks.DTYPE)
    active, X = np.arange(len(wave)), x0s
    while active.size:
        live = [runs[s] for s in active]
        rec = step_many(live, humans.act(X, active))
        rows[active, rec.k] = ticks.encode_batch(rec, rec.k * plant.dt, 0.0, 0.0, rtt_ms=transport * 1e3)
        going = np.array([not r.done for r in live])
        active, X = active[going], rec.x_next[going]
    costs = reference_costs(plant, model, x0s, T)  # J_ratio's denominators, as a live session's
    summaries = [trial_metrics(run, model, c, stale_ticks=0, expert_model=label) for run, c in zip(runs, costs)]
    step_s = time.perf_counter() - t0
    total = 0
    for j, (w, run, table, metrics) in enumerate(zip(wave, runs, rows, summaries)):
        metrics.update(simulated=True, skill=w.skill, human=w.profile.kind, transport_ms=transport * 1e3)
        with store.tx() as c:
            store.transition_trial(w.trial_id, TrialStatus.RUNNING, conn=c)
            refused = store.insert_tick_bytes([(w.trial_id, w.participant_id, 0, run.k, table[:run.k].tobytes())], conn=c)
            if refused:
                raise RuntimeError(f"the store refused the ticks of simulated trial {w.trial_id}")
            store.transition_trial(w.trial_id, TrialStatus.COMPLETED, reason="touchdown" if run.touchdown else "time",
                                   metrics=metrics, conn=c)
        total += run.k
        stored(j)
    return total, step_s

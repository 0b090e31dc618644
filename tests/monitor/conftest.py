"""Fixtures: a real SQLite store holding trials played by simulated novices through
``core.trial.TrialRun``, written with the store's public API (as the session does), and a
running :class:`server.monitor.Monitor`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from core.expert import ExpertModel
from core.humans import SimulatedNovice
from core.plant import PlanarQuadrotor
from core.trial import TrialRun
from studies import conditions, plan
from server.monitor.live import Monitor
from records import ticks
from records.status import TrialStatus
from records.store import Store
from studies.enrollment import enroll

from monitor_helpers import SEED

LATER = (float("nan"),) * (len(ticks.COLUMNS) - 25)  # the fields after the first 25 columns: not recorded here


@dataclass
class StoredTrial:
    trial: dict
    run: TrialRun  # the run that produced the stored ticks (independent reference)


def play_and_store(store: Store, participant: dict, idx: int, condition: str, plant: PlanarQuadrotor,
                   expert: ExpertModel, protocol: dict, rng: np.random.Generator, T: int = 300) -> StoredTrial:
    x0 = plant.sample_initial_state(rng)
    row = store.create_trial(participant["id"], idx, block=0, condition=condition, x0=list(x0),
                             seed=SEED + idx, T=T, dt=plant.dt)
    store.transition_trial(row["id"], TrialStatus.RUNNING)
    run = TrialRun(plant, plan.make_arbiter(condition, plant, expert, protocol), x0, T)
    human = SimulatedNovice(plant, expert.K, 0.5, rng)
    human.reset(x0)
    rows = []
    while not run.done:
        rec = run.step(human.act(run.x))
        rows.append((row["id"], rec.k, rec.k * plant.dt, 0.0, *rec.x.tolist(), *rec.x_next.tolist(),
                     *rec.u_h.tolist(), *rec.u_a.tolist(), *rec.u.tolist(), rec.theta, rec.mode, 0,
                     *LATER))
    with store.tx() as c:
        store.insert_ticks(rows, conn=c)
    store.transition_trial(row["id"], TrialStatus.COMPLETED, reason="touchdown" if run.touchdown else "time",
                           metrics=run.summary(expert).to_dict())
    return StoredTrial(store.get_trial(row["id"]), run)


@pytest.fixture(scope="session")
def study_store(tmp_path_factory):
    """A store with one study (expert stored) and a participant with a trial per condition."""
    store = Store(tmp_path_factory.mktemp("monitor") / "hsc.sqlite3")
    plant = PlanarQuadrotor()
    expert = ExpertModel.default(plant)
    protocol = plan.default_protocol(trials_per_condition=1, trial_steps=300, countdown=0.0)
    study = store.create_study("monitor-test", protocol, seed=SEED, expert=expert.to_dict())
    participant = enroll(store, study["id"], "tok-monitor-1")
    rng = np.random.default_rng(SEED)
    trials = [play_and_store(store, participant, i, c, plant, expert, protocol, rng)
              for i, c in enumerate(conditions.names())]
    yield store, study, trials
    store.close()


@pytest.fixture()
def monitor(study_store):
    store, _, _ = study_store
    m = Monitor(store).start()
    yield m
    m.stop()

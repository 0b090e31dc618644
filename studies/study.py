"""A stored study as the sessions run it: its protocol, plant and expert model, loaded once.

:func:`load_study` is what a live session (through the server's cache) and a replay need;
:func:`study_expert` is the one place a study's stored expert model becomes an
:class:`core.expert.ExpertModel` (the shipped default when the study has none), and
:func:`expert_label` its provenance, stored with every trial.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from records.store import Store

from .protocol import Protocol, coerce


@dataclass(frozen=True)
class LoadedStudy:
    """What a session needs of a study: protocol, plant and expert model (fixed once participants run)."""

    id: int
    name: str
    protocol: Protocol
    plant: PlanarQuadrotor
    expert: ExpertModel
    expert_label: str = ""  # which model: "v<version>:<digest>", stored with every trial


def study_expert(study: dict, plant: PlanarQuadrotor) -> ExpertModel:
    """The expert model of a stored study row, or the shipped default when the study has none."""
    return ExpertModel.from_dict(plant, study["expert"]) if study.get("expert") else ExpertModel.default(plant)


def expert_label(store: Store, study_id: int, expert: ExpertModel) -> str:
    """Provenance of a study's current expert model, stored in each trial's metrics.

    ``v0`` is the model the study was created with (the shipped default fit unless given);
    ``vN`` the N-th fitted version (``expert_models``). The digest is of the gain K, so two
    trials with the same digest were assisted by the same automation.
    """
    versions = store.list_expert_models(study_id)
    version = versions[-1]["version"] if versions else 0
    digest = hashlib.sha256(json.dumps(np.round(expert.K, 12).tolist()).encode()).hexdigest()[:12]
    return f"v{version}:{digest}"


def load_study(store: Store, study_id: int) -> LoadedStudy:
    """The study as stored now (raises ``records.rows.NotFound`` for an unknown id)."""
    row = store.get_study(study_id)
    plant = PlanarQuadrotor()
    expert = study_expert(row, plant)
    return LoadedStudy(row["id"], row["name"], coerce(row["protocol"]), plant, expert,
                       expert_label(store, row["id"], expert))

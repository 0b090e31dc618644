"""The studies a running platform serves: the default study, new studies, the loaded-study cache,
the public links and the participants' URLs.

Mixed into :class:`server.runtime.Runtime` (its ``store`` and ``settings``). A loaded study
(:class:`studies.study.LoadedStudy`: plant, protocol, expert) is cached per process; the
protocol and the expert are fixed once participants run, and :meth:`StudyCatalogue.forget_study`
drops a study whose expert model changed.
"""

from __future__ import annotations

import logging
import secrets

from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from studies import plan
from studies import protocol as protocols
from studies.study import LoadedStudy, load_study

log = logging.getLogger("hsc")
DEFAULT_STUDY_NAME = "paper-2022"


class StudyCatalogue:
    """Mixed in: the runtime's ``store``, ``settings``, ``default_study_id`` and ``_studies`` (the cache)."""

    def _ensure_default_study(self) -> int:
        found = self.store.default_study()
        if found:
            return found["id"]
        s = self.settings
        plant = PlanarQuadrotor()
        protocol = plan.default_protocol(s.trials_per_condition, s.trial_steps, s.countdown,
                                         expert_trials=s.expert_trials)
        expert = plan.fit_default_expert(plant, s.expert_demos, s.expert_seed)
        study = self.store.create_study(DEFAULT_STUDY_NAME, protocol, seed=s.expert_seed,
                                        expert=expert, is_default=True)
        log.info("created the default study %s (id %d)", study["name"], study["id"])
        return study["id"]

    def study(self, study_id: int) -> LoadedStudy:
        """The loaded study (cached; the protocol and expert are fixed once participants run)."""
        rt = self._studies.get(study_id)
        if rt is None:
            rt = self._studies[study_id] = load_study(self.store, study_id)
        return rt

    def forget_study(self, study_id: int) -> None:
        """Drop the cached study (after its expert model changed): new sessions reload it."""
        self._studies.pop(study_id, None)

    def create_study(self, name: str, protocol: dict, seed: int | None = None, expert: dict | None = None,
                     base: str | dict = protocols.DEFAULT_PROTOCOL) -> dict:
        """A study from the shipped protocol ``base`` (or a .toml path, or a stored protocol: a copy)
        with ``protocol`` overrides."""
        protocol = plan.validate_protocol(protocol, base, self.settings.protocols_dir)
        if expert is None:  # reuse the default study's fitted expert
            expert = self.store.get_study(self.default_study_id)["expert"]
        else:
            ExpertModel.from_dict(PlanarQuadrotor(), expert)  # validate before storing
        seed = secrets.randbits(62) if seed is None else seed
        return self.store.create_study(name, protocol, seed=seed, expert=expert)

    def protocol_names(self) -> list[str]:
        return protocols.available(self.settings.protocols_dir)

    def set_link(self, study_id: int, is_open: bool) -> dict:
        """Open or close the study's public link (its slug is made the first time, then kept)."""
        return self.store.set_link(study_id, secrets.token_urlsafe(9), is_open)

    def link_url(self, slug: str | None, base: str | None = None) -> str | None:
        return None if slug is None else f"{(base or self.settings.base_url).rstrip('/')}/s/{slug}"

    def participant_url(self, token: str, base: str | None = None) -> str:
        return f"{(base or self.settings.base_url).rstrip('/')}/p/{token}"

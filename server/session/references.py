"""The J_ratio denominator of a session's trials, computed ahead in stacked chunks.

Each trial's metrics divide its cost by the expert's from the same x0 (``J_e(D_e)``,
:func:`core.trial.reference_costs`). Computed one trial at a time when the trial is announced,
that is ~1.2 ms on the event loop per trial start; computed for the next :data:`CHUNK`
planned trials in one stacked call it is ~2.4 ms once per :data:`CHUNK` trials (0.24 ms a
trial). Only the costs are kept (a float a trial), not the trajectories.
"""

from __future__ import annotations

from core.trial import reference_costs
from studies import plan

#: Planned trials whose expert references are computed together.
CHUNK = 10


class ReferenceCosts:
    """``cost(pt)``: J_e(D_e) of planned trial ``pt`` of ``trials`` (the participant's plan, in order)."""

    def __init__(self, study, trials: list[plan.PlannedTrial]) -> None:
        self.study, self.trials = study, trials
        self._ahead: dict[int, float] = {}  # planned index -> cost, for the trials of the last chunk

    def cost(self, pt: plan.PlannedTrial) -> float:
        found = self._ahead.get(pt.index)
        if found is None:
            at = next((i for i, t in enumerate(self.trials) if t.index == pt.index), None)
            chunk = [pt] if at is None else self.trials[at:at + CHUNK]
            st = self.study
            costs = reference_costs(st.plant, st.expert, [t.x0 for t in chunk], st.protocol.trial_steps)
            self._ahead = {t.index: float(c) for t, c in zip(chunk, costs)}
            found = self._ahead[pt.index]
        return found

"""What a participant does next: a trial, a questionnaire, or nothing (the end). Pure.

A participant's steps are the planned trials in order (:func:`studies.plan.participant_plan`)
with the protocol's questionnaires placed among them: each ``after = "block"`` questionnaire
once a scored block's trials are all completed (practice and expert demonstrations get none;
with interleaved ordering a block is a round), each ``after = "end"`` one after the last trial;
for novices and pilots (``ordering.FLOW_ROLES``), not experts.
Resuming is the same rule: the first step not yet done.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from records.status import Role

from .ordering import FLOW_ROLES
from .pages import Pages, Questionnaire
from .plan import PlannedTrial

#: The ``block`` of an answer to an ``after = "end"`` questionnaire.
END_BLOCK = -1


@dataclass(frozen=True)
class Ask:
    """A questionnaire to answer now, about ``block`` (its condition; None: the end or mixed)."""

    questionnaire: Questionnaire
    block: int
    condition: str | None

    @property
    def key(self) -> tuple[str, int]:
        return self.questionnaire.id, self.block


def _blocks(plan: list[PlannedTrial]) -> list[list[PlannedTrial]]:
    """Runs of consecutive trials of one block, in plan order."""
    runs: list[list[PlannedTrial]] = []
    for t in plan:
        if runs and runs[-1][0].block == t.block:
            runs[-1].append(t)
        else:
            runs.append([t])
    return runs


def next_step(plan: list[PlannedTrial], pages: Pages, completed: Collection[int],
              answered: Collection[tuple[str, int]], role: str = Role.NOVICE) -> PlannedTrial | Ask | None:
    """The participant's next step; ``completed``: trial indexes done, ``answered``:
    ``(questionnaire id, block)`` pairs stored."""
    asks = role in FLOW_ROLES
    for run in _blocks(plan):
        pending = [t for t in run if t.index not in completed]
        if pending:
            return pending[0]
        if asks and run[0].block >= 0:
            conditions = {t.condition for t in run}
            condition = next(iter(conditions)) if len(conditions) == 1 else None
            for q in pages.after("block"):
                if (q.id, run[0].block) not in answered:
                    return Ask(q, run[0].block, condition)
    if asks:
        for q in pages.after("end"):
            if (q.id, END_BLOCK) not in answered:
                return Ask(q, END_BLOCK, None)
    return None


def answer_rows(ask: Ask, answers: dict, participant_id: int, study_id: int) -> list[tuple]:
    """The stored rows of ``answers`` to ``ask`` (``records.online.ANSWER_COLUMNS`` order, without
    the time: ``Store.save_answers`` adds it).

    Raises ValueError naming the item when an answer is missing, unknown or out of range.
    """
    items = {i.id: i for i in ask.questionnaire.items}
    unknown = sorted(set(answers) - set(items))
    if unknown:
        raise ValueError(f"unknown item(s) {unknown[:5]} in questionnaire {ask.questionnaire.id!r}; "
                         f"its items are {list(items)}")
    rows = []
    for iid, item in items.items():
        value, text = item.check(answers.get(iid))
        rows.append((participant_id, study_id, ask.questionnaire.id, ask.block, ask.condition, iid, value, text))
    return rows

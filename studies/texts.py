"""The numbers a study's texts may name, filled from its plan: ``{trials}``, ``{minutes}``, ...

A consent text that says "33 short trials, about 20 minutes" is wrong the moment a study is made
with 1 trial per condition; written as "{trials} short trials, about {minutes} minutes" it is
right for every study made from the protocol. :data:`PLACEHOLDERS` lists the names; the texts
that take them are the consent page (title, text, checkbox), the end screen's text
(:data:`FILLED`) and the protocol's description (the public link's first page when there is no
consent page). An unknown name is an error when the protocol is loaded (:func:`check`);
:func:`pages` gives the pages as participants see them (the consent's digest is of that text).
Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
import math
import re

from core.plant import PlantParams

from .pages import Pages

Protocol = "studies.protocol.Protocol"  # the type of the ``protocol`` arguments (that module imports this one)

PLACEHOLDERS = {
    "trials": "scored trials (conditions x trials_per_condition)",
    "trials_per_condition": "trials in each condition's block",
    "practice_trials": "practice trials before them",
    "all_trials": "every trial, practice included",
    "blocks": "scored blocks (one per condition; interleaved ordering: rounds)",
    "trial_seconds": "the longest a trial lasts, s (trial_steps x dt, rounded)",
    "minutes": "the estimated duration (see estimate_minutes)",
}
#: The texts filled: (table, field) of the protocol's pages.
FILLED = (("consent", "title"), ("consent", "text"), ("consent", "checkbox"), ("completion", "text"))
NAME = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")
DT = PlantParams().dt  # s per step (studies run the default plant)
#: The estimate's parts, s: the consent, instructions and device check; each trial's ready
#: screen and feedback besides its countdown and flight; a NASA-TLX; an item of another questionnaire.
SETUP_S, PER_TRIAL_S, TLX_S, ITEM_S = 180.0, 5.0, 60.0, 15.0


class TextError(ValueError):
    pass


def estimate_minutes(protocol: Protocol) -> int:
    """The study's duration for a novice, in minutes: setup + every trial (countdown, the trial's
    full length, ready screen and feedback) + the questionnaires; rounded up to a whole minute
    below 10, else to a multiple of 5 (the shipped online protocol: about 20)."""
    trial_s = protocol.trial_steps * DT
    n = protocol.practice_trials + len(protocol.conditions) * protocol.trials_per_condition
    asks = sum((TLX_S if q.preset == "nasa-tlx" else ITEM_S * len(q.items)) *
               (_blocks(protocol) if q.after == "block" else 1) for q in protocol.pages.questionnaires)
    minutes = (SETUP_S + n * (protocol.countdown + trial_s + PER_TRIAL_S) + asks) / 60
    return math.ceil(minutes) if minutes < 10 else 5 * math.ceil(minutes / 5)


def _blocks(protocol: Protocol) -> int:
    return protocol.trials_per_condition if protocol.ordering == "interleaved" else len(protocol.conditions)


def numbers(protocol: Protocol) -> dict[str, int]:
    """The value of every placeholder for ``protocol`` (a novice's plan)."""
    scored = len(protocol.conditions) * protocol.trials_per_condition
    return {"trials": scored, "trials_per_condition": protocol.trials_per_condition,
            "practice_trials": protocol.practice_trials,
            "all_trials": scored + protocol.practice_trials, "blocks": _blocks(protocol),
            "trial_seconds": round(protocol.trial_steps * DT), "minutes": estimate_minutes(protocol)}


def fill(text: str, values: dict[str, int]) -> str:
    """``text`` with each ``{name}`` replaced by its value (unknown names are left as written)."""
    return NAME.sub(lambda m: str(values[m.group(1)]) if m.group(1) in values else m.group(0), text)


def check(pages: Pages, source: str, description: str = "") -> None:
    """Every ``{name}`` in the texts of :data:`FILLED` and the description is a known placeholder,
    else TextError naming it."""
    parts = [(f"[{t}] {k}", getattr(getattr(pages, t), k)) for t, k in FILLED if getattr(pages, t) is not None]
    for where, text in [("description", description), *parts]:
        bad = sorted({n for n in NAME.findall(text) if n not in PLACEHOLDERS})
        if bad:
            raise TextError(f"{source}: {where} names {', '.join('{' + b + '}' for b in bad)}, which is not a "
                            f"placeholder; known: {', '.join('{' + p + '}' for p in PLACEHOLDERS)} (filled from the plan)")


def pages(protocol: Protocol) -> Pages:
    """The protocol's pages as participants see them: the placeholders filled from the plan."""
    values = numbers(protocol)
    p = protocol.pages
    consent = p.consent and dataclasses.replace(
        p.consent, **{k: fill(getattr(p.consent, k), values) for t, k in FILLED if t == "consent"})
    completion = dataclasses.replace(p.completion, text=fill(p.completion.text, values))
    return dataclasses.replace(p, consent=consent, completion=completion)


def description(protocol: Protocol) -> str:
    """The protocol's description as visitors see it (the placeholders filled)."""
    return fill(protocol.description, numbers(protocol))

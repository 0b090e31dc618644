"""Schema version 9: stored protocols written with earlier releases' spellings, in today's.

Releases before issue 25 accepted, and stored, a protocol's trial count as ``trials_per_block``,
its length as ``T``, its ordering as ``order`` (and the value ``random-blocks``), and the MDA
rule and the hybrid preset as top-level ``mda_rule`` and ``hybrid_preset``. Today each has one
name (``trials_per_condition``, ``trial_steps``, ``ordering: "blocked-random"``,
``condition_params.mda.rule``, ``condition_params.hybrid.preset``), and
:mod:`studies.protocol` refuses the old ones with the new name in its message. This migration
rewrites each study's stored protocol once; it is idempotent (a protocol in today's spelling is
left as it is), so a crash before its version is recorded runs it again harmlessly.
"""

from __future__ import annotations

import json

#: Old key -> today's key (top level of a stored protocol).
RENAMED_KEYS = {"trials_per_block": "trials_per_condition", "T": "trial_steps", "order": "ordering"}
#: Old ordering value -> today's.
RENAMED_ORDERINGS = {"random-blocks": "blocked-random"}
#: Old top-level key -> (condition, key) in ``condition_params``.
MOVED_PARAMS = {"mda_rule": ("mda", "rule"), "hybrid_preset": ("hybrid", "preset")}


def respell(protocol: dict) -> dict:
    """``protocol`` (a stored dict) in today's spelling; a new dict, equal when nothing was old.

    Where both an old and a new key are present the new one's value is kept. A moved parameter
    goes to ``condition_params`` of its condition where the conditions are a list that has it,
    and is dropped otherwise (the earlier parser ignored it there too).
    """
    d = dict(protocol)
    for old, new in RENAMED_KEYS.items():
        if old in d:
            value = d.pop(old)
            d.setdefault(new, value)
    if d.get("ordering") in RENAMED_ORDERINGS:
        d["ordering"] = RENAMED_ORDERINGS[d["ordering"]]
    for old, (cond, key) in MOVED_PARAMS.items():
        if old not in d:
            continue
        value = d.pop(old)
        conditions = d.get("conditions")
        if isinstance(conditions, (list, tuple)) and cond in conditions:
            params = dict(d.get("condition_params") or {})
            params[cond] = {key: value, **params.get(cond, {})}
            d["condition_params"] = params
    return d


def migrate(store) -> None:
    """Rewrite every study's stored protocol that uses an earlier spelling (one transaction)."""
    with store.tx(immediate=True) as tx:
        for sid, text in tx.execute("SELECT id, protocol FROM studies").fetchall():
            try:
                stored = json.loads(text)
            except ValueError:
                continue  # not ours to judge here: the study says so when it is read
            if not isinstance(stored, dict):
                continue
            new = respell(stored)
            if new != stored:
                tx.execute("UPDATE studies SET protocol = ? WHERE id = ?", (json.dumps(new), sid))

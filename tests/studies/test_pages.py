"""studies/pages.py through the protocol: the study pages' keys validated (unknown keys and bad
values named), stored and read back; the paper's protocol has none; the raw-TLX RM-ANOVA."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from studies import analysis
from studies.pages import TLX_ITEMS
from studies.protocol import Protocol, ProtocolError, load

GOOD = {"consent": {"text": "Info.", "checkbox": "I agree."},
        "panel": {"params": ["PROLIFIC_PID", "STUDY_ID"], "id_param": "PROLIFIC_PID"},
        "completion": {"code": "C1", "redirect": "https://x.example/?p={PROLIFIC_PID}"},
        "questionnaires": [{"id": "tlx", "preset": "nasa-tlx"},
                           {"id": "end", "after": "end", "items": [{"id": "c", "type": "text", "text": "?"}]}]}


def test_pages_round_trip_and_the_paper_has_none():
    p = load("paper").with_overrides(GOOD)
    assert Protocol.from_dict(p.to_dict()) == p
    assert p.pages.consent.digest == load("paper").with_overrides(GOOD).pages.consent.digest
    assert [i.id for i in p.pages.questionnaires[0].items] == list(TLX_ITEMS)
    assert load("paper").pages.consent is None and "consent" not in load("paper").to_dict()


@pytest.mark.parametrize("bad, message", [
    ({"consent": {"text": "x", "checkbox": "y", "colour": 1}}, "[consent]: unknown key(s) ['colour']"),
    ({"consent": {"text": "x"}}, "[consent]: checkbox missing"),
    ({"panel": {"params": ["a b"]}}, "params must be a list"),
    ({"panel": {"params": ["A"], "id_param": "B"}}, "id_param 'B' must be one of params"),
    ({"completion": {"redirect": "ftp://x"}}, "redirect must be an http(s) URL"),
    ({"completion": {"redirect": "https://x/{PID}"}}, "redirect names ['PID'], which are not [panel] params"),
    ({"questionnaires": [{"id": "q", "preset": "sus"}]}, "preset must be one of ['nasa-tlx']"),
    ({"questionnaires": [{"id": "q", "items": [{"id": "a", "type": "slider", "text": "?", "max": 3}]}]},
     "unknown key(s) ['max']"),
    ({"questionnaires": [{"id": "q", "items": [{"id": "a", "type": "text", "text": "?", "max_length": 5000}]}]},
     "max_length must be an integer from 1 to 2000"),
    ({"questionnaires": [{"id": "q", "after": "trial", "preset": "nasa-tlx"}]}, "after must be one of"),
    ({"questionnaires": [{"id": "q", "preset": "nasa-tlx"}, {"id": "q", "preset": "nasa-tlx"}]}, "distinct"),
])
def test_bad_pages_are_named(bad, message):
    with pytest.raises(ProtocolError) as err:
        load("paper").with_overrides(bad)
    assert message in str(err.value)


def test_raw_tlx_rm_anova_across_conditions():
    rng = np.random.default_rng(0)
    rows = []
    for pid in range(8):
        for block, (cond, level) in enumerate((("manual", 60), ("mda", 50), ("hybrid", 30))):
            for item in TLX_ITEMS:
                rows.append({"participant_id": pid, "questionnaire": "tlx", "preset": "nasa-tlx", "block": block,
                             "condition": cond, "item": item, "value": level + rng.normal(0, 5)})
    rows.append({"participant_id": 99, "questionnaire": "tlx", "preset": "nasa-tlx", "block": 0,
                 "condition": "manual", "item": "mental", "value": 10})  # incomplete: left out
    res = analysis.tlx_anova(pd.DataFrame(rows))
    assert res["n_participants"] == 8 and res["df_condition"] == 2 and res["p"] < 0.001
    assert res["conditions"]["hybrid"]["mean"] == pytest.approx(30, abs=3)
    assert res["conditions"]["manual"]["n"] == 8
    assert "error" in analysis.tlx_anova(pd.DataFrame(rows[:6]))


def test_the_shipped_online_protocol_is_the_paper_with_pages():
    online, paper = load("online"), load("paper")
    assert online.conditions == paper.conditions and online.practice_trials == paper.practice_trials == 3
    assert online.pages.consent is not None and online.pages.panel.id_param == "PROLIFIC_PID"
    assert [q.id for q in online.pages.questionnaires] == ["tlx", "end"]

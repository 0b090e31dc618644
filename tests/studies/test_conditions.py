"""The condition registry (studies/conditions.py): the shipped entries are the table's
(studies/conditions.json, read here by hand), one colour per condition for the figures and the
monitor, and registering checks what it is given."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from core.arbiter import Manual
from server.authority import table as page_table
from server.monitor.frames import condition_colour_name, condition_rgb
from studies import conditions, figures
from studies import protocol as P

TABLE = json.loads((Path(__file__).parents[2] / "studies" / "conditions.json").read_text())["conditions"]


def entry(name="autopilot", **kw) -> conditions.Condition:
    base = dict(name=name, label="autopilot", phrase="the autopilot", colour=(1, 2, 3), colour_name="black",
                indicator={"indicator": False, "summary": "The autopilot flies."},
                build=lambda plant, expert, params: Manual(plant))
    return conditions.Condition(**{**base, **kw})


def test_the_shipped_conditions_are_the_tables():
    assert conditions.names() == tuple(e["name"] for e in TABLE if e.get("studied", True)) == ("manual", "mda", "hybrid")
    assert page_table()["conditions"] == {e["name"]: e["indicator"] for e in TABLE}
    for e in TABLE:  # one colour a condition, the same in the figures and in the monitor
        rgb = tuple(e["colour"])
        assert condition_rgb(e["name"]) == rgb
        assert figures.colour(e["name"]) == "#{:02x}{:02x}{:02x}".format(*rgb)
        assert condition_colour_name(e["name"]) == e["colour_name"]
        assert figures.label(e["name"]) == e["label"]


def test_a_condition_of_old_data_is_drawn_alike_in_the_figures_and_the_monitor():
    assert "retired" not in conditions.names()
    rgb = condition_rgb("retired")
    assert rgb not in {tuple(e["colour"]) for e in TABLE}, "told apart from every registered condition"
    assert figures.colour("retired") == "#{:02x}{:02x}{:02x}".format(*rgb)
    assert condition_colour_name("retired") == conditions.UNREGISTERED_COLOUR_NAME


def test_a_registered_condition_is_a_protocols_while_registered():
    with pytest.raises(P.ProtocolError, match=r"unknown condition 'autopilot'; choose from \['manual', 'mda', 'hybrid'\]"):
        P.load().with_overrides({"conditions": ["manual", "autopilot"]})
    with conditions.registered(entry(order=-1)):
        p = P.load().with_overrides({"conditions": ["manual", "autopilot"]})
        assert p.condition_names == ("manual", "autopilot")
        assert conditions.names()[0] == "autopilot"  # its order
        assert conditions.sort(["hybrid", "old", "autopilot"]) == ["autopilot", "hybrid", "old"]
        assert "autopilot" in page_table()["conditions"]
        with pytest.raises(P.ProtocolError, match=r"\[conditions.autopilot\]: unknown key\(s\) \['gain'\]"):
            P.load().with_overrides({"conditions": {"autopilot": {"gain": 2}}})
    assert "autopilot" not in conditions.names() and "autopilot" not in page_table()["conditions"]
    with conditions.registered(entry()) as late:  # no order given: after the others
        assert conditions.names() == ("manual", "mda", "hybrid", "autopilot") and late.order == 4.0


def test_registering_checks_the_entry():
    with pytest.raises(ValueError, match="'manual' is already registered"):
        conditions.register(entry("manual"))
    with pytest.raises(ValueError, match="ships with the platform"):
        conditions.unregister("hybrid")
    with pytest.raises(ValueError, match="name must be a word"):
        entry("two words")
    with pytest.raises(ValueError, match=r"colour must be three integers 0-255, found \(1, 2, 300\)"):
        entry(colour=(1, 2, 300))
    with pytest.raises(ValueError, match="states' by increasing theta from 0 to 1"):
        entry(indicator={"indicator": True, "summary": "s", "between": "b",
                         "states": [{"theta": 1, "color": [0, 0, 0], "name": "n", "label": "l"}]})
    with pytest.raises(KeyError, match="unknown condition 'nope'"):
        conditions.get("nope")

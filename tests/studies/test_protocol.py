"""studies.protocol: the shipped paper.toml, unknown keys and invalid values named."""

import re

import pytest

from core.arbiter import HybridParams
from studies import conditions
from studies import protocol as P


def test_paper_is_the_papers_study():
    p = P.load("paper")
    assert p.condition_names == ("manual", "mda", "hybrid")
    assert (p.trials_per_condition, p.trial_steps, p.ordering) == (10, 300, "blocked-random")
    assert p.condition("mda").params["rule"] == "half-plane"
    assert conditions.hybrid_params(p.condition("hybrid").params) == HybridParams.preset("default")
    # The paper's "exercise session before recording": a manual practice block of 3 trials;
    # stick right moves the craft right unless a study asks for the raw torque mapping.
    assert (p.practice_trials, p.invert_x) == (3, False)
    assert P.Protocol.from_dict(p.to_dict()) == p  # stored form round-trips


def test_keyboard_levelling_is_on_for_new_studies_and_off_for_studies_stored_before_it():
    """A study stored before the key existed flew its keyboards unlevelled: it stays so (no change of
    what "manual" means in the middle of a study); new ones level a released keyboard."""
    assert P.load("paper").keyboard_levelling is True and P.load("online").keyboard_levelling is True
    p = P.load().with_overrides({"keyboard_levelling": False})
    assert p.keyboard_levelling is False and P.coerce(p.to_dict()).keyboard_levelling is False
    stored = {k: v for k, v in P.load().to_dict().items() if k != "keyboard_levelling"}
    assert P.coerce(stored).keyboard_levelling is False
    assert P.coerce(P.load().to_dict()).keyboard_levelling is True
    from studies.plan import keyboard_levelled
    assert keyboard_levelled(P.load(), "novice") and keyboard_levelled(P.load(), "pilot")
    assert not keyboard_levelled(P.load(), "expert")  # an expert's demonstrations are their own
    assert not keyboard_levelled(p, "novice")
    with pytest.raises(P.ProtocolError, match="keyboard_levelling must be true or false, found 1"):
        P.load().with_overrides({"keyboard_levelling": 1})


def test_invert_x_is_a_checked_protocol_option():
    p = P.load().with_overrides({"invert_x": True})
    assert p.invert_x is True and p.to_dict()["invert_x"] is True
    stored = {k: v for k, v in P.load().to_dict().items() if k != "invert_x"}  # a study stored before it
    assert P.Protocol.from_dict(stored).invert_x is False
    with pytest.raises(P.ProtocolError, match="invert_x must be true or false, found 'yes'"):
        P.load().with_overrides({"invert_x": "yes"})


def write(tmp_path, text):
    f = tmp_path / "x.toml"
    f.write_text(text)
    return f


BASE = '[conditions.manual]\n[conditions.hybrid]\npreset = "paper"\n'


@pytest.mark.parametrize("text, named", [
    ('colour = "red"\n' + BASE, "colour"),
    ('[feedback]\nshow_jratio = true\n' + BASE, "show_jratio"),
    (BASE + 'gamma = 3\n', "gamma"),  # inside [conditions.hybrid]
    ('[conditions.mda]\nrules = "per-axis"\n', "rules"),
    ('[conditions.manual]\nrule = "x"\n', "rule"),
    ('[conditions.joystick]\n', "joystick"),
])
def test_unknown_keys_are_named(tmp_path, text, named):
    with pytest.raises(P.ProtocolError, match=named):
        P.load(write(tmp_path, text))


@pytest.mark.parametrize("text, named", [
    ("trials_per_condition = 0\n" + BASE, "trials_per_condition"),
    ("trial_steps = 2.5\n" + BASE, "trial_steps"),
    ('ordering = "latin"\n' + BASE, "ordering"),
    ("countdown = -1\n" + BASE, "countdown"),
    ("same_x0_across_conditions = 1\n" + BASE, "same_x0_across_conditions"),
    ("invert_x = 0\n" + BASE, "invert_x"),
    ("practice_trials = -1\n" + BASE, "practice_trials"),
    ("[feedback]\nshow_outcome = 'yes'\n" + BASE, "show_outcome"),
    ('[conditions.mda]\nrule = "quarter-plane"\n', "rule"),
    (BASE + "alpha = -2\n", "alpha"),
    (BASE + 'estimator = "kalman"\n', "estimator"),
    ('[conditions.hybrid]\npreset = "fast"\n', "preset"),
    ("", "conditions"),
])
def test_invalid_values_are_named(tmp_path, text, named):
    with pytest.raises(P.ProtocolError, match=named):
        P.load(write(tmp_path, text))


@pytest.mark.parametrize("old, new", [({"trials_per_block": 2}, "'trials_per_block' is 'trials_per_condition' now"),
                                      ({"T": 60}, "'T' is 'trial_steps' now"),
                                      ({"order": "balanced"}, "'order' is 'ordering' now"),
                                      ({"mda_rule": "paper"}, "'mda_rule' is 'condition_params.mda.rule' now"),
                                      ({"ordering": "random-blocks"}, "it is 'blocked-random' now")])
def test_earlier_spellings_are_refused_with_todays_name(old, new):
    with pytest.raises(P.ProtocolError, match=re.escape(new)):
        P.load().with_overrides(old)


def test_overrides():
    p = P.load().with_overrides({"ordering": "balanced", "trials_per_condition": 2, "trial_steps": 60,
                                 "conditions": ["hybrid", "manual"], "feedback": {"show_j_ratio": True}})
    assert p.ordering == "balanced" and p.trials_per_condition == 2 and p.trial_steps == 60
    assert p.condition_names == ("hybrid", "manual") and p.feedback == P.Feedback(True, True)
    with pytest.raises(P.ProtocolError, match="bogus"):
        P.load().with_overrides({"bogus": 1})
    with pytest.raises(P.ProtocolError, match="unknown protocol 'nope'"):
        P.load("nope")

"""studies.preflight and studies.texts: a study checks itself before participants see it."""

from __future__ import annotations

import pytest

from studies import preflight, texts
from studies.protocol import ProtocolError, load

CONTACT = "Questions, or to have your data deleted: quadrotor-study@uni-lab.de."


def keys(items, word=""):
    return [i["key"] for i in items if word in i["message"]]


def fixed(**overrides):
    """The shipped online protocol with its placeholders replaced."""
    online = load("online")
    consent = {**online.to_dict()["consent"]}
    consent["text"] = consent["text"].replace(
        "- Questions about the study, or to have your data deleted: write to CHANGE-ME (your e-mail address).", CONTACT)
    return online.with_overrides({"consent": consent, "completion": {"code": "C7A1B2"}, **overrides})


def test_the_shipped_online_protocol_lists_its_placeholders():
    res = preflight.check(load("online"))
    assert keys(res["problems"], "'CHANGE-ME'") == ["consent.text", "completion.code"]
    assert keys(res["problems"], "no contact details") == ["consent.text"]
    assert len(res["problems"]) == 3 and res["warnings"] == []
    assert preflight.check(fixed()) == {**preflight.check(fixed()), "problems": [], "warnings": []}


def test_the_consent_text_says_the_plan_s_numbers():
    """Acceptance 2: with 1 trial per condition the consent says 3 trials (it said 33)."""
    one = load("online").with_overrides({"trials_per_condition": 1})
    shown = texts.pages(one).consent
    assert "After 3 practice trials you fly 3 short trials (10 s each) in 3 blocks" in shown.text
    assert "{trials}" in one.pages.consent.text  # the protocol keeps the template; participants see numbers
    assert shown.digest != one.pages.consent.digest  # the digest is of what they agreed to
    full = texts.pages(load("online")).consent.text
    assert "you fly 30 short trials" in full and "about 20 minutes" in full  # the shipped text's old figure
    assert texts.numbers(one) == {"trials": 3, "trials_per_condition": 1, "practice_trials": 3, "all_trials": 6, "blocks": 3,
                                  "trial_seconds": 10, "minutes": 9}
    assert preflight.check(one)["texts"]["consent"]["text"] == shown.text


def test_a_literal_number_that_disagrees_with_the_plan_is_a_problem():
    text = f"You will fly 33 short trials in three blocks; it takes about 20 minutes. {CONTACT}"
    consent = {"text": text, "checkbox": "I agree."}
    one = fixed(trials_per_condition=1, consent=consent)
    res = preflight.check(one)
    assert keys(res["problems"]) == ["consent.text"]
    assert "says '33 short trials', but the plan has 3 scored trials (6 with 3 practice, 1 a block)" in res["problems"][0]["message"]
    assert keys(res["warnings"], "about 9 minutes") == ["consent.text"]
    # The same text is right for the full protocol (33 = 30 scored + 3 practice): no problem then.
    assert preflight.check(fixed(consent=consent))["problems"] == []
    two = preflight.check(fixed(conditions=["manual", "hybrid"], consent=consent))
    assert [m["message"].split(",")[0] for m in two["problems"]] == ["says '33 short trials'", "says 'three blocks'"]


@pytest.mark.parametrize("redirect, where", [
    ("https://app.prolific.com/submissions/complete?cc=C7A1B2", None),
    ("http://app.prolific.com/submissions/complete?cc=C7A1B2", "problems"),
    ("http://127.0.0.1:8000/done", "warnings"),
])
def test_a_redirect_must_be_https(redirect, where):
    res = preflight.check(fixed(completion={"code": "C7A1B2", "redirect": redirect}))
    for kind in ("problems", "warnings"):
        assert keys(res[kind], "not https") == (["completion.redirect"] if kind == where else [])


def test_contact_details_are_an_address_a_web_page_or_a_phone():
    for contact, ok in (("write to a.b@uni-lab.de", True), ("see https://lab.uni.de/quad", True),
                        ("call +49 30 1234 5678", True), ("write to the research team", False)):
        res = preflight.check(fixed(consent={"text": f"Information. {contact}.", "checkbox": "I agree."}))
        assert keys(res["problems"], "no contact details") == ([] if ok else ["consent.text"]), contact
    res = preflight.check(fixed(consent={"text": "Write to me@example.org.", "checkbox": "I agree."}))
    assert keys(res["problems"], "placeholder") == ["consent.text"]


def test_an_unknown_placeholder_is_an_error_naming_it():
    with pytest.raises(ProtocolError, match=r"\[consent\] text names \{trails\}, which is not a placeholder"):
        load("online").with_overrides({"consent": {"text": "You fly {trails} trials.", "checkbox": "ok"}})


def test_warnings_do_not_block():
    paper = preflight.check(load("paper"))  # no pages at all: the lab study
    assert paper["problems"] == []
    assert keys(paper["warnings"]) == ["consent", "target_participants"]
    odd = preflight.check(fixed(target_participants=10))
    assert keys(odd["warnings"], "not a multiple of the 6 block orders: 4 of them") == ["target_participants"]
    study = {"expert": {"source": {"kind": "simulated-expert"}}}
    assert keys(preflight.check(fixed(), study)["warnings"]) == ["expert"]
    panel_only = fixed(completion={}, panel={"params": ["PROLIFIC_PID"]})
    assert keys(preflight.check(panel_only)["warnings"]) == ["completion.code", "panel.id_param"]


def test_the_estimate_grows_with_the_plan():
    minutes = [texts.estimate_minutes(load("online").with_overrides({"trials_per_condition": n})) for n in (1, 5, 10, 20)]
    assert minutes == sorted(minutes) and minutes[0] < 10 <= minutes[1] and all(m % 5 == 0 for m in minutes[1:])


def test_the_paper_s_description_is_right_for_any_trial_count():
    """The lab study's first page (no consent page) is its description: filled from the plan too."""
    one = load("paper").with_overrides({"trials_per_condition": 1})
    assert texts.description(one).endswith("3 blocks x 1 trials")
    assert preflight.check(one)["problems"] == []
    with pytest.raises(ProtocolError, match=r"description names \{rounds\}"):
        load("paper").with_overrides({"description": "{rounds} rounds"})

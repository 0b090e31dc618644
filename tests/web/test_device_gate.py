"""Issue 22: a touch-only device (a phone: 390 x 844, touch, no keyboard or gamepad seen) gets a
plain "this study needs a keyboard or a gamepad" page on the public link and is not enrolled -
no request reaches the enrollment, so it never counts in the balancing. A key pressed (a
keyboard after all) goes on to the consent page; a desktop browser sees the consent at once.
Playwright's device emulation (has_touch, is_mobile) with Debian's Chromium.
"""

from __future__ import annotations

import pytest
from web_flow import shot

pytestmark = [pytest.mark.slow, pytest.mark.browser]

PHONE = {"viewport": {"width": 390, "height": 844}, "has_touch": True, "is_mobile": True, "device_scale_factor": 3}


def test_a_phone_is_turned_away_before_enrollment_and_not_counted(live_server, browser):
    srv = live_server
    r = srv.api.post("/api/studies", json={"name": "gate", "protocol": "paper", "overrides": {
        "ordering": "balanced", "trials_per_condition": 1, "practice_trials": 0, "trial_steps": 20}})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    link = srv.api.post(f"/api/studies/{sid}/link", json={"open": True}).json()["url"]
    phone = browser.new_context(**PHONE)
    page = phone.new_page()
    posts: list[str] = []
    page.on("request", lambda req: posts.append(req.url) if req.method == "POST" else None)
    page.goto(link)
    page.wait_for_selector("#study[data-page=unsupported]")
    assert page.inner_text("#study-title") == "This study needs a keyboard or a gamepad"
    text = page.inner_text("#study-text")
    assert "You have not been enrolled and nothing has been recorded" in text and "press any key" in text
    assert page.is_hidden("#consent-form")
    assert page.evaluate("document.documentElement.scrollWidth") <= 390  # fits the phone's width
    shot(page, "device_gate_phone")
    page.tap("#study-text")  # tapping does nothing: still the gate, still not enrolled
    page.wait_for_timeout(300)
    assert page.get_attribute("#study", "data-page") == "unsupported"
    assert posts == [] and srv.api.get(f"/api/studies/{sid}/participants").json() == []
    # A desktop browser next: the consent at once, and it is the study's first enrollment (index 0).
    desk = browser.new_context(viewport={"width": 1280, "height": 800})
    dpage = desk.new_page()
    dpage.goto(link)
    dpage.wait_for_selector("#study[data-page=consent]")
    dpage.click("#agree")
    dpage.wait_for_url("**/p/*")
    (p,) = srv.api.get(f"/api/studies/{sid}/participants").json()
    assert p["enrollment_index"] == 0, p
    desk.close()
    # The phone with a keyboard after all (a key pressed): on to the consent page.
    page.keyboard.press("k")
    page.wait_for_selector("#study[data-page=consent]")
    assert posts == []
    phone.close()


def test_the_participant_page_on_a_phone_says_what_is_needed(live_server, browser):
    """A participant enrolled by hand who opens their own link on a phone: the press step says the
    study needs a keyboard or a gamepad instead of waiting for a press that cannot come."""
    srv = live_server
    study = srv.new_study("gate-lab", conditions=["manual"], trials_per_condition=1, trial_steps=20)
    part = srv.enroll(study["id"])
    phone = browser.new_context(**PHONE)
    page = phone.new_page()
    page.goto(part["url"])
    page.wait_for_selector("body[data-screen=welcome]", state="attached")
    page.tap("#panel-action")
    page.wait_for_selector("body[data-screen=press]", state="attached")
    assert "this study needs a keyboard or a gamepad" in page.inner_text("#touch-only")
    phone.close()

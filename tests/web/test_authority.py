"""Issue 13, acceptance 2: the authority indicator tells the truth in every condition.

Manual: no indicator. MDA: "Input blocked" on exactly the ticks whose stored theta is 0 (the
shared input is zero there, as the paper defines MDA), "Input accepted" where it is 1, and
never the word "automation". Hybrid: the paper's three colours, matching the stored theta on
every tick. The expected colours and words are read here from studies/conditions.json (the
condition registry's table, served to the page as /static/authority.json) by hand, and the same
table drives the dashboard (checked live) and the 3D monitor's colours.
"""

from __future__ import annotations

import json
import re

import pytest
from web_flow import (completed_trial, module_page, next_trial, open_and_pass_press_step, policy, record_indicator,
                      shot, shown_for, start_autopilot, wait_for)

from server.monitor.frames import theta_rgb
from tests.support import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.browser]

TABLE = {"conditions": {c["name"]: c["indicator"] for c in
                        json.loads((ROOT / "studies" / "conditions.json").read_text())["conditions"]}}


def expected(condition: str, theta: float) -> tuple[str, str] | None:
    """(label, css colour) the table gives for theta, None where no indicator is shown."""
    entry = TABLE["conditions"][condition]
    if not entry["indicator"]:
        return None
    t = min(1.0, max(0.0, theta))
    states = sorted(entry["states"], key=lambda s: s["theta"])
    for s in states:
        if abs(s["theta"] - t) < 1e-9:
            return s["label"], "rgb({}, {}, {})".format(*s["color"])
    (a, b) = next((a, b) for a, b in zip(states, states[1:]) if a["theta"] < t < b["theta"])
    f = (t - a["theta"]) / (b["theta"] - a["theta"])
    rgb = [round(x + (y - x) * f + 1e-9) for x, y in zip(a["color"], b["color"])]
    you = round(t * 100)
    return entry["between"].format(you=you, automation=100 - you), "rgb({}, {}, {})".format(*rgb)


def test_indicator_per_condition_matches_the_stored_theta(live_server, probe, browser):
    srv, page = live_server, probe.page
    study = srv.new_study("authority", conditions=["manual", "mda", "hybrid"], trials_per_condition=1, trial_steps=150,
                          countdown=0.3)
    part = srv.enroll(study["id"])
    open_and_pass_press_step(probe, part["url"], "gamepad")
    start_autopilot(page)
    record_indicator(page)
    dash = None
    for i in range(3):
        trial = probe.messages("trial")[-1]["trial"]
        cond = trial["condition"]
        card = page.inner_text("#panel")
        if cond == "mda":
            assert "automation" not in card.lower(), card
            shot(page, "card_mda")
            policy(page, kind="mda", opposeUntil=75)  # against the automation, then with it
        elif cond == "hybrid":
            policy(page, kind="stick", stick=[1.0, 0.0])  # a poor novice: full lean, no thrust
            dash = open_dashboard(browser, srv)
        else:
            policy(page, kind="stick", stick=[0.3, -0.3])
        if i == 0:
            shot(page, "card_scored")
        probe.press_pad_button(0)
        probe.wait_screen("running", timeout=10)
        if cond == "mda":
            wait_for(page, "window.__shown.length && window.__shown.at(-1).k > 30")
            shot(page, "running_mda_blocked")
            wait_for(page, "window.__shown.at(-1).k > 110")
            shot(page, "running_mda_accepted")
        elif cond == "hybrid":
            wait_for(page, "window.__shown.length && window.__shown.at(-1).k > 40")
            shot(page, "running_hybrid")
            dashboard_agrees(dash, part["id"])
        else:
            wait_for(page, "window.__shown.length && window.__shown.at(-1).k > 20")
            shot(page, "running_manual")
        probe.wait_screen("feedback", timeout=20)
        policy(page, kind="stick", stick=[0.0, 0.0])
        ticks = srv.ticks(completed_trial(srv, study["id"], part["id"], i)["id"])
        shown = shown_for(page, trial["id"])
        assert [r["k"] for r in shown] == [t["k"] for t in ticks], "one indicator record per stored tick"
        check(cond, ticks, shown)
        if i < 2:
            next_trial(probe)
    if dash is not None:
        dash.context.close()


def check(cond: str, ticks: list[dict], shown: list[dict]) -> None:
    for t, r in zip(ticks, shown):
        assert r["theta"] == t["theta"]
        want = expected(cond, t["theta"])
        assert "automation" not in r["hud"].lower()
        if want is None:
            assert r["hidden"], (cond, r)
            continue
        assert not r["hidden"] and (r["label"], r["color"]) == want and r["swatch"] == want[1], (cond, t["k"], r)
    thetas = [t["theta"] for t in ticks]
    if cond == "mda":
        blocked = [t for t in ticks if t["theta"] == 0.0]
        # blocked ticks apply zero input (the paper's MDA): nobody flies, "automation" would lie
        assert all(t["u"] == [0.0, 0.0] for t in blocked)
        assert all("automation" not in r["label"].lower() for r in shown)
        assert {r["label"] for r in shown} == {"Input blocked", "Input accepted"}
        assert len(blocked) > 30 and thetas.count(1.0) > 30, (len(blocked), thetas.count(1.0))
        print(f"mda: {len(blocked)} ticks blocked, {thetas.count(1.0)} accepted")
    elif cond == "hybrid":
        assert len(set(thetas)) >= 2, set(thetas)
        print(f"hybrid: theta values {sorted(set(thetas))}, labels {sorted({r['label'] for r in shown})}")


def open_dashboard(browser, srv):
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    dash = ctx.new_page()
    dash.goto(srv.base + "/dashboard")
    dash.fill("#token", srv.admin_token)
    dash.click("#login-form button[type=submit]")
    dash.wait_for_selector("#app:not(.hidden)")
    return dash


def dashboard_agrees(dash, participant_id: int) -> None:
    """The dashboard's live row shows the participant's indicator for the theta it lists."""
    row = dash.locator(f"#sessions tbody tr[data-participant='{participant_id}']")
    row.wait_for(timeout=10000)
    wait_for(dash, f"""() => {{
        const td = document.querySelector("#sessions tr[data-participant='{participant_id}'] td:nth-child(6)");
        return td && td.dataset.label;
    }}""")
    cells = row.locator("td")
    theta = float(cells.nth(4).inner_text())
    cell = cells.nth(5)
    label, color = cell.get_attribute("data-label"), cell.get_attribute("data-color")
    assert re.fullmatch(r"[01]\.\d\d", cells.nth(4).inner_text())
    want = expected("hybrid", theta)
    assert (label, color) == want, (theta, label, color)
    assert label in cell.inner_text()


def test_monitor_colours_are_the_pages(live_server, probe):
    """The 3D monitor's theta colours (server.monitor.frames) equal the page's hybrid indicator."""
    page = probe.page
    module_page(probe, live_server)
    thetas = [0, 0.1, 0.25, 0.5, 0.6, 0.75, 1]
    page_colours = page.evaluate("""async (ts) => {
        const m = await import('/static/authority.js');
        return ts.map((t) => m.indicator('hybrid', t).color);
    }""", thetas)
    assert page_colours == ["rgb({}, {}, {})".format(*theta_rgb(t)) for t in thetas]
    assert page_colours == [expected("hybrid", t)[1] for t in thetas]


def test_a_missing_table_is_reported_on_the_page(live_server, probe):
    """The page cannot show an honest indicator without the table: it says so, and how to fix it."""
    page = probe.page
    page.route("**/static/authority.json", lambda route: route.fulfill(status=404, body="gone"))
    page.goto(live_server.base + "/p/no-such-token")
    wait_for(page, "document.getElementById('status').textContent.includes('authority table')")
    assert "could not be loaded (HTTP 404); reload the page" in page.inner_text("#status")
    assert any("authority table" in p for p in probe.problems)
    probe.problems.clear()  # the logged error (and the browser's 404 line) are the point here

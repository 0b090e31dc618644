"""Issue 24 in Chromium: the page's latency figures over a real path, and the device check.

The path is a user-space TCP proxy that delays each direction by a set time (tests/delayproxy.py:
the kernel has no netem); the page is opened through the proxy's port, whose origin the server
allows. The proxy's delay is the independent reference: 2 x 50 ms must show as a ~100 ms round
trip in the ticks, whatever the page believes.
"""

from __future__ import annotations

import numpy as np
import pytest
from web_flow import pass_press_step, run_until_feedback, shot, start_trial, wait_for

from tests.delayproxy import DelayProxy
from server.devtools.loopback import free_port

pytestmark = [pytest.mark.slow, pytest.mark.browser]
DT_MS = 33.0  # a tick (dt = 0.033 s)
DELAYS = {"50": 0.050, "120": 0.120, "30": 0.030}  # s each way


@pytest.fixture(scope="module")
def path_server(tmp_path_factory):
    """A server (SQLite) reachable directly and through three delayed paths."""
    from conftest import LiveServer, _require_chromium

    _require_chromium()
    ports = {name: free_port() for name in DELAYS}  # the proxies' origins must be allowed from the start
    srv = LiveServer(tmp_path_factory.mktemp("hsc-latency"), None,
                     allowed_origins=tuple(f"http://127.0.0.1:{p}" for p in ports.values())).start()
    srv.proxies = proxies = {name: DelayProxy(srv.port, d, ports[name]).__enter__() for name, d in DELAYS.items()}
    yield srv
    srv.stop()
    for p in proxies.values():
        p.close()


def via(srv, part: dict, path: str | None) -> str:
    port = srv.proxies[path].port if path else srv.port
    return f"http://127.0.0.1:{port}/p/{part['token']}"


def fly_one_trial(srv, probe, url: str) -> tuple[dict, list[dict]]:
    """Open ``url``, pass the press step with the pad, fly one trial with the stick held, and
    return the stored trial row and its ticks (once the page's summary is in)."""
    probe.page.goto(url)
    pass_press_step(probe, "gamepad")
    probe.pad(axes=[0.2, -0.3, 0.0, 0.0])
    start_trial(probe)
    run_until_feedback(probe)
    wait_for(probe.page, "() => window.hsc.latency.rtts.length === 0")  # the summary went out
    deadline = 50
    while deadline:
        (row,) = srv.trials(srv.study_id)
        if row["latency"] is not None:
            return row, srv.ticks(row["id"])
        probe.page.wait_for_timeout(100)
        deadline -= 1
    raise AssertionError(f"the trial row never got the page's latency summary: {row}")


def latency_study(srv, name: str, **extra) -> dict:
    study = srv.new_study(name, conditions=["manual"], trials_per_condition=1, trial_steps=120, countdown=0.3, **extra)
    srv.study_id = study["id"]
    return study


def test_a_100_ms_path_shows_as_100_ms_in_the_ticks_and_the_trial_row(path_server, probe):
    srv = path_server
    study = latency_study(srv, "latency-50")
    row, ticks = fly_one_trial(srv, probe, via(srv, srv.enroll(study["id"]), "50"))
    rtt = np.array([t["rtt_ms"] for t in ticks if t["rtt_ms"] is not None])
    age = np.array([t["input_age_ms"] for t in ticks if t["input_age_ms"] is not None])
    assert len(rtt) >= len(ticks) - 10 and len(age) == len(ticks), "every tick applied an input; all but the first few know the round trip"
    assert np.median(rtt) == pytest.approx(100.0, abs=15.0), f"median round trip {np.median(rtt):.1f} ms over 2 x 50 ms"
    # The page sends an input every frame (~17 ms): the tick applies one at most a tick old.
    assert 0 <= age.min() and np.quantile(age, 0.95) <= DT_MS, f"input age quantiles {np.quantile(age, [0.5, 0.95, 1])}"
    lat = row["latency"]
    # The page's summary and the ticks are the same samples (the ticks one input later).
    assert lat["rtt_ms_median"] == pytest.approx(np.median(rtt), abs=5.0)
    assert lat["rtt_ms_p95"] >= lat["rtt_ms_median"]
    # Stick read -> on screen: the path (100 ms), the wait for the tick, up to a frame.
    assert lat["rtt_ms_median"] < lat["display_ms_median"] < lat["rtt_ms_median"] + 2 * DT_MS + 17
    assert lat["fps_median"] > 20 and lat["frames_dropped"] >= 0 and lat["samples"] >= len(ticks) - 10


def test_on_loopback_the_round_trip_is_a_few_ms(path_server, probe):
    srv = path_server
    study = latency_study(srv, "latency-loopback")
    row, ticks = fly_one_trial(srv, probe, via(srv, srv.enroll(study["id"]), None))
    rtt = np.array([t["rtt_ms"] for t in ticks if t["rtt_ms"] is not None])
    assert len(rtt) >= len(ticks) - 10 and np.median(rtt) < 15, f"median {np.median(rtt):.1f} ms on loopback"
    assert row["latency"]["rtt_ms_median"] == pytest.approx(np.median(rtt), abs=5.0)


# max_rtt_ms is the limit under test; the frame rate's is lowered: headless Chromium on a loaded
# 2-core machine drew 30 frames a second, which is not what these tests are about.
CHECKED = {"requirements": {"max_rtt_ms": 150, "input": "any", "min_fps": 20},
           "screened_out": {"code": "SCREEN-OUT-7", "text": "Thank you for your time."}}


def check_screen(probe, timeout: float = 20.0) -> None:
    """Wait on the check screen until the server's result is on show (the 3 s measurement is over)."""
    probe.wait_screen("check")
    wait_for(probe.page, "() => { const c = window.hsc.flow.check; return !c || (c.result && !c.measuring); }",
             timeout=timeout)


def test_a_240_ms_path_is_screened_out_after_two_retries_and_runs_no_trial(path_server, probe):
    srv = path_server
    study = latency_study(srv, "latency-120", **CHECKED)
    part = srv.enroll(study["id"])
    page = probe.page
    page.goto(via(srv, part, "120"))
    probe.wait_screen("welcome", timeout=30)
    page.keyboard.press("Enter")
    probe.wait_screen("press")
    page.keyboard.press("k")
    probe.wait_screen("check")
    shot(page, "check")
    for retries_left in (2, 1):
        check_screen(probe)
        assert page.locator("[data-reason=rtt_high]").count() == 1
        assert f"{retries_left} more time" in page.inner_text("#panel-body") or \
            (retries_left == 1 and "once more" in page.inner_text("#panel-body"))
        if retries_left == 2:
            shot(page, "check_failed")
        page.wait_for_selector("#panel-action:not([disabled])", state="visible")
        page.keyboard.press("Enter")  # try again
    probe.wait_screen("screened_out", timeout=20)
    assert page.inner_text("#completion-code") == "SCREEN-OUT-7"
    assert "too slow" in page.inner_text("#panel-body")
    shot(page, "screened_out")
    (p,) = [x for x in srv.api.get(f"/api/studies/{study['id']}/participants").json() if x["id"] == part["id"]]
    assert p["status"] == "screened_out" and p["screened_out_reason"] == "rtt_high"
    assert srv.trials(study["id"]) == [], "no trial ran"
    checks = srv.app.state.runtime.store.screenings(part["id"])
    assert [c["passed"] for c in checks] == [0, 0, 0]
    # The page measured the proxy's 2 x 120 ms (the reference is the proxy, not the page); a busy
    # machine only adds to it.
    assert all(c["figures"]["rtt_ms_median"] >= 215 and c["figures"]["rtt_ms_p95"] > 150 for c in checks), \
        [c["figures"] for c in checks]
    assert srv.app.state.runtime.store.list_events(part["id"]) == []


def test_a_60_ms_path_passes_the_check_and_flies(path_server, probe):
    srv = path_server
    study = latency_study(srv, "latency-30", **CHECKED)
    part = srv.enroll(study["id"])
    page = probe.page
    page.goto(via(srv, part, "30"))
    probe.wait_screen("welcome", timeout=20)
    page.keyboard.press("Enter")
    probe.wait_screen("press")
    page.evaluate("window.__padConnect()")
    probe.press_pad_button(0)
    probe.wait_screen("instructions", timeout=20)  # the check passed on its own
    (check,) = srv.app.state.runtime.store.screenings(part["id"])
    assert check["passed"] == 1 and check["figures"]["rtt_ms_median"] >= 55  # the path is 2 x 30 ms
    assert check["figures"]["input"] == "gamepad" and check["figures"]["drift"] == 0.0
    page.keyboard.press("Enter")
    start_trial(probe)
    run_until_feedback(probe)
    (row,) = srv.trials(study["id"])
    assert row["status"] == "completed"


def test_no_gamepad_under_input_gamepad_is_screened_out_with_that_reason(path_server, probe):
    srv = path_server
    study = latency_study(srv, "latency-pad", requirements={"input": "gamepad", "min_fps": 20})
    part = srv.enroll(study["id"])
    page = probe.page
    page.goto(via(srv, part, None))
    probe.wait_screen("welcome")
    page.keyboard.press("Enter")
    probe.wait_screen("press")
    page.keyboard.press("k")  # a keyboard, no pad
    for _ in range(3):
        check_screen(probe)
        if probe.screen() == "screened_out":
            break
        assert page.locator("[data-reason=no_gamepad]").count() == 1
        page.wait_for_selector("#panel-action:not([disabled])", state="visible")
        page.keyboard.press("Enter")
    probe.wait_screen("screened_out")
    assert "needs a gamepad" in page.inner_text("#panel-body")
    (p,) = [x for x in srv.api.get(f"/api/studies/{study['id']}/participants").json() if x["id"] == part["id"]]
    assert p["status"] == "screened_out" and p["screened_out_reason"] == "no_gamepad"
    assert srv.trials(study["id"]) == []

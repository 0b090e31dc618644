"""The monitor inside `hsc serve`'s app: GET /api/monitor, viser served offline, a bot's quad moving."""

from __future__ import annotations

import asyncio
import threading
import time

import httpx
import numpy as np
import pytest

from server.bot import play
from server.settings import Settings
from tests.server.conftest import ADMIN
from server.devtools.loopback import free_port, running_app

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    settings = Settings.build(environ={}, data_dir=tmp_path_factory.mktemp("data"), port=free_port(),
                              admin_token=ADMIN, trials_per_condition=1, expert_trials=1, trial_steps=150, countdown=0.0,
                              expert_demos=4, monitor=True)
    with running_app(settings) as rt:
        yield rt, f"http://127.0.0.1:{settings.port}"


def test_monitor_route_serves_viser_and_shows_a_bots_quad_moving(served):
    rt, url = served
    auth = {"Authorization": f"Bearer {ADMIN}"}
    assert httpx.get(url + "/api/monitor").status_code == 401
    info = httpx.get(url + "/api/monitor", headers=auth).json()
    assert httpx.get(rt.monitor.url, timeout=10).status_code == 401  # not without the link
    with httpx.Client(follow_redirects=True, timeout=10) as c:
        page = c.get(info["url"])
    assert page.status_code == 200 and "<html" in page.text.lower()  # viser's client, from its wheel

    p = httpx.post(url + f"/api/studies/{rt.default_study_id}/participants", headers=auth, json={}).json()
    result = {}
    bot = threading.Thread(target=lambda: result.update(r=asyncio.run(
        play(url, p["token"], skill=0.5, seed=3, max_trials=1, keep_states=False))), daemon=True)
    bot.start()
    seen = []
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and len(seen) < 2:
        pos = rt.monitor.live_position(p["id"])
        if pos is not None and (not seen or not np.allclose(pos, seen[-1])):
            seen.append(pos)
        time.sleep(0.2)
    assert len(seen) >= 2, "the bot's quadrotor never appeared or never moved in the live scene"
    assert httpx.get(url + "/api/monitor", headers=auth).json()["live"] >= 1
    bot.join(timeout=30)
    assert result["r"].trials and result["r"].trials[0].end is not None


def test_monitor_off_is_a_clear_404(tmp_path):
    settings = Settings.build(environ={}, data_dir=tmp_path, port=free_port(), admin_token=ADMIN,
                              expert_demos=4)
    with running_app(settings):
        r = httpx.get(f"http://127.0.0.1:{settings.port}/api/monitor",
                      headers={"Authorization": f"Bearer {ADMIN}"})
        assert r.status_code == 404 and "--no-monitor" in r.json()["detail"]

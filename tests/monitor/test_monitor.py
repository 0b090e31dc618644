"""The monitor's viser server: offline client, live scene moving, replay GUI, HTML export."""

from __future__ import annotations

import time

import httpx
import numpy as np
import pytest

from core.plant import PlanarQuadrotor
from core.trial import expert_reference
from server.monitor.export import export_replay_html
from studies.study import study_expert

from monitor_helpers import ARTIFACTS, CHROMIUM, CHROMIUM_ARGS, require_chromium


def test_serves_the_viser_client_offline(monitor):
    assert monitor.url.startswith("http://127.0.0.1:")
    with httpx.Client(follow_redirects=True, timeout=10) as c:  # the link's cookie, then the page
        r = c.get(monitor.login_url())
    assert r.status_code == 200
    assert "<html" in r.text.lower() and "viser" in r.text.lower()


def test_publish_is_only_a_store(monitor):
    monitor.publish("a", "P1", [0.0, 100.0, 0, 0, 0, 0], 1.0, 0)
    monitor.publish("a", "P1", [10.0, 100.0, 0, 0, 0, 0], 0.5, 1)
    assert monitor.live_keys() == ["a"]
    assert monitor._latest["a"][3] == 1  # only the newest sample is kept
    monitor.end("a")
    assert monitor.live_keys() == []


def test_live_quadrotor_moves_server_side(monitor):
    key = "participant-7"
    monitor.publish(key, "P7 trial 1/30 hybrid", [100.0, 600.0, 0, 0, 0.1, 0], 0.9, 0)
    monitor.render_once()
    p0 = monitor.live_position(key)
    np.testing.assert_allclose(p0, [1.0, 0.0, 6.0])
    monitor.publish(key, "P7 trial 1/30 hybrid", [80.0, 550.0, 0, 0, 0.0, 0], 0.2, 1)
    monitor.render_once()
    p1 = monitor.live_position(key)
    np.testing.assert_allclose(p1, [0.8, 0.0, 5.5])
    monitor.end(key)
    monitor.render_once()
    assert monitor.live_position(key) is None


def test_replay_panel_loads_scrubs_and_plays(monitor, study_store):
    store, study, trials = study_store
    panel = monitor.replay
    st = trials[-1]
    frames = panel.load(st.trial["id"])
    np.testing.assert_array_equal(frames.x, np.array(st.run.xs))  # the stored float64, read back
    panel.seek(frames.t[len(frames) // 2])
    i = len(frames) // 2
    np.testing.assert_allclose(panel._quad.root.position, frames.positions[i], atol=1e-6)
    assert panel.theta_out.value == pytest.approx(round(frames.theta[i], 3))
    panel.toggle_play()
    assert panel.playing
    time.sleep(0.3)  # the render thread advances the replay clock
    assert panel.time > frames.t[i]
    panel.toggle_play()
    assert not panel.playing
    assert panel.show_condition(study["id"], "hybrid") == 1
    assert panel.show_condition(study["id"], "all conditions") == len(trials)
    panel.clear_condition()


def test_expert_reference_comes_from_the_store(study_store):
    store, study, trials = study_store
    plant = PlanarQuadrotor()
    e = study_expert(store.get_study(study["id"]), plant)
    np.testing.assert_allclose(e.w, study["expert"]["w"])
    xs_e, _ = expert_reference(plant, e, np.array(trials[0].trial["x0"]), 300)
    assert xs_e[0, 1] > 500 and xs_e[-1, 1] < xs_e[0, 1]


def test_export_replay_html_writes_a_standalone_file(study_store, tmp_path):
    store, _, trials = study_store
    out = export_replay_html(store, trials[0].trial["id"], tmp_path / "replay.html")
    html = out.read_text()
    assert len(html) > 100_000  # the embedded client alone is ~800 kB
    assert "__VISER_EMBED_DATA__" in html and html.lstrip().lower().startswith("<!doctype html")


def canvas_pixels(page) -> np.ndarray:
    """The page as the browser drew it, (H, W, 3) uint8."""
    import io

    from matplotlib import image

    return (image.imread(io.BytesIO(page.screenshot()), format="png")[..., :3] * 255).astype(np.uint8)


def changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    return int((np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 24).sum())


def settled_pixels(page, timeout_s: float = 40.0) -> np.ndarray:
    """The picture once it stops changing by itself (two shots 0.3 s apart nearly agree)."""
    last, t0 = canvas_pixels(page), time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        page.wait_for_timeout(300)
        now = canvas_pixels(page)
        if changed_pixels(last, now) < 200:
            return now
        last = now
    raise AssertionError(f"the monitor's picture kept changing for {timeout_s} s with nothing published")


@pytest.mark.slow
@pytest.mark.browser
def test_chromium_sees_the_live_scene(monitor, study_store):
    """A real client: the page loads without errors and the live quadrotor moves while it watches."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    store, _, trials = study_store
    xs = np.array(trials[2].run.xs)
    thetas = trials[2].run.thetas + [trials[2].run.thetas[-1]]
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(monitor.login_url())  # through the monitor's door, as from the dashboard
            page.wait_for_selector("canvas", timeout=20_000)
            for _ in range(100):
                if monitor.server.get_clients():
                    break
                time.sleep(0.05)
            assert monitor.server.get_clients(), "the browser never connected to the viser server"
            monitor.replay.load(trials[1].trial["id"])
            monitor.replay.show_condition(trials[0].trial["study_id"], "all conditions")
            # Headless Chromium renders WebGL in software; viser says so in a toast. Hide it.
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            positions, shots = [], []
            n = min(len(xs), 60)
            for k in range(n):  # a running session at 30 Hz
                monitor.publish("bot-1", "P1 \u00b7 trial 3/3 \u00b7 hybrid", xs[k].tolist(), thetas[k], k)
                monitor.publish("bot-2", "P2 \u00b7 trial 1/3 \u00b7 manual",
                                [-300.0 + 3 * k, 650.0 - 4 * k, 0, 0, 0.2, 0], 0.1, k)
                time.sleep(1 / 30)
                if k in (5, n - 1):
                    positions.append(monitor.live_position("bot-1"))
                    if k == 5:  # the page fades the scene in: wait until two pictures agree
                        shots.append(settled_pixels(page))
                        page.wait_for_timeout(400)
                        shots.append(canvas_pixels(page))  # nothing published in between: the same picture
                    else:
                        page.wait_for_timeout(400)  # drawn
                        shots.append(canvas_pixels(page))
            assert positions[0] is not None and not np.allclose(positions[0], positions[1])
            # What the browser drew: still, the picture holds; as the sessions move, it changes.
            still, moved = changed_pixels(shots[0], shots[1]), changed_pixels(shots[1], shots[2])
            print(f"pixels changed: {still} while still, {moved} while the sessions moved")
            assert moved > 2000 and moved > 20 * max(still, 1), (still, moved)
            page.wait_for_timeout(1500)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "monitor.png"))
        finally:
            browser.close()
    assert not errors, f"page errors: {errors}"

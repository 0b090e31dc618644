"""Issue 22: NASA-TLX sliders show no thumb and no filled track until touched - by the mouse, the
keys or the gamepad; an untouched item cannot be submitted; the stored value is the one chosen.

What the participant sees is read from the pixels of each slider (the thumb is the only thing
drawn in the accent colour inside a slider's box; the track is one colour when nothing is
filled), what is stored from the server's questionnaire export.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image
from web_flow import continue_after_feedback, open_and_pass_press_step, run_until_feedback, shot, start_trial

pytestmark = [pytest.mark.slow, pytest.mark.browser]

ACCENT = np.array([90, 169, 255])  # --accent in web/style.css: the thumb's fill
ITEMS = ("mental", "physical", "temporal", "performance", "effort", "frustration")


def thumb(page, item: str) -> float | None:
    """Where the slider's thumb is drawn, as a fraction of the slider's width; None: no thumb."""
    img = np.asarray(Image.open(io.BytesIO(page.locator(f"#q-{item}").screenshot())).convert("RGB"), dtype=int)
    hits = np.argwhere(np.abs(img - ACCENT).sum(axis=2) < 40)
    return None if len(hits) < 20 else float(hits[:, 1].mean() / img.shape[1])


def track_colours(page, item: str) -> int:
    """Distinct colours along the slider's middle row, away from a thumb: 1 when nothing is filled."""
    img = np.asarray(Image.open(io.BytesIO(page.locator(f"#q-{item}").screenshot())).convert("RGB"), dtype=int)
    row = img[img.shape[0] // 2, 3:-3]
    return len({tuple(c) for c in row})


def test_tlx_sliders_have_no_thumb_until_touched_by_mouse_keys_or_pad(live_server, probe):
    srv, page = live_server, probe.page
    r = srv.api.post("/api/studies", json={"name": "tlx-thumbs", "protocol": "paper", "overrides": {
        "conditions": ["manual"], "trials_per_condition": 1, "practice_trials": 0, "trial_steps": 20, "countdown": 0.3,
        "questionnaires": [{"id": "tlx", "after": "block", "preset": "nasa-tlx"}]}})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    part = srv.enroll(sid)
    open_and_pass_press_step(probe, part["url"], "gamepad")
    start_trial(probe)
    run_until_feedback(probe)
    continue_after_feedback(probe)
    probe.wait_screen("questionnaire")
    for item in ITEMS:  # untouched: no thumb, one colour of track, no value, "not answered" to a screen reader
        assert thumb(page, item) is None, item
        assert track_colours(page, item) == 1, item
        assert page.inner_text(f".q-item[data-item={item}] .q-value") == "–"
        assert page.get_attribute(f"#q-{item}", "aria-valuetext") == "not answered"
    page.click("#panel-action")
    assert "6 left" in page.inner_text("#panel-hint")

    box = page.locator("#q-mental").bounding_box()
    page.mouse.click(box["x"] + 0.3 * box["width"], box["y"] + box["height"] / 2)  # the mouse, at 30 %
    box = page.locator("#q-physical").bounding_box()
    page.mouse.click(box["x"] + 0.5 * box["width"], box["y"] + box["height"] / 2)  # where the value is already
    page.focus("#q-temporal")
    page.keyboard.press("ArrowLeft")  # the keys: one step down from where the slider rests
    page.focus("#q-performance")
    page.evaluate("() => { window.__pad.axes[0] = 1; }")  # the gamepad: stick right, one step
    page.wait_for_timeout(120)
    page.evaluate("() => { window.__pad.axes[0] = 0; }")
    page.wait_for_timeout(80)
    chosen = page.evaluate("() => window.hsc.page.form.answers()")
    mental = chosen["mental"]
    assert 25 <= mental <= 35 and chosen["physical"] == 50 and chosen["temporal"] == 45, chosen
    assert chosen["performance"] == 55 and chosen["effort"] is None and chosen["frustration"] is None, chosen
    for item in ITEMS[:4]:  # touched: the thumb where the value is, the value written beside it
        at = thumb(page, item)
        assert at is not None and abs(at - chosen[item] / 100) < 0.08, (item, at, chosen[item])
        assert page.inner_text(f".q-item[data-item={item}] .q-value") == str(chosen[item])
    for item in ITEMS[4:]:
        assert thumb(page, item) is None, item
    page.click("#panel-action")  # two untouched: refused, those two marked
    assert "2 left" in page.inner_text("#panel-hint")
    missing = page.eval_on_selector_all(".q-item[data-missing=true]", "(ns) => ns.map((n) => n.dataset.item)")
    assert missing == ["effort", "frustration"]
    shot(page, "questionnaire_tlx_partly")
    page.focus("#q-effort")
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")
    box = page.locator("#q-frustration").bounding_box()
    page.mouse.click(box["x"] + 0.9 * box["width"], box["y"] + box["height"] / 2)
    chosen = page.evaluate("() => window.hsc.page.form.answers()")
    page.click("#panel-action")
    probe.wait_screen("done", timeout=15)
    rows = srv.api.get(f"/api/studies/{sid}/export", params={"format": "json", "table": "questionnaires"}).json()
    stored = {a["item"]: a["value"] for a in rows if a["participant_id"] == part["id"]}
    assert stored == {k: float(v) for k, v in chosen.items()}, (stored, chosen)
    assert stored["effort"] == 60 and stored["frustration"] >= 85 and stored["mental"] == mental

"""Pure helpers: replay frames reproduce the stored states; geometry and colours."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from server.monitor.frames import attitude_wxyz, replay_frames, theta_rgb, to_scene


def test_replay_frames_reproduce_the_recorded_states(study_store):
    store, _, trials = study_store
    for st in trials:
        ticks = store.get_ticks(st.trial["id"])
        frames = replay_frames(ticks, st.trial["dt"])
        # Independent reference: the states the TrialRun itself produced while playing. Exactly:
        # the frames are those numbers read back from the store, no arithmetic between.
        np.testing.assert_array_equal(frames.x, np.array(st.run.xs))
        np.testing.assert_array_equal(frames.theta[:-1], np.array(st.run.thetas))
        np.testing.assert_allclose(frames.positions[:, 0], np.array(st.run.xs)[:, 0] / 100.0)
        np.testing.assert_allclose(frames.positions[:, 2], np.array(st.run.xs)[:, 1] / 100.0)
        np.testing.assert_array_equal(frames.positions[:, 1], 0.0)
        assert len(frames) == st.run.k + 1
        assert frames.t[-1] == pytest.approx(st.run.k * st.trial["dt"])


def test_replay_frames_refuse_gaps_and_empty():
    with pytest.raises(ValueError, match="no stored ticks"):
        replay_frames([], 0.033)
    row = {"x": [0.0] * 6, "x_next": [0.0] * 6, "theta": 1.0}
    with pytest.raises(ValueError, match="without gaps"):
        replay_frames([{**row, "k": 0}, {**row, "k": 2}], 0.033)


def test_index_at_is_the_last_frame_not_after_t(study_store):
    store, _, trials = study_store
    f = replay_frames(store.get_ticks(trials[0].trial["id"]), 0.033)
    assert f.index_at(-1.0) == 0
    assert f.index_at(0.0) == 0
    assert f.index_at(0.033 * 5 + 1e-9) == 5
    assert f.index_at(1e9) == len(f) - 1


def test_attitude_tilts_thrust_toward_minus_x_for_positive_psi():
    # xddot = -g psi: positive psi must tilt the body's up axis toward -x (scene x-z plane).
    w, x, y, z = attitude_wxyz(0.3)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(R @ [0, 0, 1], [-np.sin(0.3), 0, np.cos(0.3)], atol=1e-12)


def test_theta_colours_match_the_indicator():
    # The participant page's hybrid indicator colours, read from the condition table by hand.
    table = json.loads((Path(__file__).parents[2] / "studies" / "conditions.json").read_text())
    hybrid = next(c for c in table["conditions"] if c["name"] == "hybrid")
    colour = {s["name"]: tuple(s["color"]) for s in hybrid["indicator"]["states"]}
    assert theta_rgb(1.0) == colour["blue"] == (31, 111, 214)
    assert theta_rgb(0.5) == colour["yellow"] == (242, 197, 0)
    assert theta_rgb(0.0) == colour["red"] == (214, 39, 40)
    assert theta_rgb(0.25) == (228, 118, 20)  # halfway red -> yellow
    assert theta_rgb(None) == theta_rgb(float("nan")) == (160, 160, 160)


def test_to_scene_units():
    np.testing.assert_allclose(to_scene(np.array([512.0, 768.0, 1, 2, 3, 4])), [5.12, 0.0, 7.68])

"""A stored trial as a standalone HTML replay (viser's scene serializer; plays offline)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import viser

from core.plant import PlanarQuadrotor
from core.trial import expert_reference
from studies.study import study_expert

from .door import MonitorDoor, install
from .drawing import draw_expert, draw_trajectory, trial_title
from .frames import replay_frames
from .scene import add_field, add_quad


def export_replay_html(store, trial_id: int, path, *, fps: float = 15.0, dark_mode: bool = False) -> Path:
    """Write a standalone HTML replay of a stored trial (animated quadrotor, path, expert).

    Uses a private, short-lived viser server and its scene serializer; the file embeds
    viser's client and plays offline in any browser. ``fps``: animation frames per second of
    trial time (frames are sub-sampled from the 30 Hz ticks). Returns the path written.
    """
    if fps <= 0:
        raise ValueError(f"fps must be positive, found {fps}")
    trial = store.get_trial(trial_id)
    frames = replay_frames(store.get_ticks(trial_id), trial["dt"])
    plant = PlanarQuadrotor()
    xs_e, _ = expert_reference(plant, study_expert(store.get_study(trial["study_id"]), plant), np.array(trial["x0"]), trial["T"])
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        install(srv, MonitorDoor({"127.0.0.1"}))  # a door nobody has a link to: the scene is private
        add_field(srv, plant.params, title=f"hsc replay: {trial_title(trial)}")
        draw_trajectory(srv, "/replay/path", frames)
        draw_expert(srv, "/replay/expert", xs_e)
        quad = add_quad(srv, "/replay/quad", text=None)
        quad.pose(frames.x[0], frames.theta[0])
        ser = srv.get_scene_serializer()
        step = max(1, int(round(1.0 / (fps * trial["dt"]))))
        idx = list(range(0, len(frames), step))
        if idx[-1] != len(frames) - 1:
            idx.append(len(frames) - 1)
        for a, b in zip(idx, idx[1:] + [None]):
            quad.pose(frames.x[a], frames.theta[a])
            ser.insert_sleep((b - a) * trial["dt"] if b is not None else 1.0)
        html = ser.as_html(dark_mode=dark_mode)
    finally:
        srv.stop()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(html, encoding="utf-8")
    return out

"""What the live monitor, the replay panel and the HTML export draw alike: titles, paths."""

from __future__ import annotations

import numpy as np
import viser

from .frames import polyline_segments, theta_rgb, to_scene


def trial_title(trial: dict) -> str:
    return (f"participant {trial['participant_id']} \u00b7 trial {trial['idx']} (attempt {trial['attempt']})"
            f" \u00b7 {trial['condition']}")


def draw_trajectory(server: viser.ViserServer, name: str, frames, thickness: float = 0.02):
    """The trial's path as segments coloured by the authority of each tick."""
    seg = polyline_segments(frames.positions)
    cols = np.array([theta_rgb(t) for t in frames.theta[:-1]], np.uint8)
    cols = np.repeat(cols[:, None, :], 2, axis=1) if len(cols) else np.zeros((0, 2, 3), np.uint8)
    return server.scene.add_line_segments(name, seg, colors=cols, thickness=thickness)


def draw_expert(server: viser.ViserServer, name: str, xs_e: np.ndarray):
    return server.scene.add_line_segments(name, polyline_segments(to_scene(xs_e)), colors=(20, 20, 20),
                                          thickness=0.012)

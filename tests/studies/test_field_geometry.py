"""Issue 25: the field's geometry (walls, ground, ceiling, pad) comes from ``PlantParams``:
Fig. 6 frames its panels with it and the page gets it in ``hello.task`` (the renderer draws
from that alone: tests/web/test_field_geometry.py)."""

from __future__ import annotations

import numpy as np

from core.plant import PlanarQuadrotor, PlantParams
from studies import figures, plan

WIDE = PlantParams(x_bounds=(-700.0, 650.0), y_bounds=(0.0, 900.0), pad_half_width=150.0)


def _trajectory() -> dict:
    return {"manual": [np.array([[100.0, 600.0, 0, 0, 0, 0], [90.0, 300.0, 0, 0, 0, 0]])]}


def test_fig6_frames_each_panel_with_the_plants_field():
    for params in (PlantParams(), WIDE):
        ax = figures.fig6_figure(_trajectory(), params).axes[0]
        assert ax.get_xlim() == params.x_bounds and ax.get_ylim() == params.y_bounds
        (pad,) = [ln for ln in ax.get_lines() if ln.get_gid() == "pad"]
        np.testing.assert_array_equal(pad.get_xdata(), [-params.pad_half_width, params.pad_half_width])
        np.testing.assert_array_equal(pad.get_ydata(), [params.y_bounds[0]] * 2)
    assert figures.fig6(_trajectory(), "svg", WIDE).lstrip().startswith(b"<?xml")


def test_hello_task_carries_the_plants_field():
    task = plan.task_description(PlanarQuadrotor(WIDE), plan.default_protocol())
    assert task["x_bounds"] == [-700.0, 650.0] and task["y_bounds"] == [0.0, 900.0]
    assert task["pad_half_width"] == 150.0
    default = plan.task_description(PlanarQuadrotor(), plan.default_protocol())
    assert (default["x_bounds"], default["y_bounds"], default["pad_half_width"]) == ([-512.0, 512.0], [0.0, 768.0], 64.0)

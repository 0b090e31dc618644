"""Scene building blocks shared by the live monitor, the replay GUI and the HTML export.

Thin wrappers over ``viser`` scene calls; geometry conventions in :mod:`server.monitor.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser

from core.plant import PlantParams

from .. import authority
from .frames import PX_PER_UNIT, attitude_wxyz, polyline_segments, theta_rgb, to_scene

BODY_DIMS = (0.6, 0.16, 0.08)  # scene units (60 x 8 px in the plane of motion)
ROTOR_DIMS = (0.16, 0.16, 0.035)
ROTOR_COLOUR = (40, 40, 40)


def add_field(server: viser.ViserServer, params: PlantParams | None = None, title: str = "hsc monitor") -> None:
    """Ground, landing pad, domain bounds, title and the initial camera (looking along +y)."""
    p = params or PlantParams()
    s = server.scene
    s.set_up_direction("+z")
    (x0, x1), (y0, y1) = p.x_bounds, p.y_bounds
    x0, x1, z0, z1 = x0 / PX_PER_UNIT, x1 / PX_PER_UNIT, y0 / PX_PER_UNIT, y1 / PX_PER_UNIT
    width = x1 - x0
    s.add_grid("/field/ground", width=width + 2.0, height=3.0, plane="xy", cell_size=0.5,
               section_size=1.0, position=(0.0, 0.0, z0), plane_color=(235, 235, 228), plane_opacity=0.6)
    half = p.pad_half_width / PX_PER_UNIT
    s.add_box("/field/pad", color=(60, 60, 70), dimensions=(2 * half, 0.8, 0.03), position=(0.0, 0.0, z0 + 0.015))
    corners = np.array([[x0, 0, z0], [x1, 0, z0], [x1, 0, z1], [x0, 0, z1], [x0, 0, z0]], np.float32)
    s.add_line_segments("/field/bounds", polyline_segments(corners), colors=(90, 90, 90), thickness=0.02)
    s.add_label("/field/title", title, position=(x0, 0.0, z1 + 0.7), anchor="bottom-left",
                font_screen_scale=1.3)
    s.add_label("/field/legend", f"colour = human authority \u03b8:  {authority.legend('hybrid')}",
                position=(x0, 0.0, z1 + 0.2), anchor="bottom-left")
    # Looking along +y at the field's centre, shifted right so the GUI panel does not hide it.
    cx, cz = (x0 + x1) / 2 + 1.8, (z0 + z1) / 2
    server.initial_camera.position = (cx, -9.5, cz + 0.6)
    server.initial_camera.look_at = (cx, 0.0, cz)
    server.initial_camera.up = (0.0, 0.0, 1.0)


@dataclass
class Quad:
    """Handles of one drawn quadrotor: a frame at its position, a tilted body, a label."""

    root: viser.FrameHandle
    tilt: viser.FrameHandle
    body: viser.BoxHandle
    label: viser.LabelHandle | None
    rgb: tuple[int, int, int]

    def pose(self, x: np.ndarray | list, theta: float | None) -> None:
        self.root.position = tuple(to_scene(np.asarray(x, float)))
        self.tilt.wxyz = attitude_wxyz(x[4])
        rgb = theta_rgb(theta)
        if rgb != self.rgb:
            self.body.color = rgb
            self.rgb = rgb

    def remove(self) -> None:
        self.root.remove()


def add_quad(server: viser.ViserServer, name: str, text: str | None = None, opacity: float | None = None) -> Quad:
    """A quadrotor under scene node ``name`` (body in the theta colour, two rotors, label)."""
    s = server.scene
    root = s.add_frame(name, show_axes=False)
    tilt = s.add_frame(f"{name}/tilt", show_axes=False)
    rgb = theta_rgb(None)
    body = s.add_box(f"{name}/tilt/body", color=rgb, dimensions=BODY_DIMS, opacity=opacity)
    for side in (-1, 1):
        s.add_box(f"{name}/tilt/rotor{'lr'[side > 0]}", color=ROTOR_COLOUR, dimensions=ROTOR_DIMS,
                  position=(side * 0.3, 0.0, 0.06), opacity=opacity)
    label = None
    if text is not None:
        label = s.add_label(f"{name}/label", text, position=(0.0, 0.0, 0.3), anchor="bottom-center")
    return Quad(root, tilt, body, label, rgb)


def _box_mesh(dims, centre) -> tuple[np.ndarray, np.ndarray]:
    hx, hy, hz = (d / 2 for d in dims)
    v = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) + centre
    # Corner index = 4 * (sx > 0) + 2 * (sy > 0) + (sz > 0); two outward triangles per face.
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def quad_mesh() -> tuple[np.ndarray, np.ndarray]:
    """One quadrotor (body and two rotors) as a single mesh, for instanced drawing."""
    parts = [_box_mesh(BODY_DIMS, (0.0, 0.0, 0.0)), _box_mesh(ROTOR_DIMS, (-0.3, 0.0, 0.06)),
             _box_mesh(ROTOR_DIMS, (0.3, 0.0, 0.06))]
    verts, faces, n = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    return np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.uint32)

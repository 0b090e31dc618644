"""Pure helpers of the monitor: px -> scene units, attitude, authority colours, replay frames.

No viser, no threads, no store: everything here is testable with plain arrays.

Scene convention: 1 scene unit = 100 px, z up. The plant's horizontal position x maps to
scene x, its height y to scene z; the plane of motion is the scene's x-z plane (y = 0) and the
camera looks along +y. The attitude psi rotates the body about the scene's -y axis, so that a
positive psi tilts the thrust toward -x (the plant's ``xddot = -g psi``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from studies import conditions

from .. import authority

PX_PER_UNIT = 100.0


def to_scene(x: np.ndarray) -> np.ndarray:
    """Scene positions of states.

    Parameters
    ----------
    x : ndarray, shape (6,) or (N, 6)
        States [x, y, xdot, ydot, psi, psidot] in px, px/s, rad, rad/s.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        ``(x / 100, 0, y / 100)``.
    """
    if isinstance(x, (list, tuple)) or np.ndim(x) == 1:  # the render loop's common case, kept cheap
        return np.array((x[0] / PX_PER_UNIT, 0.0, x[1] / PX_PER_UNIT))
    x = np.asarray(x, dtype=float)
    out = np.zeros(x.shape[:-1] + (3,))
    out[..., 0] = x[..., 0] / PX_PER_UNIT
    out[..., 2] = x[..., 1] / PX_PER_UNIT
    return out


def attitude_wxyz(psi: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by psi (rad) about the scene's -y axis."""
    h = -0.5 * float(psi)
    return (float(np.cos(h)), 0.0, float(np.sin(h)), 0.0)


def theta_rgb(theta: float | None) -> tuple[int, int, int]:
    """Authority colour: red (0) -> yellow (0.5) -> blue (1), linear in between, as the page's
    hybrid indicator (both from the condition registry, :mod:`studies.conditions`).

    ``None`` or NaN (no authority yet, e.g. during the countdown) is grey. Theta is
    quantised to steps of 1/200 (invisible) so that colours come from a small cache.
    """
    if theta is None or not np.isfinite(theta):
        return (160, 160, 160)
    return _theta_rgb_q(int(round(min(max(float(theta), 0.0), 1.0) * 200)))


@lru_cache(maxsize=256)
def _theta_rgb_q(q: int) -> tuple[int, int, int]:
    t = q / 200
    stops = authority.theta_stops("hybrid")  # the participant page's hybrid colours (studies/conditions.json)
    for (t0, c0), (t1, c1) in zip(stops, stops[1:]):
        if t <= t1:
            a = (t - t0) / (t1 - t0)
            # half up, as the page's Math.round (Python's round() goes half to even)
            return tuple(int(np.floor(v0 + a * (v1 - v0) + 0.5)) for v0, v1 in zip(c0, c1))
    return stops[-1][1]


def condition_rgb(condition: str) -> tuple[int, int, int]:
    """The condition's colour (the figures' too): :func:`studies.conditions.appearance`."""
    return conditions.appearance(condition)[0]


def condition_colour_name(condition: str) -> str:
    return conditions.appearance(condition)[1]


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """Consecutive points (N, 3) as line segments (N - 1, 2, 3) for ``add_line_segments``."""
    p = np.asarray(points, dtype=np.float32)
    if len(p) < 2:
        return np.zeros((0, 2, 3), np.float32)
    seg = np.empty((len(p) - 1, 2, 3), np.float32)
    seg[:, 0], seg[:, 1] = p[:-1], p[1:]
    return seg


@dataclass(frozen=True)
class ReplayFrames:
    """A stored trial as frames 0..N: the states x_0..x_N (N ticks), their times and authority.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Time of frame k, ``k * dt`` (s): the replay clock, independent of recorded jitter.
    x : ndarray, shape (N + 1, 6)
        State at frame k; the last one is the last tick's ``x_next``.
    theta : ndarray, shape (N + 1,)
        Authority applied at tick k; the last frame repeats the last tick's.
    positions : ndarray, shape (N + 1, 3)
        Scene positions (:func:`to_scene`).
    psi : ndarray, shape (N + 1,)
        Attitude, rad.
    """

    t: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    positions: np.ndarray
    psi: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def index_at(self, time: float) -> int:
        """The frame shown at replay time ``time`` (s): the last frame with t <= time."""
        return int(np.clip(np.searchsorted(self.t, time, side="right") - 1, 0, len(self.t) - 1))


def replay_frames(ticks: list[dict], dt: float) -> ReplayFrames:
    """Frames of a trial from its stored tick rows (``Store.get_ticks``), in k order.

    Raises ValueError when there are no ticks or the k sequence has a gap (a replay
    would silently skip time).
    """
    if not ticks:
        raise ValueError("the trial has no stored ticks; nothing to replay")
    ks = np.array([r["k"] for r in ticks])
    if ks[0] != 0 or np.any(np.diff(ks) != 1):
        gaps = np.flatnonzero(np.diff(ks) != 1)
        raise ValueError(f"tick indices must run 0, 1, 2, ... without gaps; found k[0] = {ks[0]}"
                         f" and {len(gaps)} gap(s)")
    x = np.array([r["x"] for r in ticks] + [ticks[-1]["x_next"]], dtype=float)
    theta = np.array([r["theta"] for r in ticks] + [ticks[-1]["theta"]], dtype=float)
    t = np.arange(len(x)) * float(dt)
    return ReplayFrames(t=t, x=x, theta=theta, positions=to_scene(x), psi=x[:, 4].copy())

"""The participant page's keyboard path, reproduced: held keys -> stick -> plant input.

One definition, ``web/keyboard.json``, is read by the page (``web/input.js``,
``web/controls.js``) and here (:meth:`Keyboard.from_dict`; the caller reads the file, this
module does no I/O), so the simulated keyboard pilots (:mod:`core.pilots`) fly exactly what a
participant flies. ``tests/web/test_controls.py`` checks the page's modules against this one
in Chromium.

* **Ramp** (:func:`approach`, per animation frame): a held key's axis jumps to ``start``, then
  grows by ``(cap - start) / rise_s`` per second up to ``cap`` (the longer the hold, the larger
  the input); a released (or reversed) axis returns to 0 at ``1 / fall_s`` per second.
  A key pressed and let go between two frames counts as held for one frame (a quick tap on a
  30 fps page is not lost); the simulated pilots act once a frame, so they never need that.
* **Mapping** (:func:`stick_to_u`, as ``web/controls.js``): stick right -> ``u_x = -right``
  (``xddot = -g psi``: the input that moves the craft right), ``invert_x`` keeps the raw
  torque; up -> ``u_y = +up``.
* **Levelling on release** (:func:`releases`, :func:`level_input`): while the horizontal axis
  is 0 (no key held and the ramp back at 0) the page flags its input ``level``, and the
  server's tick applies ``u_x = clip(-(kp psi + kd psidot), +-limit)`` from the tick's own
  state, so the craft returns to level instead of turning on. On the server, not the page: the
  page's newest state is a round trip old, and a levelling loop through that delay lost most
  landings at 100-200 ms round trips (docs/participant.md, *Keyboard*). It is part of the human
  input path: the stored ``u_h`` includes it and each tick stores whether it applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = ("x", "y")
SNAP = 1e-9  # an axis this close to 0 on its way back is 0 (as web/input.js)


def _number(d: dict, key: str, where: str, lo: float, hi: float) -> float:
    if key not in d:
        raise ValueError(f"{where} needs {key!r}")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
        raise ValueError(f"{where}.{key} must be a number in [{lo}, {hi}], found {v!r}")
    return float(v)


def _known(d, known: set[str], where: str) -> dict:
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a table, found {type(d).__name__}")
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {where}; known: {sorted(known)}")
    return d


@dataclass(frozen=True)
class Ramp:
    """One axis's ramp (dimensionless stick units, seconds)."""

    start: float  # stick deflection the moment a key goes down, in [0, cap]
    rise_s: float  # s from start to cap while held (0: at once)
    cap: float  # largest deflection a held key reaches, in (0, 1]
    fall_s: float  # s from full deflection back to 0 after release (0: at once)

    @classmethod
    def from_dict(cls, d: dict, where: str) -> Ramp:
        _known(d, {"start", "rise_s", "cap", "fall_s"}, where)
        cap = _number(d, "cap", where, 1e-3, 1.0)
        return cls(start=_number(d, "start", where, 0.0, cap), rise_s=_number(d, "rise_s", where, 0.0, 10.0),
                   cap=cap, fall_s=_number(d, "fall_s", where, 0.0, 10.0))


@dataclass(frozen=True)
class Levelling:
    """Attitude levelling while the horizontal axis is released: ``u_x = -(kp psi + kd psidot)``."""

    kp: float  # input per rad of tilt
    kd: float  # input per rad/s of rotation
    limit: float  # |u_x| at most this, in (0, 1]

    @classmethod
    def from_dict(cls, d: dict, where: str) -> Levelling:
        _known(d, {"kp", "kd", "limit"}, where)
        return cls(kp=_number(d, "kp", where, 0.0, 20.0), kd=_number(d, "kd", where, 0.0, 20.0),
                   limit=_number(d, "limit", where, 1e-3, 1.0))


@dataclass(frozen=True)
class Keyboard:
    """The page's keyboard: key codes -> (axis, sign), a ramp per axis, optional levelling."""

    keys: dict  # KeyboardEvent.code -> (axis index 0 = x / 1 = y, sign +-1)
    ramps: tuple[Ramp, Ramp]  # (x, y)
    levelling: Levelling | None = None

    @classmethod
    def from_dict(cls, d: dict) -> Keyboard:
        """From ``web/keyboard.json``'s content; unknown keys and bad values are errors naming them."""
        _known(d, {"about", "keys", "ramp", "level_on_release"}, "keyboard.json")
        keys = {}
        for code, spec in _known(d.get("keys"), set(d.get("keys") or {}), "keyboard.json keys").items():
            if (not isinstance(spec, list) or len(spec) != 2 or spec[0] not in AXES or spec[1] not in (-1, 1)):
                raise ValueError(f"keyboard.json keys.{code} must be [\"x\" or \"y\", 1 or -1], found {spec!r}")
            keys[code] = (AXES.index(spec[0]), int(spec[1]))
        if not keys:
            raise ValueError("keyboard.json needs at least one key in 'keys'")
        ramp = _known(d.get("ramp"), set(AXES), "keyboard.json ramp")
        ramps = tuple(Ramp.from_dict(ramp.get(a, {}), f"keyboard.json ramp.{a}") for a in AXES)
        level = d.get("level_on_release")
        return cls(keys=keys, ramps=ramps,
                   levelling=None if level is None else Levelling.from_dict(level, "keyboard.json level_on_release"))

    def describe(self) -> dict:
        """What the session's meta records about the keyboard (as web/controls.js's describe)."""
        return {"ramp": {a: vars(r) for a, r in zip(AXES, self.ramps)},
                "level_on_release": None if self.levelling is None else vars(self.levelling)}


def approach(value: float, target: float, dt: float, ramp: Ramp) -> float:
    """One frame of ``dt`` s of an axis toward the held keys' ``target`` in {-1, 0, 1} (web/input.js)."""
    if target != 0 and (value == 0 or (value > 0) == (target > 0)):  # held, on its own side
        m = abs(value)
        grow = np.inf if ramp.rise_s <= 0 else dt * (ramp.cap - ramp.start) / ramp.rise_s
        return float(np.sign(target) * min(ramp.cap, max(m, ramp.start) + grow))
    left = abs(value) - (np.inf if ramp.fall_s <= 0 else dt / ramp.fall_s)  # released or reversed: to 0 first
    return float(np.sign(value) * left) if left > SNAP else 0.0  # a rounding residue is 0: released means 0


class KeyRamp:
    """The two keyboard axes of the page, (right, up), ramped per animation frame."""

    def __init__(self, keyboard: Keyboard) -> None:
        self.keyboard = keyboard
        self.axes = np.zeros(2)

    def reset(self) -> None:
        self.axes = np.zeros(2)

    def frame(self, target: np.ndarray, dt: float) -> np.ndarray:
        """Advance one frame of ``dt`` s toward the held keys' ``target`` (2,) in {-1, 0, 1}."""
        self.axes = np.array([approach(float(v), float(t), dt, r)
                              for v, t, r in zip(self.axes, target, self.keyboard.ramps)])
        return self.axes


def stick_to_u(stick: np.ndarray, invert_x: bool = False) -> np.ndarray:
    """Stick (right, up) -> plant input (u_x, u_y), as web/controls.js does.

    Default ``u_x = -right`` (stick right tilts the craft right, ``psi < 0``, and
    ``xddot = -g psi > 0`` moves it right); ``invert_x``: ``u_x = +right`` (raw torque).
    """
    s = np.asarray(stick, float)
    return np.array([s[0] if invert_x else -s[0], s[1]])


def level_input(u: np.ndarray, level: bool, x: np.ndarray, levelling: Levelling | None) -> np.ndarray:
    """The human input a tick applies: the page's ``u``, levelled on release (the server does this).

    Parameters
    ----------
    u : ndarray, shape (2,)
        The page's input (:func:`stick_to_u` of the stick).
    level : bool
        The page's flag: the keyboard's horizontal axis is released (:func:`releases`).
    x : ndarray, shape (6,)
        The state at the tick (px, px/s, rad, rad/s).
    levelling : Levelling or None
        The keyboard's levelling; None: ``u`` as it is.

    Returns
    -------
    ndarray, shape (2,)
        ``u`` with ``u_x = clip(-(kp psi + kd psidot), +-limit)`` when ``level``.
    """
    if levelling is None or not level:
        return np.asarray(u, float)
    ux = -(levelling.kp * float(x[4]) + levelling.kd * float(x[5]))
    return np.array([min(levelling.limit, max(-levelling.limit, ux)), float(u[1])])


def releases(stick: np.ndarray, keyboard: Keyboard) -> bool:
    """The page's ``level`` flag for a keyboard stick: levelling on and the horizontal axis at 0."""
    return keyboard.levelling is not None and float(stick[0]) == 0.0


def held_impulse(hold_s: float, ramp: Ramp) -> float:
    """Integral of the ramped axis (axis-seconds) after holding a key ``hold_s`` s, then letting go."""
    r, s, c, f = max(ramp.rise_s, 0.0), ramp.start, ramp.cap, max(ramp.fall_s, 0.0)
    if r <= 0 or hold_s >= r:  # start, up to cap in r s, then flat at cap
        peak, up = c, (s + c) / 2.0 * r + c * (hold_s - r) if r > 0 else c * hold_s
    else:  # let go on the way up
        peak = s + (c - s) * hold_s / r
        up = (s + peak) / 2.0 * hold_s
    return up + peak * peak * f / 2.0  # and the way back down (1 / fall_s per second)


def hold_for(impulse: float, ramp: Ramp, longest: float) -> float:
    """The hold (s) whose :func:`held_impulse` is ``impulse`` (bisection), at most ``longest``."""
    lo, hi = 0.0, longest
    if held_impulse(hi, ramp) <= impulse:
        return hi
    for _ in range(40):
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if held_impulse(mid, ramp) < impulse else (lo, mid)
    return hi

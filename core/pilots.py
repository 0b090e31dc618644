"""A scripted naive keyboard pilot, and the participant page's keyboard path reproduced.

Used to decide, from measurements, whether the page's keyboard ramp lets a person who has
read the instruction screen land (issue 13). Two parts:

* :class:`KeyRamp` and :func:`stick_to_u` reproduce ``web/input.js`` (a held key moves its
  axis toward +-1 at ``1 / rise_s`` per second, a released one back to 0 at ``1 / fall_s``,
  once per animation frame) and ``web/controls.js`` (stick right -> ``u_x = -1``, the input
  that moves the craft right, since ``xddot = -g psi``; ``invert_x`` keeps the raw torque).
  ``tests/web`` checks both against the page's own modules in Chromium.
* :class:`NaivePilot` does what the instruction screen says, with a human's reaction delay,
  perception thresholds and only four keys: steer toward the pad, tap the other way when it
  sees the craft tilting (to stop the rotation), hold Down to descend, ease off near the
  ground. It thinks in *stick* directions (right / up), never in torques.

:func:`fly_keyboard_trial` runs one manual trial the way the live platform does: the page
polls the keys every animation frame (60 Hz), the server's 30 Hz tick uses the newest input.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .arbiter import Manual
from .plant import PlanarQuadrotor
from .trial import TrialRun

#: The page's keyboard ramp (web/input.js KEY_RISE_S / KEY_FALL_S), s.
KEY_RISE_S = 0.05
KEY_FALL_S = 0.025
FRAME_S = 1.0 / 60.0  # animation frame of a 60 Hz display


def approach(value: float, target: float, dt: float, rise_s: float, fall_s: float) -> float:
    """One frame of the ramp, as ``approach`` in web/input.js (rise_s = 0: a step)."""
    toward0 = abs(target) < abs(value) or (value != 0 and np.sign(target) != np.sign(value))
    s = fall_s if toward0 else rise_s
    step = dt / s if s > 0 else np.inf
    if abs(target - value) <= step:
        return float(target)
    return float(value + np.sign(target - value) * step)


class KeyRamp:
    """The two keyboard axes of the page: (right, up) in [-1, 1], ramped per frame."""

    def __init__(self, rise_s: float = KEY_RISE_S, fall_s: float = KEY_FALL_S) -> None:
        if rise_s < 0 or fall_s < 0:
            raise ValueError(f"ramp times must be >= 0 s, found rise {rise_s}, fall {fall_s}")
        self.rise_s, self.fall_s = float(rise_s), float(fall_s)
        self.axes = np.zeros(2)

    def reset(self) -> None:
        self.axes = np.zeros(2)

    def frame(self, target: np.ndarray, dt: float) -> np.ndarray:
        """Advance one animation frame of ``dt`` s toward the held keys' ``target`` (2,)."""
        self.axes = np.array([approach(v, float(t), dt, self.rise_s, self.fall_s)
                              for v, t in zip(self.axes, target)])
        return self.axes


def stick_to_u(stick: np.ndarray, invert_x: bool = False) -> np.ndarray:
    """Stick (right, up) -> plant input (u_x, u_y), as web/controls.js does.

    Default: ``u_x = -right`` (stick right tilts the craft right, ``psi < 0``, and
    ``xddot = -g psi > 0`` moves it right); ``invert_x``: ``u_x = +right`` (raw torque).
    """
    s = np.asarray(stick, float)
    return np.array([s[0] if invert_x else -s[0], s[1]])


def held_impulse(hold_s: float, rise_s: float, fall_s: float) -> float:
    """Integral of the ramped axis (axis-seconds) after holding a key ``hold_s`` s, then letting go."""
    if rise_s <= 0 or hold_s >= rise_s:  # ramp to 1 (a triangle), then flat at 1
        peak, up = 1.0, hold_s - max(rise_s, 0.0) / 2.0
    else:  # let go on the way up
        peak, up = hold_s / rise_s, hold_s * hold_s / (2.0 * rise_s)
    return up + peak * peak * max(fall_s, 0.0) / 2.0  # and the way back down


def hold_for(impulse: float, rise_s: float, fall_s: float, longest: float) -> float:
    """The hold (s) whose :func:`held_impulse` is ``impulse`` (bisection), at most ``longest``."""
    lo, hi = 0.0, longest
    if held_impulse(hi, rise_s, fall_s) <= impulse:
        return hi
    for _ in range(40):
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if held_impulse(mid, rise_s, fall_s) < impulse else (lo, mid)
    return hi


@dataclass(frozen=True)
class PilotParams:
    """What the naive pilot does and how well it perceives and acts (px, s, rad).

    Defaults model someone who has read the instruction screen and flown the practice
    block: aims for a horizontal speed toward the pad that shrinks as the pad nears, a
    gentle lean, a descent that slows near the ground; acts in taps and holds whose length
    it judges from what it wants to change ("move and wait"), with a 0.25 s reaction delay,
    a 30 % error in its sense of how much a tap does, and 10 % noise on what it sees.
    """

    delay: float = 0.25  # s between seeing a state and the key change it causes
    delay_jitter: float = 0.05  # s, std of the per-trial delay
    decide_every: float = 0.1  # s between looks when nothing needs doing
    feel_error: float = 0.3  # log-std of the pilot's sense of a tap's effect (per trial)
    noise: float = 0.1  # relative error of perceived speeds and rates
    shortest_tap: float = 0.05  # s
    hold_error: float = 0.2  # relative error of a key hold's length (motor timing)
    hold_jitter: float = 0.02  # s, std of a key hold's length on top of that
    longest_hold: float = 0.8  # s
    cruise_speed: float = 120.0  # px/s toward the pad, at most
    approach_gain: float = 0.5  # 1/s: wanted speed = gain * distance (slower near the pad)
    speed_gain: float = 1.5  # 1/s: wanted lean per speed error, as an acceleration
    max_tilt: float = 0.2  # rad the pilot is willing to lean (11 deg)
    tilt_gain: float = 2.5  # 1/s: wanted rotation rate per lean error
    max_rate: float = 0.6  # rad/s the pilot lets the craft rotate
    rate_deadband: float = 0.1  # rad/s of rotation the pilot does not react to
    descent_high: float = 100.0  # px/s of descent wanted high up
    descent_low: float = 40.0  # px/s of descent wanted at the ground
    descent_gain: float = 0.15  # 1/s: wanted descent speed falls with height
    vertical_deadband: float = 12.0  # px/s


class NaivePilot:
    """A rule-following keyboard pilot (see the module docstring). Returns held keys.

    Parameters
    ----------
    params : PilotParams
    rng : numpy.random.Generator
        Perception noise, the per-trial reaction delay and feel for the keys.
    ramp : KeyRamp
        The keyboard it flies with (the pilot has learnt its feel, up to ``feel_error``).
    plant : PlanarQuadrotor
        How strongly the craft answers (the pilot's intuition, from the practice block).
    """

    def __init__(self, params: PilotParams, rng: np.random.Generator, ramp: KeyRamp | None = None,
                 plant: PlanarQuadrotor | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (seed it for reproducibility)")
        plant = plant or PlanarQuadrotor()
        self.p, self.rng, self.ramp = params, rng, ramp or KeyRamp()
        self.g, self.gain = plant.params.g, np.array([plant.params.b_psi, plant.params.a_y])
        self.reset()

    def reset(self) -> None:
        p = self.p
        self.delay = max(0.05, p.delay + p.delay_jitter * self.rng.standard_normal())
        self.feel = np.exp(p.feel_error * self.rng.standard_normal(2))  # per axis
        self.seen: deque[tuple[float, np.ndarray]] = deque()
        self.keys = np.zeros(2)
        self.release = np.zeros(2)  # time each axis's key is let go
        self.next_look = np.zeros(2)  # time each axis is looked at again

    def _perceived(self, t: float) -> np.ndarray | None:
        while len(self.seen) > 1 and self.seen[1][0] <= t - self.delay:
            self.seen.popleft()
        if not self.seen or self.seen[0][0] > t - self.delay:
            return None
        return self.seen[0][1]

    def wanted(self, x: np.ndarray) -> np.ndarray:
        """Change wanted now in (rotation rate to the right, upward speed), from a seen state."""
        p, n = self.p, lambda v: v * (1.0 + p.noise * self.rng.standard_normal())
        # Horizontal, in stick terms: lean right (= -psi) to move right.
        lean, lean_rate, vx = -x[4], n(-x[5]), n(x[2])
        want_v = float(np.clip(p.approach_gain * -x[0], -p.cruise_speed, p.cruise_speed))
        want_lean = float(np.clip(p.speed_gain * (want_v - vx) / self.g, -p.max_tilt, p.max_tilt))
        want_rate = float(np.clip(p.tilt_gain * (want_lean - lean), -p.max_rate, p.max_rate))
        # Vertical: descend fast high up, slowly near the ground.
        want_vy = -float(np.clip(p.descent_low + p.descent_gain * x[1], p.descent_low, p.descent_high))
        return np.array([want_rate - lean_rate, want_vy - n(x[3])])

    def keys_at(self, t: float, shown: np.ndarray) -> np.ndarray:
        """Held keys (right, up) in {-1, 0, 1} at time ``t`` s, given the state ``shown`` now."""
        self.seen.append((t, np.array(shown, float)))
        p = self.p
        for i in range(2):
            if self.keys[i] != 0 and t >= self.release[i]:
                self.keys[i] = 0.0
        looks = [i for i in range(2) if self.keys[i] == 0 and t >= self.next_look[i]]
        if not looks:
            return self.keys
        x = self._perceived(t)
        if x is None:
            return self.keys
        change = self.wanted(x)
        deadband = (p.rate_deadband, p.vertical_deadband)
        for i in looks:
            if abs(change[i]) <= deadband[i]:
                self.next_look[i] = t + p.decide_every
                continue
            hold = hold_for(abs(change[i]) / (self.gain[i] * self.feel[i]), self.ramp.rise_s, self.ramp.fall_s,
                            p.longest_hold)
            hold *= 1.0 + p.hold_error * self.rng.standard_normal()
            hold = max(hold + p.hold_jitter * self.rng.standard_normal(), p.shortest_tap)
            self.keys[i] = np.sign(change[i])
            self.release[i] = t + hold
            self.next_look[i] = t + hold + self.delay  # then look at what the tap did
        return self.keys


def fly_keyboard_trial(plant: PlanarQuadrotor, pilot: NaivePilot, x0: np.ndarray, T: int = 300,
                       ramp: KeyRamp | None = None, invert_x: bool = False, frame_s: float = FRAME_S) -> TrialRun:
    """One manual trial with ``pilot`` on the page's keyboard path; returns the finished run.

    Each animation frame the pilot sees the newest state (the page draws the last tick) and
    holds keys; the ramp advances one frame; each 30 Hz tick uses the newest frame's input.
    """
    ramp = ramp or KeyRamp()
    ramp.reset()
    pilot.reset()
    run = TrialRun(plant, Manual(plant), np.asarray(x0, float), T)
    t, dt = 0.0, plant.dt
    u = np.zeros(2)
    while not run.done:
        tick_at = run.k * dt
        while t <= tick_at + 1e-12:
            u = stick_to_u(ramp.frame(pilot.keys_at(t, run.x), frame_s), invert_x)
            t += frame_s
        run.step(u)
    return run

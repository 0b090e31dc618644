"""Scripted keyboard and gamepad pilots of three skills, failing the way people fail.

Used to decide, from measurements, what a keyboard participant needs (issue 22;
docs/participant.md, *Keyboard*). A pilot sees the state as the page draws it, after its own
reaction delay and with perception noise, and thinks in *stick* directions (right / up), never
in torques. What it wants to change, and how it acts on it, depends on its skill:

* ``first-timer`` thinks in drift: it pushes toward the pad until it *sees* the craft drifting
  toward it at the speed it wants, and the other way when the drift is too fast. It does not
  know that the craft keeps turning after a key is let go, so it over-rotates (the issue's
  scripted first-timer ends pinned at a wall at ~80 deg).
* ``learning`` has learnt to tap, but thinks in lean: it taps for the lean it wants for the
  drift it wants (tap lengths judged with a 50 % error, 0.3 s reaction delay) and sees the
  turning that goes on only through the lean overshooting.
* ``practiced`` (the instruction screen followed, the practice block flown) thinks in turning:
  it taps to start and to stop the rotation, with tap lengths it judges from its feel for the
  keys (30 % error), and reacts to what each tap did.

On the keyboard an action is a key held (``{-1, 0, 1}`` per axis; the page's ramp makes the
stick, :mod:`core.keyboard`): ``practiced`` and ``learning`` judge how long to hold, the
``first-timer`` holds until it sees the change. On a gamepad it is a stick deflection proportional to the change
wanted (with its own feel and an AR(1) tremor), updated every frame. :mod:`core.flight` flies
either through the page's timing path.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from .keyboard import Ramp, hold_for
from .plant import PlanarQuadrotor

THINKS_IN = ("drift", "lean", "rate")


@dataclass(frozen=True)
class PilotParams:
    """What a pilot wants, and how well it perceives and acts (px, s, rad).

    The defaults are the ``practiced`` pilot's (see :data:`SKILLS` for the others).
    """

    thinks_in: str = "rate"  # drift | lean | rate (module docstring)
    judges_taps: bool = True  # keyboard: judge a hold's length from feel (else hold until seen)
    delay: float = 0.25  # s between seeing a state and the key change it causes
    delay_jitter: float = 0.05  # s, std of the per-trial delay
    decide_every: float = 0.1  # s between looks when nothing needs doing
    feel_error: float = 0.3  # log-std of the pilot's sense of an input's effect (per trial and axis)
    noise: float = 0.1  # relative error of perceived speeds and rates
    shortest_tap: float = 0.05  # s
    hold_error: float = 0.2  # relative error of a judged hold's length (motor timing)
    hold_jitter: float = 0.02  # s, std of a hold's length on top of that
    longest_hold: float = 0.8  # s a key is held at most
    cruise_speed: float = 120.0  # px/s toward the pad, at most
    approach_gain: float = 0.5  # 1/s: wanted speed = gain * distance (slower near the pad)
    speed_gain: float = 1.5  # 1/s: wanted lean per speed error, as an acceleration
    max_tilt: float = 0.2  # rad the pilot is willing to lean (11 deg)
    tilt_gain: float = 2.5  # 1/s: wanted rotation rate per lean error
    max_rate: float = 0.6  # rad/s the pilot lets the craft rotate
    deadband: float = 0.1  # what the pilot does not react to, in its horizontal quantity
    descent_high: float = 100.0  # px/s of descent wanted high up
    descent_low: float = 40.0  # px/s of descent wanted at the ground
    descent_gain: float = 0.15  # 1/s: wanted descent speed falls with height
    vertical_deadband: float = 12.0  # px/s
    act_s: float = 0.3  # gamepad: s over which a deflection should make the wanted change
    tremor_std: float = 0.05  # gamepad: stationary std of the stick tremor
    tremor_corr: float = 0.9  # gamepad: AR(1) coefficient per frame

    def __post_init__(self) -> None:
        if self.thinks_in not in THINKS_IN:
            raise ValueError(f"thinks_in must be one of {THINKS_IN}, found {self.thinks_in!r}")
        if not 0.0 < self.delay <= 1.0 or self.longest_hold <= 0 or self.act_s <= 0:
            raise ValueError(f"need 0 < delay <= 1 s, longest_hold > 0 and act_s > 0, found {self.delay}, "
                             f"{self.longest_hold}, {self.act_s}")


#: The three skills (module docstring). Deadbands are in the pilot's own quantity: px/s of
#: drift, rad of lean, rad/s of turning.
SKILLS = {
    "first-timer": PilotParams(thinks_in="drift", judges_taps=False, delay=0.3, feel_error=0.6, deadband=15.0,
                               longest_hold=1.5, descent_high=120.0, vertical_deadband=15.0, tremor_std=0.08),
    "learning": PilotParams(thinks_in="lean", delay=0.3, feel_error=0.5, deadband=0.05, longest_hold=0.5,
                            tremor_std=0.06),
    "practiced": PilotParams(),
}


def skill(name: str, **changes) -> PilotParams:
    """The parameters of a skill in :data:`SKILLS`, with ``changes`` applied."""
    if name not in SKILLS:
        raise ValueError(f"unknown pilot skill {name!r}; known: {sorted(SKILLS)}")
    return replace(SKILLS[name], **changes)


class Pilot:
    """One pilot (see the module docstring): :meth:`keys_at` on a keyboard, :meth:`stick_at` on a pad.

    Parameters
    ----------
    params : PilotParams
    rng : numpy.random.Generator
        Perception noise, the per-trial delay, feel and timing errors, tremor.
    ramps : tuple of 2 Ramp, optional
        The keyboard it flies with (its feel for a hold's effect, for judged taps).
    plant : PlanarQuadrotor, optional
        How strongly the craft answers (the pilot's intuition, from the practice block).
    """

    def __init__(self, params: PilotParams, rng: np.random.Generator, ramps: tuple[Ramp, Ramp] | None = None,
                 plant: PlanarQuadrotor | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (seed it for reproducibility)")
        plant = plant or PlanarQuadrotor()
        self.p, self.rng = params, rng
        self.ramps = ramps or (Ramp(0.0, 0.0, 1.0, 0.0),) * 2
        g, b, a = plant.params.g, plant.params.b_psi, plant.params.a_y
        self.g = g
        # Change of the pilot's quantity per axis-second of full input: turning rad/s (rate),
        # lean rad per s of holding at the rate a hold builds (lean), drift px/s (drift); up px/s.
        self.gain = np.array([{"rate": b, "lean": b * params.act_s, "drift": g * b * params.act_s ** 2}[params.thinks_in],
                              a])
        self.reset()

    def reset(self) -> None:
        p = self.p
        self.delay = max(0.05, p.delay + p.delay_jitter * self.rng.standard_normal())
        self.feel = np.exp(p.feel_error * self.rng.standard_normal(2))  # per axis
        self.seen: deque[tuple[float, np.ndarray]] = deque()
        self.keys = np.zeros(2)
        self.release = np.full(2, np.inf)  # judged holds: when each axis's key is let go
        self.until = np.zeros(2)  # holds until seen: the sign of the change being made (0: none)
        self.next_look = np.zeros(2)
        self.tremor = self.rng.standard_normal(2) * p.tremor_std

    def _perceived(self, t: float, shown: np.ndarray) -> np.ndarray | None:
        self.seen.append((t, np.array(shown, float)))
        while len(self.seen) > 1 and self.seen[1][0] <= t - self.delay:
            self.seen.popleft()
        if self.seen[0][0] > t - self.delay:
            return None
        return self.seen[0][1]

    def wanted(self, x: np.ndarray) -> np.ndarray:
        """The change wanted now (horizontal in the pilot's quantity, upward speed px/s), from a seen state."""
        p, n = self.p, lambda v: v * (1.0 + p.noise * self.rng.standard_normal())
        lean, lean_rate, vx = -x[4], n(-x[5]), n(x[2])  # lean right (= -psi) moves right
        want_v = float(np.clip(p.approach_gain * -x[0], -p.cruise_speed, p.cruise_speed))
        want_vy = -float(np.clip(p.descent_low + p.descent_gain * x[1], p.descent_low, p.descent_high))
        vertical = want_vy - n(x[3])
        if p.thinks_in == "drift":
            return np.array([want_v - vx, vertical])
        want_lean = float(np.clip(p.speed_gain * (want_v - vx) / self.g, -p.max_tilt, p.max_tilt))
        if p.thinks_in == "lean":
            return np.array([want_lean - n(lean), vertical])
        want_rate = float(np.clip(p.tilt_gain * (want_lean - lean), -p.max_rate, p.max_rate))
        return np.array([want_rate - lean_rate, vertical])

    def keys_at(self, t: float, shown: np.ndarray) -> np.ndarray:
        """Held keys (right, up) in {-1, 0, 1} at time ``t`` s, given the state ``shown`` now."""
        p = self.p
        x = self._perceived(t, shown)
        change = None if x is None else self.wanted(x)
        deadband = (p.deadband, p.vertical_deadband)
        for i in range(2):
            if self.keys[i] == 0:
                continue
            held_too_long = t >= self.release[i]
            seen_done = self.until[i] != 0 and change is not None and self.until[i] * change[i] <= deadband[i] / 2
            if held_too_long or seen_done:
                self.keys[i], self.until[i] = 0.0, 0.0
                self.release[i] = np.inf
                self.next_look[i] = t + (self.delay if p.judges_taps else p.decide_every)
        if change is None:
            return self.keys
        for i in range(2):
            if self.keys[i] != 0 or t < self.next_look[i]:
                continue
            if abs(change[i]) <= deadband[i]:
                self.next_look[i] = t + p.decide_every
                continue
            self.keys[i] = np.sign(change[i])
            judged = p.judges_taps
            if judged:
                hold = hold_for(abs(change[i]) / (self.gain[i] * self.feel[i]), self.ramps[i], p.longest_hold)
                hold *= 1.0 + p.hold_error * self.rng.standard_normal()
            else:
                hold = p.longest_hold
                self.until[i] = self.keys[i]
            self.release[i] = t + max(hold + p.hold_jitter * self.rng.standard_normal(), p.shortest_tap)
        return self.keys

    def stick_at(self, t: float, shown: np.ndarray, frame_s: float) -> np.ndarray:
        """Gamepad stick (right, up) in [-1, 1]^2 at time ``t`` s: proportional to the change wanted."""
        p = self.p
        c = p.tremor_corr
        self.tremor = c * self.tremor + np.sqrt(1.0 - c * c) * p.tremor_std * self.rng.standard_normal(2)
        x = self._perceived(t, shown)
        if x is None:
            return np.clip(self.tremor, -1.0, 1.0)
        change = self.wanted(x)
        change[np.abs(change) <= np.array([p.deadband, p.vertical_deadband]) / 2] = 0.0
        return np.clip(change / (self.gain * self.feel * p.act_s) + self.tremor, -1.0, 1.0)

"""One manual trial flown by a scripted pilot through the participant page's timing path.

The page polls the input once per animation frame (60 Hz) and sends it; the server's 30 Hz
tick ``k`` (at ``k dt``) uses the newest input that has *arrived* by then (half a round trip
after it was sent) and sends the next state, which arrives half a round trip later. The page
draws one tick in the past, interpolating between the last two states by their arrival times
(``web/renderer.js`` ``stateAt``): that drawn state is what the pilot sees. The keyboard's
levelling on release is applied at the tick to the tick's state, as the server does
(:func:`core.keyboard.level_input`).
With ``latency_s = 0`` and ``drawn = False`` this is the path without a network or a
renderer (the pilot sees each tick's state at once).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .arbiter import Manual
from .keyboard import Keyboard, KeyRamp, level_input, releases, stick_to_u
from .pilots import Pilot
from .plant import PlanarQuadrotor
from .trial import TrialRun

FRAME_S = 1.0 / 60.0  # animation frame of a 60 Hz display


@dataclass(frozen=True)
class PagePath:
    """The timing between the pilot and the plant (s)."""

    frame_s: float = FRAME_S  # animation frame
    latency_s: float = 0.0  # one way, page <-> server (half the round trip)
    drawn: bool = True  # the pilot sees the renderer's interpolated state (False: the newest state)
    level_on: str = "server"  # where the levelling reads the state: the tick's ("server"), or the
    #                           newest the page has received ("page", the design measured against)

    def __post_init__(self) -> None:
        if not 0.0 < self.frame_s <= 0.1 or not 0.0 <= self.latency_s <= 1.0:
            raise ValueError(f"need 0 < frame_s <= 0.1 s and 0 <= latency_s <= 1 s, found {self.frame_s}, "
                             f"{self.latency_s}")
        if self.level_on not in ("server", "page"):
            raise ValueError(f"level_on must be 'server' or 'page', found {self.level_on!r}")


def drawn_state(now: float, prev: tuple[float, np.ndarray] | None, cur: tuple[float, np.ndarray],
                tick_s: float) -> np.ndarray:
    """What ``web/renderer.js`` draws at ``now``: ``(arrival s, state (6,))`` of the last two states."""
    if prev is None:
        return cur[1]
    span = max(1e-3, cur[0] - prev[0], tick_s * 0.5)
    f = min(1.0, max(0.0, (now - cur[0]) / span))
    return prev[1] + (cur[1] - prev[1]) * f


def fly(plant: PlanarQuadrotor, pilot: Pilot, x0: np.ndarray, T: int = 300, keyboard: Keyboard | None = None,
        invert_x: bool = False, path: PagePath = PagePath()) -> TrialRun:
    """One manual trial; ``keyboard=None`` flies with a gamepad. Returns the finished run.

    Parameters
    ----------
    plant : PlanarQuadrotor
    pilot : Pilot
        Reset here.
    x0 : ndarray, shape (6,)
    T : int
        Ticks at most (the trial length).
    keyboard : Keyboard or None
        The page's keyboard (``web/keyboard.json``); None: a gamepad (the stick as it is).
    invert_x : bool
        The study's raw-torque mapping (:func:`core.keyboard.stick_to_u`).
    path : PagePath
    """
    pilot.reset()
    ramp = KeyRamp(keyboard) if keyboard is not None else None
    run = TrialRun(plant, Manual(plant), np.asarray(x0, float), T)
    dt, L = plant.dt, path.latency_s
    states: deque[tuple[float, np.ndarray]] = deque([(0.0, run.x.copy())], maxlen=2)  # (arrival s, state)
    pending: deque[tuple[float, np.ndarray]] = deque()  # states on the way to the page
    inputs: deque[tuple[float, np.ndarray]] = deque()  # inputs on the way to the server
    u_server, level = np.zeros(2), False
    f = 0
    while not run.done:
        tick_at = run.k * dt
        while f * path.frame_s <= tick_at + 1e-12:  # the page's frames up to this tick
            t = f * path.frame_s
            while pending and pending[0][0] <= t + 1e-12:
                states.append(pending.popleft())
            shown = drawn_state(t, states[0] if len(states) > 1 else None, states[-1], dt) if path.drawn else states[-1][1]
            if ramp is None:
                sent = (stick_to_u(pilot.stick_at(t, shown, path.frame_s), invert_x), False)
            else:
                stick = ramp.frame(pilot.keys_at(t, shown), 0.0 if f == 0 else path.frame_s)
                sent = (stick_to_u(stick, invert_x), releases(stick, keyboard))
                if path.level_on == "page":  # levelled here, from the newest state received
                    sent = (level_input(sent[0], sent[1], states[-1][1], keyboard.levelling), False)
            inputs.append((t + L, sent))
            f += 1
        while inputs and inputs[0][0] <= tick_at + 1e-12:
            u_server, level = inputs.popleft()[1]
        run.step(level_input(u_server, level, run.x, keyboard.levelling if keyboard else None))
        pending.append((tick_at + L, run.x.copy()))
    return run

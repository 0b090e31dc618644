"""Seeded simulated humans that act through the same loop as a real participant.

A human sees the (shared) state and returns ``u_h``; it never sees the arbiter. A simulated
human is a linear-feedback pilot ``u = clip(K x(t - delay) + tremor)``:

* **reaction delay** - it acts on the state it saw ``delay`` seconds ago (people: 0.1-0.25 s);
* **transport delay** - online, the state reaches the page half a round trip late and the
  input the server another half later: for a memoryless pilot that is the same as seeing the
  state ``transport`` (the round trip, s) later still, so it adds to the reaction delay;
* **tremor** - AR(1) motor noise of a given stationary std and per-step correlation;
* **gain** - how it reacts to each state: a novice's at a skill level by its
  :class:`core.novices.NoviceProfile` (:mod:`core.novices`, with the simulated population).

The delay and tremor arithmetic is :mod:`core.motor`. :class:`SimulatedHumans` steps many
humans at once in stacked arrays (offline simulation), with exactly the arithmetic and random
streams of one :class:`SimulatedHuman` each.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from .motor import check_motor, delay_steps, tremor_step
from .novices import NoviceProfile, skill_after
from .plant import PlanarQuadrotor


class SimulatedHuman:
    """Linear-feedback human with delay, AR(1) motor noise and stick saturation.

    Parameters
    ----------
    plant : PlanarQuadrotor
    K : ndarray, shape (2, 6)
        Feedback gain, ``u = K x(t - delay)``.
    rng : numpy.random.Generator
    delay : float
        Reaction delay, s.
    noise_std : float
        Stationary standard deviation of the motor noise (stick units).
    noise_corr : float
        AR(1) coefficient of the motor noise per step, in [0, 1).
    transport : float
        Transport delay, s: the round trip of an online participant's path, in [0, 1].
    """

    def __init__(self, plant: PlanarQuadrotor, K: np.ndarray, rng: np.random.Generator,
                 delay: float = 0.1, noise_std: float = 0.05, noise_corr: float = 0.9, transport: float = 0.0) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (seed it for reproducibility)")
        check_motor(delay, noise_std, noise_corr)
        self.plant, self.K, self.rng = plant, np.asarray(K, float), rng
        self.delay_steps = int(delay_steps(delay, transport, plant.dt))
        self.noise_std, self.noise_corr = float(noise_std), float(noise_corr)
        self.trials_done = 0
        self.reset()

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Start a trial (call once per trial, before the first :meth:`act`)."""
        self._seen: deque = deque(maxlen=self.delay_steps + 1)
        self._noise = self.rng.standard_normal(2) * self.noise_std
        if x0 is not None:
            self._seen.append(np.asarray(x0, float))

    def end_trial(self) -> None:
        """Mark a trial finished (learning humans improve here)."""
        self.trials_done += 1

    def act(self, x: np.ndarray) -> np.ndarray:
        """Stick input for the current state x (6,); shape (2,), within bounds."""
        self._seen.append(np.asarray(x, float))
        observed = self._seen[0]
        self._noise = tremor_step(self._noise, self.rng.standard_normal(2), self.noise_std, self.noise_corr)
        return self.plant.clip_input(self.gain() @ observed + self._noise)

    def gain(self) -> np.ndarray:
        return self.K


class SimulatedNovice(SimulatedHuman):
    """Novice of skill ``s`` with the gain of a :class:`NoviceProfile` (``s = 1``: the expert's).

    Parameters
    ----------
    plant, rng
        As in :class:`SimulatedHuman`.
    K_e : ndarray, shape (2, 6)
        The expert's gain.
    skill : float
        In [0, 1]; 1 is the expert's gain.
    learning : float
        Fraction of the remaining skill gap closed after each trial (0: no learning).
    delay, noise_std, noise_corr : float, optional
        Override the profile's delay and tremor.
    profile : NoviceProfile, optional
        Default: the original family (:data:`core.novices.POOR_FACTORS`).
    """

    def __init__(self, plant: PlanarQuadrotor, K_e: np.ndarray, skill: float,
                 rng: np.random.Generator, learning: float = 0.0, delay: float | None = None,
                 noise_std: float | None = None, noise_corr: float | None = None,
                 profile: NoviceProfile | None = None) -> None:
        if not 0.0 <= skill <= 1.0:
            raise ValueError(f"skill must be in [0, 1], found {skill}")
        if not 0.0 <= learning < 1.0:
            raise ValueError(f"learning must be in [0, 1), found {learning}")
        profile = profile or NoviceProfile()
        overrides = {k: v for k, v in (("delay", delay), ("tremor_std", noise_std), ("tremor_corr", noise_corr))
                     if v is not None}
        self.profile = replace(profile, **overrides) if overrides else profile
        self.K_e = np.asarray(K_e, float)
        self.initial_skill, self.learning = float(skill), float(learning)
        p = self.profile
        super().__init__(plant, self.K_e, rng, p.delay, p.tremor_std, p.tremor_corr)

    @property
    def skill(self) -> float:
        """Current skill after ``trials_done`` trials of learning."""
        return skill_after(self.initial_skill, self.learning, self.trials_done)

    def gain(self) -> np.ndarray:
        return self.profile.gain(self.K_e, self.skill)


def simulated_expert(plant: PlanarQuadrotor, K_e: np.ndarray, rng: np.random.Generator,
                     noise_std: float = 0.03) -> SimulatedHuman:
    """An expert: the LQR gain of a known objective, small white motor noise, no delay."""
    return SimulatedHuman(plant, K_e, rng, delay=0.0, noise_std=noise_std, noise_corr=0.0)


class SimulatedHumans:
    """S simulated humans acting together in stacked arrays (one trial each).

    Human s behaves exactly as ``SimulatedHuman(plant, gains[s], rngs[s], delays[s],
    noise_std[s], noise_corr[s], transport[s])`` then ``reset(x0s[s])``: same delay rule, same
    AR(1) tremor and the same random stream (the innovations of ``steps`` acts are drawn up front).

    Parameters
    ----------
    plant : PlanarQuadrotor
    gains : ndarray, shape (S, 2, 6)
    rngs : list of numpy.random.Generator, length S
    delays, noise_std, noise_corr : array_like, shape (S,)
    x0s : ndarray, shape (S, 6)
        The trials' initial states.
    steps : int
        Most acts any of them will make (the trial length).
    transport : float or array_like, shape (S,)
        Transport delay (round trip), s.
    """

    def __init__(self, plant: PlanarQuadrotor, gains: np.ndarray, rngs, delays, noise_std, noise_corr,
                 x0s: np.ndarray, steps: int, transport=0.0) -> None:
        self.plant = plant
        self.gains = np.asarray(gains, float)
        S = self.gains.shape[0]
        delays, std, corr = (np.broadcast_to(np.asarray(v, float), (S,)) for v in (delays, noise_std, noise_corr))
        for d, s_, c in zip(delays.tolist(), std.tolist(), corr.tolist()):
            check_motor(d, s_, c)
        if len(rngs) != S or not all(isinstance(r, np.random.Generator) for r in rngs):
            raise TypeError(f"need {S} numpy.random.Generator, one per human")
        self.delay_steps = np.broadcast_to(delay_steps(delays, transport, plant.dt), (S,)).copy()
        self.noise_std, self.noise_corr = std.copy(), corr.copy()
        # A SimulatedHuman draws at construction (its reset), again at reset(x0), then once per act.
        draws = np.stack([r.standard_normal((steps + 2, 2)) for r in rngs])
        self._initial, self._innovations = draws[:, 1], draws[:, 2:]
        self._noise = self._initial * self.noise_std[:, None]
        self._length = int(self.delay_steps.max(initial=0)) + 1
        self._seen = np.empty((S, self._length, 6))
        self._x0s = np.array(x0s, dtype=float).reshape(S, 6)
        self._k = np.zeros(S, dtype=int)  # acts made so far

    def __len__(self) -> int:
        return self.gains.shape[0]

    def act(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Stick inputs of humans ``rows`` (A,) for their current states X (A, 6); shape (A, 2).

        Each human's acts must come in its trial's order (one per tick).
        """
        rows = np.asarray(rows, dtype=int)
        k = self._k[rows]
        seen = self._seen
        L = self._length
        # The reset's x0 is history entry -1; act k stores x_k as entry k (slot k mod L) and
        # observes entry max(k - delay, -1), which for k < delay is x0 (= x_0): SimulatedHuman's
        # deque of delay + 1 states.
        seen[rows, k % L] = X
        back = k - self.delay_steps[rows]
        observed = seen[rows, np.maximum(back, 0) % L]
        early = back < 0
        if early.any():
            observed[early] = self._x0s[rows[early]]
        noise = tremor_step(self._noise[rows], self._innovations[rows, k], self.noise_std[rows, None],
                             self.noise_corr[rows, None])
        self._noise[rows] = noise
        self._k[rows] = k + 1
        return self.plant.clip_input((self.gains[rows] @ observed[..., None])[..., 0] + noise)

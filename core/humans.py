"""Seeded simulated humans that act through the same loop as a real participant.

A human sees the (shared) state and returns ``u_h``; it never sees the arbiter.
The novice model: a gain between the expert's and a poorly tuned one (:func:`novice_gain`), a
reaction delay (acts on the state seen ``delay`` seconds ago), AR(1) motor noise and
saturation at the stick bounds; optionally its skill grows across trials.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .plant import PlanarQuadrotor


#: Per-state factors on the expert's gain that make the poorest novice (skill 0):
#: sluggish toward the pad, under-damped, and braking late on the way down.
#: Order [x, y, xdot, ydot, psi, psidot].
POOR_FACTORS = np.array([0.15, 0.22, 0.4, 0.28, 0.5, 0.3])


def novice_gain(K_e: np.ndarray, skill: float, factors: np.ndarray = POOR_FACTORS) -> np.ndarray:
    """Gain of a novice of the given skill: ``K_e * factors**(1 - skill)`` per state column.

    Geometric in the factors, so skill 0.5 is halfway on a log scale (gains are scale
    quantities); skill 1 is the expert's gain, skill 0 the poorest novice's.

    Parameters
    ----------
    K_e : ndarray, shape (2, 6)
    skill : float in [0, 1]
    factors : ndarray, shape (6,)
    """
    return np.asarray(K_e, float) * np.asarray(factors, float)[None, :] ** (1.0 - skill)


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
    """

    def __init__(self, plant: PlanarQuadrotor, K: np.ndarray, rng: np.random.Generator,
                 delay: float = 0.1, noise_std: float = 0.05, noise_corr: float = 0.9) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (seed it for reproducibility)")
        if delay < 0 or noise_std < 0 or not 0 <= noise_corr < 1:
            raise ValueError("need delay >= 0, noise_std >= 0 and 0 <= noise_corr < 1")
        self.plant, self.K, self.rng = plant, np.asarray(K, float), rng
        self.delay_steps = int(round(delay / plant.dt))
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
        innovation = np.sqrt(1.0 - self.noise_corr**2) * self.noise_std
        self._noise = self.noise_corr * self._noise + innovation * self.rng.standard_normal(2)
        return self.plant.clip_input(self.gain() @ observed + self._noise)

    def gain(self) -> np.ndarray:
        return self.K


class SimulatedNovice(SimulatedHuman):
    """Novice of skill ``s`` with gain :func:`novice_gain` (``s = 1``: the expert's gain).

    Parameters
    ----------
    plant, rng, delay, noise_std, noise_corr
        As in :class:`SimulatedHuman`.
    K_e : ndarray, shape (2, 6)
        The expert's gain.
    skill : float
        In [0, 1]; 1 is the expert's gain.
    learning : float
        Fraction of the remaining skill gap closed after each trial (0: no learning).
    """

    def __init__(self, plant: PlanarQuadrotor, K_e: np.ndarray, skill: float,
                 rng: np.random.Generator, learning: float = 0.0, delay: float = 0.1,
                 noise_std: float = 0.08, noise_corr: float = 0.9) -> None:
        if not 0.0 <= skill <= 1.0:
            raise ValueError(f"skill must be in [0, 1], found {skill}")
        if not 0.0 <= learning < 1.0:
            raise ValueError(f"learning must be in [0, 1), found {learning}")
        self.K_e = np.asarray(K_e, float)
        self.initial_skill, self.learning = float(skill), float(learning)
        super().__init__(plant, self.K_e, rng, delay, noise_std, noise_corr)

    @property
    def skill(self) -> float:
        """Current skill after ``trials_done`` trials of learning."""
        gap = (1.0 - self.initial_skill) * (1.0 - self.learning) ** self.trials_done
        return 1.0 - gap

    def gain(self) -> np.ndarray:
        return novice_gain(self.K_e, self.skill)


def simulated_expert(plant: PlanarQuadrotor, K_e: np.ndarray, rng: np.random.Generator,
                     noise_std: float = 0.03) -> SimulatedHuman:
    """An expert: the LQR gain of a known objective, small white motor noise, no delay."""
    return SimulatedHuman(plant, K_e, rng, delay=0.0, noise_std=noise_std, noise_corr=0.0)

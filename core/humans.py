"""Seeded simulated humans that act through the same loop as a real participant.

A human sees the (shared) state and returns ``u_h``; it never sees the arbiter. A simulated
human is a linear-feedback pilot ``u = clip(K x(t - delay) + tremor)``:

* **reaction delay** - it acts on the state it saw ``delay`` seconds ago (people: 0.1-0.25 s);
* **transport delay** - online, the state reaches the page half a round trip late and the
  input the server another half later: for a memoryless pilot that is the same as seeing the
  state ``transport`` (the round trip, s) later still, so it adds to the reaction delay;
* **tremor** - AR(1) motor noise of a given stationary std and per-step correlation;
* **gain** - how it reacts to each state. A novice's gain at skill ``s`` is
  ``K_e * F^(1 - s) + (1 - s) C`` (:meth:`NoviceProfile.gain`): per-state factors ``F`` on the
  expert's gain (geometric in the skill) and cross-couplings ``C`` the expert does not have,
  so novices need not be scaled copies of the expert. The factors carry the failures people
  show: weak vertical damping (a small ``ydot`` factor: comes down too fast), over-steering
  of the attitude (``psi`` factor > 1 with little ``psidot`` damping), sluggishness toward the
  pad (small ``x`` factor), over-reaction (factors above 1: :mod:`core.over_reaction`).

:func:`mixed_population` draws participants that mix these kinds (seeded);
:class:`SimulatedHumans` steps many humans at once in stacked arrays (offline simulation),
with exactly the arithmetic and random streams of one :class:`SimulatedHuman` each.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from . import over_reaction
from .plant import PlanarQuadrotor
from .scaling import STATE_SCALE

#: Per-state factors on the expert's gain that make the poorest novice of the original family
#: (skill 0): sluggish toward the pad, under-damped, and braking late on the way down.
#: Order [x, y, xdot, ydot, psi, psidot].
POOR_FACTORS = np.array([0.15, 0.22, 0.4, 0.28, 0.5, 0.3])

#: Column factors of a novice who comes down too fast (skill 0): pushes toward the ground as
#: eagerly (0.6 of the expert's height gain) but brakes little (weak vertical damping).
FAST_DESCENT_FACTORS = (0.3, 0.6, 0.5, 0.3, 0.6, 0.4)

#: The kinds of novice :func:`mixed_population` draws, in the order it cycles through them.
POPULATION_KINDS = ("scaled", "fast-descent", "over-steer", "mixed", "over-react")

MAX_DELAY = 0.5  # s
MAX_TRANSPORT = 1.0  # s: a round trip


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


@dataclass(frozen=True)
class NoviceProfile:
    """How a simulated novice flies, at skill 0 (skill 1 is the expert's gain, no coupling).

    Attributes
    ----------
    kind : str
        A label (stored with simulated trials).
    shape : tuple of 6 float
        Factors on the expert's gain columns ``[x, y, xdot, ydot, psi, psidot]`` at skill 0.
    vertical_damping : float or None
        Factor on the ``ydot`` column (overrides ``shape[3]``); < 1 descends too fast.
    attitude_gain : float or None
        Factor on the ``psi`` column (overrides ``shape[4]``); > 1 over-steers.
    attitude_damping : float or None
        Factor on the ``psidot`` column (overrides ``shape[5]``); small: the tilt oscillates.
    coupling : tuple of 12 float
        Cross gains ``C`` at skill 0, row-major (2, 6), in stick units per nondimensional
        state (positions and velocities per 100 px, angles in rad): e.g. thrust pushed while
        tilting. Zero for the expert and fades linearly with skill.
    delay : float
        Reaction delay, s, in [0, 0.5] (people: 0.1-0.25).
    tremor_std : float
        Stationary std of the AR(1) motor noise, stick units.
    tremor_corr : float
        AR(1) coefficient per step, in [0, 1).
    """

    kind: str = "scaled"
    shape: tuple[float, ...] = tuple(POOR_FACTORS.tolist())
    vertical_damping: float | None = None
    attitude_gain: float | None = None
    attitude_damping: float | None = None
    coupling: tuple[float, ...] = field(default=(0.0,) * 12)
    delay: float = 0.1
    tremor_std: float = 0.08
    tremor_corr: float = 0.9

    def __post_init__(self) -> None:
        if len(self.shape) != 6 or not all(f > 0 for f in self.shape):
            raise ValueError(f"shape must be 6 positive factors, found {self.shape}")
        for name in ("vertical_damping", "attitude_gain", "attitude_damping"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be a positive factor (or None), found {v}")
        if len(self.coupling) != 12:
            raise ValueError(f"coupling must be 12 numbers (a 2 x 6 matrix, row-major), found {len(self.coupling)}")
        _check_motor(self.delay, self.tremor_std, self.tremor_corr)

    def factors(self) -> np.ndarray:
        """The column factors ``F`` (6,) with the named overrides applied."""
        f = np.array(self.shape, dtype=float)
        for i, v in ((3, self.vertical_damping), (4, self.attitude_gain), (5, self.attitude_damping)):
            if v is not None:
                f[i] = v
        return f

    def gain(self, K_e: np.ndarray, skill: float) -> np.ndarray:
        """``K_e * F^(1 - skill) + (1 - skill) C`` in raw units, shape (2, 6)."""
        if not 0.0 <= skill <= 1.0:
            raise ValueError(f"skill must be in [0, 1], found {skill}")
        C = np.array(self.coupling, dtype=float).reshape(2, 6) * STATE_SCALE[None, :]
        return novice_gain(K_e, skill, self.factors()) + (1.0 - skill) * C

    def to_dict(self) -> dict:
        return {"kind": self.kind, "factors": self.factors().tolist(), "coupling": list(self.coupling),
                "delay": self.delay, "tremor_std": self.tremor_std, "tremor_corr": self.tremor_corr}


def mixed_population(n: int, rng: np.random.Generator) -> list[NoviceProfile]:
    """``n`` novice profiles cycling through :data:`POPULATION_KINDS`, parameters drawn from rng.

    * ``scaled``: the original family (:data:`POOR_FACTORS`, delay 0.1 s, tremor 0.08).
    * ``fast-descent``: :data:`FAST_DESCENT_FACTORS`, vertical damping 0.2-0.35 (skill 0), delay 0.1-0.2 s.
    * ``over-steer``: attitude gain 1.6-2.4x, damping 0.3-0.5, delay 0.12-0.25 s: the tilt oscillates.
    * ``mixed``: factors log-uniform in [0.15, 1], vertical/horizontal cross-couplings N(0, 0.1).
    * ``over-react``: above the expert's toward the pad and in height (:func:`core.over_reaction.draw`).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator (seed it for reproducibility)")
    out = []
    for i in range(n):
        kind = POPULATION_KINDS[i % len(POPULATION_KINDS)]
        if kind == "scaled":
            out.append(NoviceProfile())
        elif kind == "fast-descent":
            out.append(NoviceProfile(kind=kind, shape=FAST_DESCENT_FACTORS,
                                     vertical_damping=float(rng.uniform(0.2, 0.35)),
                                     delay=float(rng.uniform(0.1, 0.2)), tremor_std=float(rng.uniform(0.04, 0.08))))
        elif kind == "over-steer":
            out.append(NoviceProfile(kind=kind, attitude_gain=float(rng.uniform(1.6, 2.4)),
                                     attitude_damping=float(rng.uniform(0.3, 0.5)),
                                     delay=float(rng.uniform(0.12, 0.25)), tremor_std=float(rng.uniform(0.04, 0.08))))
        elif kind == "over-react":
            out.append(NoviceProfile(kind=kind, **over_reaction.draw(rng)))
        else:
            shape = np.exp(rng.uniform(np.log(0.15), 0.0, 6))
            coupling = np.zeros((2, 6))
            coupling[0, [1, 3]] = rng.normal(0.0, 0.1, 2)  # torque on height and vertical speed
            coupling[1, [0, 2, 4, 5]] = rng.normal(0.0, 0.1, 4)  # thrust on the horizontal states
            out.append(NoviceProfile(kind=kind, shape=tuple(shape.tolist()), coupling=tuple(coupling.ravel().tolist()),
                                     delay=float(rng.uniform(0.05, 0.25)), tremor_std=float(rng.uniform(0.03, 0.1))))
    return out


def delay_steps(delay, transport, dt: float):
    """Ticks between the state a human acts on and the tick its input is applied: the reaction
    ``delay`` plus the ``transport`` delay (a round trip, s), rounded to ticks; scalars or (S,)."""
    transport = np.asarray(transport, float)
    if np.any(transport < 0) or np.any(transport > MAX_TRANSPORT):
        raise ValueError(f"transport delay must be in [0, {MAX_TRANSPORT}] s (a round trip), found {transport}")
    return np.rint((np.asarray(delay, float) + transport) / dt).astype(int)


def _check_motor(delay: float, noise_std: float, noise_corr: float) -> None:
    if not 0.0 <= delay <= MAX_DELAY:
        raise ValueError(f"delay must be in [0, {MAX_DELAY}] s, found {delay}")
    if noise_std < 0 or not 0 <= noise_corr < 1:
        raise ValueError(f"need tremor std >= 0 and 0 <= correlation < 1, found {noise_std} and {noise_corr}")


def _tremor_step(noise: np.ndarray, innovation: np.ndarray, std, corr) -> np.ndarray:
    """AR(1): ``n' = corr n + sqrt(1 - corr^2) std e`` (stationary std ``std``), elementwise."""
    return corr * noise + np.sqrt(1.0 - corr ** 2) * std * innovation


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
        _check_motor(delay, noise_std, noise_corr)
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
        self._noise = _tremor_step(self._noise, self.rng.standard_normal(2), self.noise_std, self.noise_corr)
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
        Default: the original family (:data:`POOR_FACTORS`).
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


def skill_after(initial: float, learning: float, trials: int) -> float:
    """Skill after ``trials`` trials that each close ``learning`` of the remaining gap."""
    return 1.0 - (1.0 - initial) * (1.0 - learning) ** trials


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
            _check_motor(d, s_, c)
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
        noise = _tremor_step(self._noise[rows], self._innovations[rows, k], self.noise_std[rows, None],
                             self.noise_corr[rows, None])
        self._noise[rows] = noise
        self._k[rows] = k + 1
        return self.plant.clip_input((self.gains[rows] @ observed[..., None])[..., 0] + noise)

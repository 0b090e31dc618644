"""How simulated novices fly: the gain model at a skill level and the simulated population.

A novice's gain at skill ``s`` is ``K_e * F^(1 - s) + (1 - s) C`` (:meth:`NoviceProfile.gain`):
per-state factors ``F`` on the expert's gain (geometric in the skill) and cross-couplings ``C``
the expert does not have, so novices need not be scaled copies of the expert. The factors
carry the failures people show: weak vertical damping (a small ``ydot`` factor: comes down too
fast), over-steering of the attitude (``psi`` factor > 1 with little ``psidot`` damping),
sluggishness toward the pad (small ``x`` factor), over-reaction (factors above 1:
:mod:`core.over_reaction`). :func:`mixed_population` draws participants that mix these kinds
(seeded); :mod:`core.humans` flies them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import over_reaction
from .motor import check_motor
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
        check_motor(self.delay, self.tremor_std, self.tremor_corr)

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


def skill_after(initial: float, learning: float, trials: int) -> float:
    """Skill after ``trials`` trials that each close ``learning`` of the remaining gap."""
    return 1.0 - (1.0 - initial) * (1.0 - learning) ** trials

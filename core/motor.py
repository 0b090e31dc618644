"""A simulated pilot's motor: reaction and transport delay, AR(1) tremor (:mod:`core.humans`).

The checks and the arithmetic that one :class:`core.humans.SimulatedHuman` and many
(:class:`core.humans.SimulatedHumans`) share, and that a :class:`core.novices.NoviceProfile`
validates its delay and tremor with.
"""

from __future__ import annotations

import numpy as np

MAX_DELAY = 0.5  # s
MAX_TRANSPORT = 1.0  # s: a round trip


def delay_steps(delay, transport, dt: float):
    """Ticks between the state a human acts on and the tick its input is applied: the reaction
    ``delay`` plus the ``transport`` delay (a round trip, s), rounded to ticks; scalars or (S,)."""
    transport = np.asarray(transport, float)
    if np.any(transport < 0) or np.any(transport > MAX_TRANSPORT):
        raise ValueError(f"transport delay must be in [0, {MAX_TRANSPORT}] s (a round trip), found {transport}")
    return np.rint((np.asarray(delay, float) + transport) / dt).astype(int)


def check_motor(delay: float, noise_std: float, noise_corr: float) -> None:
    """Refuse a reaction delay outside [0, MAX_DELAY] s or a tremor that is not a stationary AR(1)."""
    if not 0.0 <= delay <= MAX_DELAY:
        raise ValueError(f"delay must be in [0, {MAX_DELAY}] s, found {delay}")
    if noise_std < 0 or not 0 <= noise_corr < 1:
        raise ValueError(f"need tremor std >= 0 and 0 <= correlation < 1, found {noise_std} and {noise_corr}")


def tremor_step(noise: np.ndarray, innovation: np.ndarray, std, corr) -> np.ndarray:
    """AR(1): ``n' = corr n + sqrt(1 - corr^2) std e`` (stationary std ``std``), elementwise."""
    return corr * noise + np.sqrt(1.0 - corr ** 2) * std * innovation

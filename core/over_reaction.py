"""Novices who over-react: gains above the expert's toward the pad or in height, weak attitude damping.

Their inputs pin at the bounds and the craft swings; the expert alone, from their starts,
lands. Factors at skill 0 on the expert's gain columns, order ``[x, y, xdot, ydot, psi,
psidot]`` (:class:`core.novices.NoviceProfile` ``shape``; skill s takes ``F^(1 - s)``). The
families the hybrid guard is measured on (tests/core/test_behaviour.py,
docs/arbitration.md), each with a 130 ms reaction delay and AR(1) tremor of std 0.05:
"""

from __future__ import annotations

import numpy as np

#: Over-reacts toward the pad and in height (10x, 8x), attitude damping 0.1.
PAD_AND_HEIGHT = (10.0, 8.0, 1.0, 1.0, 1.0, 0.1)
#: Bang-bang toward the pad: 30x the position gain, 3x the speed gain, attitude damping 0.3.
BANG_BANG = (30.0, 1.0, 3.0, 1.0, 1.0, 0.3)
#: Over-steers the attitude (4x, damping 0.15) and descends hard (4x the height gain, 0.3 the
#: vertical damping).
STEER_AND_DESCENT = (2.0, 4.0, 1.0, 0.3, 4.0, 0.15)
#: Quick but eager toward the pad (6x the position gain, attitude damping 0.7; measured with a
#: 100 ms delay): the near-expert lands on their own.
EAGER_TOWARD_PAD = (6.0, 1.0, 1.0, 1.0, 1.0, 0.7)

#: Ranges of :func:`draw` (log-uniform factors), order as the families.
LOW = (2.0, 1.5, 0.7, 0.3, 1.0, 0.1)
HIGH = (30.0, 8.0, 3.0, 1.0, 4.0, 0.5)


def draw(rng: np.random.Generator) -> dict:
    """One over-reacting novice of the simulated population: keyword arguments of
    :class:`core.novices.NoviceProfile` (``shape``, ``delay``, ``tremor_std``).

    Each factor log-uniform in [:data:`LOW`, :data:`HIGH`] (toward the pad 2-30x, in height
    1.5-8x, attitude gain 1-4x with damping 0.1-0.5), delay 0.1-0.2 s, tremor 0.03-0.08.
    """
    shape = np.exp(rng.uniform(np.log(LOW), np.log(HIGH)))
    return {"shape": tuple(shape.tolist()), "delay": float(rng.uniform(0.1, 0.2)),
            "tremor_std": float(rng.uniform(0.03, 0.08))}

"""What an arbiter decides each step: the shared input and the authority behind it (eq. 14)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Decision:
    """Output of one arbiter step.

    Attributes
    ----------
    u : ndarray, shape (2,)
        Shared input applied to the plant, within bounds.
    theta : float
        Human control authority this step, in [0, 1].
    u_a : ndarray, shape (2,)
        Automation input ``clip(K_e x)`` (zeros for :class:`Manual`).
    u_h : ndarray, shape (2,)
        Human input as received (clipped to bounds).
    mode : int
        Index of the discrete mode (0 for single-mode arbiters).
    losses : ndarray or None
        Loss of every mode in the order of the arbiter's ``modes`` where the hybrid
        controller evaluated them this step (as computed, before the recoverability test),
        else None.
    recoverable : float or None
        1.0 / 0.0 whether the chosen mode passed the hybrid guard's recoverability test this
        step; None where it was not evaluated.
    """

    u: np.ndarray
    theta: float
    u_a: np.ndarray
    u_h: np.ndarray
    mode: int = 0
    losses: np.ndarray | None = None
    recoverable: float | None = None


@dataclass(frozen=True)
class BatchDecision:
    """:class:`Decision` of S arbiters stacked: u, u_a, u_h (S, 2); theta (S,); mode (S,) int;
    the guard's evidence where an arbiter has one (else None): ``losses`` (S, 3), the losses of
    the modes theta = 1, 0.5, 0 (NaN: not evaluated), ``recoverable`` (S,) 1.0 / 0.0 / NaN."""

    u: np.ndarray
    theta: np.ndarray
    u_a: np.ndarray
    u_h: np.ndarray
    mode: np.ndarray
    losses: np.ndarray | None = None
    recoverable: np.ndarray | None = None

    def row(self, s: int) -> Decision:
        """Arbiter s's :class:`Decision` (no losses)."""
        return Decision(u=self.u[s], theta=float(self.theta[s]), u_a=self.u_a[s], u_h=self.u_h[s],
                        mode=int(self.mode[s]))


def clip(u: np.ndarray, u_max: float) -> np.ndarray:
    # np.minimum/np.maximum: same result as np.clip at a fraction of its call overhead.
    return np.minimum(np.maximum(u, -u_max), u_max)


def no_commit() -> None:
    pass

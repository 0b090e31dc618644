"""The default guard's mode losses: a saturated prediction, and the point of no return.

For a mode of authority theta the prediction is the plant itself (eq. 1 with its clipped
input, walls and ceiling) driven by the shared input (14) of the predicted human and the
expert, each clipped as the plant clips a real input::

    u_i = clip(theta clip(K_n x_i) + (1 - theta) clip(K_e x_i)),   x_{i+1} = plant(x_i, u_i).

Each predicted step costs ``x_i^T Q x_i + u_i^T R u_i + alpha (1 - theta)^2 u_a,i^T R u_a,i``
(``u_a,i = clip(K_e x_i)``: eq. 16's terms with the inputs the plant would apply), and the
prediction is judged by the trial's own rule as in the task-aware loss (:mod:`core.loss`):
its first touchdown ``c <= N`` is classified by the touchdown rule and the rest of the
horizon charged as a trial charges it. Where no input saturates and no wall is touched this
is exactly the task-aware loss of the linear prediction.

**Recoverability.** A mode is *recoverable* if, after it has kept the shared input for its
commitment (``look`` steps: the minimum dwell for a mode the guard would switch to, the
remaining dwell - at least one step - for the mode in force), the expert alone
(``u = clip(K_e x)``, the same plant) lands from the predicted state within ``H`` steps:
touches down soft, level and on the pad (:func:`core.plant.touchdown_rule`). A prediction
that touches down inside its commitment is recoverable if that touchdown is a landing. The
guard (:mod:`core.hybrid`) does not choose a mode that is not recoverable.

Evaluated for S sessions and all modes at once in one compiled call
(:mod:`core.saturated_kernel`); no Python loop per session or step.
"""

from __future__ import annotations

import numpy as np

from .loss import _Modes
from .plant import PlanarQuadrotor
from .saturated_kernel import saturated_losses

#: Where the planar quadrotor's A and B may be non-zero (the kernel reads only these entries).
_A_PATTERN = np.array([[1, 0, 1, 0, 1, 1], [0, 1, 0, 1, 0, 0], [0, 0, 1, 0, 1, 1],
                       [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 1], [0, 0, 0, 0, 0, 1]], dtype=bool)
_B_PATTERN = np.array([[1, 0], [0, 1], [1, 0], [0, 1], [1, 0], [1, 0]], dtype=bool)

#: Steps the expert is given to land in the recoverability test (8 s at 30 Hz: the expert
#: lands from the highest start at rest in ~7 s).
RECOVERY_STEPS = 240


class SaturatedModeLosses(_Modes):
    """Saturated task-aware losses and recoverability of all modes (see the module docstring).

    Parameters
    ----------
    plant : PlanarQuadrotor
        Its ``A``, ``B``, input bound, walls, ceiling and touchdown limits.
    Q, R : ndarray, shapes (6, 6), (2, 2)
        Expert objective (the trial cost's weights).
    K_e : ndarray, shape (2, 6)
    thetas : sequence of float
        Authority of each mode.
    alpha : float
        Penalty on assistance.
    N : int
        Prediction horizon, steps.
    H : int
        Steps the expert is given to land in the recoverability test (0: no test, every mode
        recoverable).
    """

    def __init__(self, plant: PlanarQuadrotor, Q, R, K_e, thetas, alpha: float, N: int,
                 H: int = RECOVERY_STEPS) -> None:
        super().__init__(plant.A, plant.B, Q, R, K_e, thetas, alpha, N)
        if self.A.shape != (6, 6) or self.B.shape != (6, 2):
            raise ValueError(f"the saturated prediction is written for 6 states and 2 inputs, found A "
                             f"{self.A.shape} and B {self.B.shape}")
        if np.any(self.A[~_A_PATTERN] != 0.0) or np.any(self.B[~_B_PATTERN] != 0.0):
            raise ValueError("the saturated prediction is written for the planar quadrotor's A and B (zero outside "
                             "its pattern: x <- x, xdot, psi, psidot; y <- y, ydot; ...); found another plant")
        for name, M in (("Q", self.Q), ("R", self.R)):
            if np.any(M != np.diag(np.diag(M))):
                raise ValueError(f"the saturated loss needs a diagonal {name} (eq. 4's features x_i^2, u_j^2), "
                                 f"found off-diagonal entries")
        if int(H) != H or H < 0:
            raise ValueError(f"the recovery horizon H must be a non-negative number of steps, found {H}")
        p = plant.params
        if p.y_bounds[0] != 0.0:
            raise ValueError(f"the saturated prediction needs the ground at y = 0, found y_bounds {p.y_bounds}")
        self.plant, self.H = plant, int(H)
        self._limits = np.array([p.max_landing_speed, p.soft_landing_speed, p.max_landing_tilt,
                                 p.pad_half_width], dtype=float)
        self._bounds = np.array([p.x_bounds[0], p.x_bounds[1], p.y_bounds[1], p.u_max])
        self.key = self.key + (self.H, self._limits.tobytes(), self._bounds.tobytes())

    def evaluate(self, xs: np.ndarray, K_ns: np.ndarray, c_starts: np.ndarray,
                 looks: np.ndarray | None = None, left: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Losses and recoverability of every mode for S states, gains and trial starts at once.

        Parameters
        ----------
        xs : ndarray, shape (S, 6)
            Current states.
        K_ns : ndarray, shape (S, 2, 6)
            Novice-gain estimates.
        c_starts : ndarray, shape (S,)
            ``x0^T Q x0`` of each trial's initial state.
        looks : ndarray of int, shape (S, modes), optional
            Steps each mode keeps the shared input before the expert may take over, in
            [0, N]; default 1.
        left : ndarray of int, shape (S,), optional
            Steps left in each trial (the expert must land within them, after the
            commitment); default: no limit but ``H``.

        Returns
        -------
        losses : ndarray, shape (S, modes)
            Non-negative and finite (the inputs are bounded).
        recoverable : ndarray of bool, shape (S, modes)
        """
        xs = np.ascontiguousarray(xs, dtype=float)
        K_ns = np.ascontiguousarray(K_ns, dtype=float)
        c_starts = np.ascontiguousarray(c_starts, dtype=float).reshape(-1)
        S, V = xs.shape[0], self.thetas.size
        looks = np.ones((S, V), dtype=np.int64) if looks is None else \
            np.ascontiguousarray(looks, dtype=np.int64)
        if K_ns.shape != (S, 2, 6) or c_starts.shape != (S,) or looks.shape != (S, V):
            raise ValueError(f"need K_ns {(S, 2, 6)}, c_starts ({S},) and looks {(S, V)} for {S} states, found "
                             f"{K_ns.shape}, {c_starts.shape} and {looks.shape}")
        if looks.size and (looks.min() < 0 or looks.max() > self.N):
            raise ValueError(f"looks must be in [0, N = {self.N}] steps, found {looks.min()}..{looks.max()}")
        budgets = np.full((S, V), self.H, dtype=np.int64)
        if left is not None:
            left = np.asarray(left, dtype=np.int64).reshape(-1)
            if left.shape != (S,):
                raise ValueError(f"need left ({S},) for {S} states, found {left.shape}")
            # the expert acts after the commitment (minimum/maximum: np.clip's result, cheaper)
            budgets = np.minimum(np.maximum(left[:, None] - looks, 0), self.H)
        out = np.empty((S, V))
        rec = np.empty((S, V))
        saturated_losses(xs, K_ns, c_starts, looks, budgets, self.thetas, self.A, self.B, self.Q, self.R,
                         self.K_e, self.alpha, self.N, self.H > 0, self._limits, self._bounds, out, rec)
        return out, rec > 0.5

    def many(self, xs: np.ndarray, K_ns: np.ndarray, c_starts: np.ndarray) -> np.ndarray:
        """The losses alone (:meth:`evaluate`), shape (S, modes)."""
        return self.evaluate(xs, K_ns, c_starts)[0]


def compile_saturated_loss() -> None:
    """Compile (or load from numba's cache) the kernel now, on a tiny problem (see
    :func:`core.loss.compile_task_loss`)."""
    plant = PlanarQuadrotor()
    K = np.zeros((2, 6))
    losses = SaturatedModeLosses(plant, np.eye(6), np.eye(2), K, (1.0, 0.0), 0.0, 2, 2)
    losses(np.array([0.0, 1.0, 0.0, -100.0, 0.0, 0.0]), K, 1.0)

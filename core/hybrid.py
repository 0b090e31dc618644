"""The paper's hybrid shared controller (eqs. 13-19): authority theta from the least mode loss."""

from __future__ import annotations

from functools import cached_property
from itertools import chain

import numpy as np

from .censored import CensoredSkillEstimator
from .decision import BatchDecision, Decision, no_commit
from .decision import clip as _clip
from .expert import ExpertModel
from .guard import guard
from .hybrid_params import LOSSES, HybridParams
from .loss import ModeLosses, TaskModeLosses
from .plant import PlanarQuadrotor
from .saturated_loss import SaturatedModeLosses
from .skill import DMDSkillEstimator, RobustSkillEstimator

__all__ = ["LOSSES", "EVIDENCE_THETAS", "HybridParams", "HybridSharedController"]

#: The modes whose losses a decision reports as evidence (``BatchDecision.losses`` columns).
EVIDENCE_THETAS = (1.0, 0.5, 0.0)


class HybridSharedController:
    """Skill-level-based hybrid shared controller (eqs. 13-19).

    Each step: update the novice-gain estimate ``K^_n`` from ``(x, u_h)``, evaluate every
    mode (by default its saturated prediction scored by the trial's rule, and whether the
    expert could still land after it: :mod:`core.saturated_loss`; the ``paper`` preset: loss
    (16)), pick the eligible mode of least loss (19) - ties toward more human authority,
    subject to the dwell time and hysteresis, a mode that is not recoverable left at once -
    and output ``u = clip(theta u_h + (1 - theta) u_a)`` with ``u_a = clip(K_e x)`` (14-15).
    :meth:`step` is :meth:`decide_many` of one controller; the guard's rule is :func:`core.guard.guard`.

    Parameters
    ----------
    plant : PlanarQuadrotor
    expert : ExpertModel
    preset : {"default", "paper"}
        Base parameter set; keyword arguments override it (see :class:`HybridParams`).
        Unknown parameter names raise ``ValueError``.
    """

    name = "hybrid"

    def __init__(self, plant: PlanarQuadrotor, expert: ExpertModel, preset: str = "default",
                 **params) -> None:
        self.plant, self.expert = plant, expert
        self.params = HybridParams.preset(preset, **params)
        p = self.params
        # Order modes by decreasing authority so argmin breaks ties toward the human.
        self._order = np.argsort(-np.asarray(p.modes), kind="stable")
        self.thetas = np.asarray(p.modes, dtype=float)[self._order]
        self._reordered = bool(np.any(self._order != np.arange(self._order.size)))
        if p.loss == "saturated":
            self.losses = SaturatedModeLosses(plant, expert.Q, expert.R, expert.K, self.thetas, p.alpha,
                                              p.horizon, p.recovery_steps)
        elif p.loss == "task":
            self.losses = TaskModeLosses(plant, expert.Q, expert.R, expert.K, self.thetas, p.alpha, p.horizon)
        else:
            self.losses = ModeLosses(plant.A, plant.B, expert.Q, expert.R, expert.K,
                                     self.thetas, p.alpha, p.horizon)
        self._warmup_steps = int(round(p.warmup / plant.dt))
        self._dwell_steps = int(round(p.min_dwell / plant.dt))
        self._return_margin = p.hysteresis if p.return_hysteresis is None else p.return_hysteresis
        #: Whether the recoverability test runs (and may veto a mode) every step.
        self._vetoes = p.loss == "saturated" and p.recovery_steps > 0
        after = p.min_dwell if p.recovery_after is None else p.recovery_after
        self._recovery_after = min(max(1, int(round(after / plant.dt))), p.horizon)
        #: Column of each evidence column (modes theta = 1, 0.5, 0) in authority order, -1: none.
        self._columns = np.array([int(np.flatnonzero(self.thetas == v)[0]) if v in self.thetas else -1
                                  for v in EVIDENCE_THETAS])
        self._u_max = plant.params.u_max
        if p.estimator == "dmd":
            self.estimator = DMDSkillEstimator(plant, sigma=p.sigma,
                                               init_steps=max(self._warmup_steps, plant.A.shape[0]))
        elif p.estimator == "censored":
            self.estimator = CensoredSkillEstimator(plant, expert.K, tau=p.tau, prior_weight=p.prior_weight,
                                                    lag=p.lag, window=p.censored_window)
        else:
            self.estimator = RobustSkillEstimator(plant, expert.K, tau=p.tau,
                                                  prior_weight=p.prior_weight, lag=p.lag,
                                                  skip_saturated=p.skip_saturated)
        self.reset()

    def reset(self, x0: np.ndarray | None = None, steps: int | None = None) -> None:
        """Start a trial from x0 (6,) of ``steps`` steps. Without x0 the first state seen
        stands for it (the task-aware loss charges a forfeited step at the trial's initial
        state); without ``steps`` the recoverability test gives the expert its full
        ``recovery_steps`` whatever the trial has left."""
        self.estimator.reset()
        self._trial_steps = None if steps is None else int(steps)
        self._c_start = None if x0 is None else self._start_cost(x0)
        self.k = 0
        self.mode = 0  # index into self.thetas: the largest authority
        self._since_switch = 0
        self._plan = 0  # steps of the mode in force the last recoverability test verified (0: none)

    @property
    def K_n(self) -> np.ndarray | None:
        """Current novice-gain estimate, shape (2, 6), or None before it exists."""
        return self.estimator.K

    def _start_cost(self, x0: np.ndarray) -> float:
        x0 = np.asarray(x0, dtype=float)
        return float(x0 @ self.expert.Q @ x0)

    def step(self, x: np.ndarray, u_h: np.ndarray) -> Decision:
        """One decision: :meth:`decide_many` of this controller alone (one rule, one place);
        ``losses`` in the order of ``modes``."""
        batch, commit, raw = self._decide([self], np.asarray(x, float)[None], np.asarray(u_h, float)[None])
        commit()
        losses = None
        if raw is not None:
            losses = raw[0].copy()
            if self._reordered:  # report in the caller's mode order
                ordered = np.empty_like(losses)
                ordered[self._order] = losses
                losses = ordered
        rec = float(batch.recoverable[0]) if batch.recoverable is not None else None
        return Decision(u=batch.u[0], theta=float(batch.theta[0]), u_a=batch.u_a[0], u_h=batch.u_h[0],
                        mode=int(batch.mode[0]), losses=losses, recoverable=None if rec != rec else rec)

    @cached_property
    def batch_key(self) -> tuple:
        """Controllers with equal keys can decide together (:meth:`decide_many`): same plant
        bounds, expert, loss definition, estimator kind and guard parameters."""
        est = getattr(self.estimator, "batch_key", ("per-object",))  # updated one by one
        p = self.params
        guard = (self.thetas.tobytes(), self._warmup_steps, self._dwell_steps, p.hysteresis, self._return_margin,
                 p.switch_floor, self._vetoes, self._recovery_after)
        return ("hybrid", self._u_max, self.expert.K.tobytes(), self.losses.key, est, guard)

    @staticmethod
    def decide_many(arbiters: list[HybridSharedController], X: np.ndarray, U_h: np.ndarray):
        """:meth:`step` of S controllers sharing a :attr:`batch_key`, in stacked arrays.

        The estimators are updated together (``update_many``) and the modes of all controllers
        that evaluate them this step are evaluated in one stacked call (``losses.evaluate``).
        Returns ``(BatchDecision, commit)``; nothing changes until ``commit()`` (the paper
        preset's DMD estimator, which has no stacked update, is the exception: it absorbs
        the sample at once). The decision carries the guard's evidence: ``losses`` (S, 3),
        the loss of the modes theta = 1, 0.5, 0 (+inf: not eligible; NaN: not evaluated this
        step or not a mode of the controller) and ``recoverable`` (S,), 1.0 / 0.0 whether the
        chosen mode passed the recoverability test (NaN: not evaluated).

        Parameters
        ----------
        arbiters : list of HybridSharedController, length S
        X : ndarray, shape (S, 6)
        U_h : ndarray, shape (S, 2)
        """
        batch, commit, _ = HybridSharedController._decide(arbiters, X, U_h)
        return batch, commit

    @staticmethod
    def _decide(arbiters: list[HybridSharedController], X: np.ndarray, U_h: np.ndarray):
        """:meth:`decide_many` and the losses (S, modes) in authority order as evaluated (rows
        of sessions that did not evaluate them: NaN), or None when none did."""
        a0 = arbiters[0]
        m = a0._u_max
        S = len(arbiters)
        u_h = _clip(U_h, m)
        ests = [a.estimator for a in arbiters]
        if hasattr(ests[0], "update_many"):
            K_n, commit_est = type(ests[0]).update_many(ests, X, u_h)
        else:
            for e, x, u in zip(ests, X, u_h):
                e.update(x, u)
            K_n, commit_est = None, no_commit
        # Each controller's state in one pass: mode, steps since the switch, step, verified
        # plan, trial steps (-1: unknown), estimate ready, x0^T Q x0 (NaN: not yet known).
        state = np.fromiter(chain.from_iterable(
            (a.mode, a._since_switch, a.k, a._plan, -1 if a._trial_steps is None else a._trial_steps,
             a.estimator.ready, np.nan if a._c_start is None else a._c_start) for a in arbiters),
            dtype=float, count=7 * S).reshape(S, 7)
        mode, since, k, plan, steps = (state[:, i].astype(np.int64) for i in range(5))
        starts = state[:, 6]
        if np.isnan(starts).any():  # reset without x0: the first state seen stands for it
            first = np.isnan(starts)
            starts[first] = ((X[first] @ a0.expert.Q) * X[first]).sum(axis=1)
        # The modes are evaluated every step where the recoverability test runs (it may
        # override the warm-up and the dwell), else only where the guard may switch: past
        # warm-up and out of the dwell after the last switch. The estimate must exist.
        evaluated = state[:, 5] > 0
        if not a0._vetoes:
            evaluated &= (k >= a0._warmup_steps) & (since >= a0._dwell_steps)
        V = a0.thetas.size
        D = a0._recovery_after
        raw, rec = None, np.ones((S, V), dtype=bool)
        continued = np.zeros(S, dtype=bool)
        if evaluated.any():
            need = np.flatnonzero(evaluated)
            K_need = K_n[need] if K_n is not None else np.array([ests[s].K for s in need])
            left = np.where(steps[need] >= 0, steps[need] - k[need], 1 << 30)
            losses, rec_need = a0.losses.evaluate(X[need], K_need, starts[need], np.full((need.size, V), D), left)
            raw = np.full((S, V), np.nan)
            raw[need] = losses
            if rec_need is not None:
                # No mode passes: the plan verified at the last step still holds (exactly, if the
                # human acts as predicted) - the mode in force for one step less, then the expert.
                stuck = np.flatnonzero(~rec_need.any(axis=1) & (plan[need] >= 2))
                if stuck.size:
                    rows, cur = need[stuck], mode[need[stuck]]
                    looks = np.ones((stuck.size, V), dtype=np.int64)
                    looks[np.arange(stuck.size), cur] = plan[rows] - 1
                    _, again = a0.losses.evaluate(X[rows], K_need[stuck], starts[rows], looks, left[stuck])
                    holds = again[np.arange(stuck.size), cur]
                    rec_need[stuck[holds], cur[holds]] = True
                    continued[rows[holds]] = True
                rec[need] = rec_need
        new_mode, new_since, new_plan = (np.empty(S, dtype=np.int64) for _ in range(3))
        evidence, recoverable = np.empty((S, 3)), np.empty(S)
        p = a0.params
        guard(mode, since, k, evaluated, raw if raw is not None else np.zeros((S, V)), rec, a0._vetoes, starts,
              continued, plan, a0._warmup_steps, a0._dwell_steps, p.hysteresis, a0._return_margin, p.switch_floor,
              D, a0._columns, new_mode, new_since, evidence, recoverable, new_plan)
        theta = a0.thetas[new_mode]
        u_a = _clip(X @ a0.expert.K.T, m)
        t = theta[:, None]
        u = _clip(t * u_h + (1.0 - t) * u_a, m)
        modes, sinces, plans, c_starts = new_mode.tolist(), new_since.tolist(), new_plan.tolist(), starts.tolist()

        def commit() -> None:
            commit_est()
            for a, mode_, since_, plan_, c_start in zip(arbiters, modes, sinces, plans, c_starts):
                a.mode, a._since_switch, a._plan, a._c_start = mode_, since_, plan_, c_start
                a.k += 1

        return (BatchDecision(u=u, theta=theta, u_a=u_a, u_h=u_h, mode=a0._order[new_mode], losses=evidence,
                              recoverable=recoverable if a0._vetoes else None), commit, raw)

"""The paper's hybrid shared controller (eqs. 13-19): authority theta from the least mode loss."""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

from .decision import BatchDecision, Decision, no_commit
from .decision import clip as _clip
from .expert import ExpertModel
from .loss import ModeLosses, TaskModeLosses
from .plant import PlanarQuadrotor
from .skill import DMDSkillEstimator, RobustSkillEstimator


LOSSES = ("task", "quadratic")


@dataclass(frozen=True)
class HybridParams:
    """Parameters of :class:`HybridSharedController`.

    Attributes
    ----------
    modes : tuple of float
        Authority ``theta(q)`` of each mode (paper: 1, 0.5, 0).
    alpha : float
        Penalty on assistance in eq. (16). Paper: 10; default 2, which lets the
        controller assist novices whose predicted loss is a few times the expert's
        (at 10 it assists only nearly unstable ones; measured in tests/core).
    loss : {"task", "quadratic"}
        How each mode's prediction is scored (:mod:`core.loss`): ``"task"`` (default) by the
        trial's own touchdown rule, so a predicted crash forfeits the rest of the horizon;
        ``"quadratic"`` is eq. (16) exactly (the ``paper`` preset), which cannot see a crash.
    horizon : int
        ``N`` in steps (paper: 200, about 7 s).
    warmup : float
        Seconds in the mode of largest authority before the guard is used. Paper: 1.7,
        which online DMD needs to have data; the robust estimator starts from the
        expert prior (a valid estimate at once), so 0.5 s suffices and lets it help
        poor novices before they are far off course.
    estimator : {"robust", "dmd"}
        Novice-gain estimator (see :mod:`core.skill`).
    sigma : float
        DMD discount (``estimator="dmd"``; paper: 0.9).
    tau : float
        Memory time constant, s (``estimator="robust"``).
    prior_weight : float
        Ridge weight toward the expert gain (``estimator="robust"``).
    lag : int
        Reaction lag in steps the estimator assumes (``estimator="robust"``): ``u_h(k)`` is
        explained by ``x(k - lag)``. Default 0: the loss predicts a person who answers the
        current state, so the estimate that predicts the closed loop best is the *effective*
        gain on the current state, ``K x(k - d) ~ (K Phi^-d) x(k)``, which folds the person's
        delay d into the gain. With lag > 0 the estimate is the gain on the delayed state but
        the prediction has no delay: measured worse (tests/core/test_skill_delay.py).
    skip_saturated : bool
        Skip saturated human samples (``estimator="robust"``).
    min_dwell : float
        Minimum time in a mode after a switch, s (0: switch at every tick, eq. 19).
    hysteresis : float
        Relative margin a mode of less human authority must beat the current mode's loss by
        to take authority (5 %: against chattering).
    return_hysteresis : float or None
        Relative margin a mode of more human authority must beat the current mode's loss by
        to give authority back; None: ``hysteresis``. Default 15 %: take over as readily as
        before, hand back only on clear evidence. Against a symmetric 5 % on 128 simulated
        studies not used for tuning (``bench/study_seeds.py``, docs/arbitration.md): hybrid
        J_ratio 1.134 against 1.153, authority following the participants' manual skill
        (Spearman rho < -0.5) in 123 against 111.
    """

    modes: tuple[float, ...] = (1.0, 0.5, 0.0)
    alpha: float = 2.0
    loss: str = "task"
    horizon: int = 200
    warmup: float = 0.5
    estimator: str = "robust"
    sigma: float = 0.9
    tau: float = 2.0
    prior_weight: float = 2.0
    lag: int = 0
    skip_saturated: bool = True
    min_dwell: float = 0.5
    hysteresis: float = 0.05
    return_hysteresis: float | None = 0.15

    @classmethod
    def preset(cls, name: str, **overrides) -> HybridParams:
        """``"default"`` (works on realistic humans) or ``"paper"`` (exact settings)."""
        if name == "default":
            base = {}
        elif name == "paper":
            base = dict(estimator="dmd", sigma=0.9, alpha=10.0, warmup=1.7, min_dwell=0.0,
                        hysteresis=0.0, return_hysteresis=None, loss="quadratic")
        else:
            raise ValueError(f"unknown preset {name!r}; choose 'default' or 'paper'")
        return cls.from_dict({**base, **overrides})

    @classmethod
    def from_dict(cls, values: dict) -> HybridParams:
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(
                f"unknown HybridSharedController parameter(s) {unknown}; known: {sorted(known)}"
            )
        params = cls(**{k: (tuple(float(m) for m in v) if k == "modes" else v)
                        for k, v in values.items()})
        params.validate()
        return params

    def validate(self) -> None:
        if not self.modes or any(not 0.0 <= m <= 1.0 for m in self.modes):
            raise ValueError(f"modes must be a non-empty list of values in [0, 1], found {self.modes}")
        if len(set(self.modes)) != len(self.modes):
            raise ValueError(f"modes must be distinct, found {self.modes}")
        if self.alpha < 0:
            raise ValueError(f"alpha must be >= 0, found {self.alpha}")
        if int(self.horizon) != self.horizon or self.horizon < 0:
            raise ValueError(f"horizon must be a non-negative integer number of steps, found {self.horizon}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {list(LOSSES)}, found {self.loss!r}")
        if self.estimator not in ("robust", "dmd"):
            raise ValueError(f"estimator must be 'robust' or 'dmd', found {self.estimator!r}")
        for name in ("warmup", "min_dwell"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, found {getattr(self, name)}")
        for name in ("hysteresis", "return_hysteresis"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v < 1.0:
                raise ValueError(f"{name} must be a relative margin in [0, 1) (e.g. 0.05 for 5 %), found {v}")


class HybridSharedController:
    """Skill-level-based hybrid shared controller (eqs. 13-19).

    Each step: update the novice-gain estimate ``K^_n`` from ``(x, u_h)``, evaluate the
    loss (16) of every mode, pick the mode of least loss (19) - ties toward more human
    authority, subject to the dwell time and hysteresis - and output
    ``u = clip(theta u_h + (1 - theta) u_a)`` with ``u_a = clip(K_e x)`` (14-15).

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
        if p.loss == "task":
            self.losses = TaskModeLosses(plant, expert.Q, expert.R, expert.K, self.thetas, p.alpha, p.horizon)
        else:
            self.losses = ModeLosses(plant.A, plant.B, expert.Q, expert.R, expert.K,
                                     self.thetas, p.alpha, p.horizon)
        self._warmup_steps = int(round(p.warmup / plant.dt))
        self._dwell_steps = int(round(p.min_dwell / plant.dt))
        self._return_margin = p.hysteresis if p.return_hysteresis is None else p.return_hysteresis
        self._u_max = plant.params.u_max
        if p.estimator == "dmd":
            self.estimator = DMDSkillEstimator(plant, sigma=p.sigma,
                                               init_steps=max(self._warmup_steps, plant.A.shape[0]))
        else:
            self.estimator = RobustSkillEstimator(plant, expert.K, tau=p.tau,
                                                  prior_weight=p.prior_weight, lag=p.lag,
                                                  skip_saturated=p.skip_saturated)
        self.reset()

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Start a trial from x0 (6,); without x0 the first state seen stands for it (the
        task-aware loss charges a forfeited step at the trial's initial state)."""
        self.estimator.reset()
        self._c_start = None if x0 is None else self._start_cost(x0)
        self.k = 0
        self.mode = 0  # index into self.thetas: the largest authority
        self._since_switch = 0

    @property
    def K_n(self) -> np.ndarray | None:
        """Current novice-gain estimate, shape (2, 6), or None before it exists."""
        return self.estimator.K

    def _start_cost(self, x0: np.ndarray) -> float:
        x0 = np.asarray(x0, dtype=float)
        return float(x0 @ self.expert.Q @ x0)

    def step(self, x: np.ndarray, u_h: np.ndarray) -> Decision:
        if self.begin(x, u_h):
            return self.end(self.losses(self._x, self.estimator.K, self._c_start))
        return self.end(None)

    def begin(self, x: np.ndarray, u_h: np.ndarray) -> bool:
        """First half of :meth:`step`: absorb ``(x, u_h)`` into the estimate.

        Returns whether this step's guard needs the mode losses; then pass
        ``self.losses(x, self.K_n, c_start)`` (or a row of :meth:`ModeLosses.many` over several
        controllers sharing ``self.losses.key``) to :meth:`end`, else ``None``.
        """
        self._x = x = np.asarray(x, dtype=float)
        if self._c_start is None:
            self._c_start = self._start_cost(x)
        self._u_h = u_h = self._clip(np.asarray(u_h, dtype=float))
        self.estimator.update(x, u_h)
        return self._needs_losses()

    def _needs_losses(self) -> bool:
        """Whether this step's guard may switch, so needs the mode losses: past warm-up, out
        of the dwell after the last switch (inside it the guard keeps the mode whatever the
        losses) and with a novice-gain estimate. The one rule of :meth:`begin` and
        :meth:`decide_many`."""
        return self.k >= self._warmup_steps and self._since_switch >= self._dwell_steps and self.estimator.ready

    def _guard(self, losses: list[float] | None) -> tuple[int, int]:
        """The guard (19) with dwell and hysteresis: ``(mode, steps since the switch)`` after
        this step, for losses in authority order (None: keep the mode). Changes nothing."""
        mode, since = self.mode, self._since_switch
        if losses is not None:
            # Least loss (19); near-ties (rounding between the cached and the rolled-out
            # modes) go to the first, i.e. the most human authority.
            low = min(losses) * (1.0 + 1e-12)
            best = next(i for i, v in enumerate(losses) if v <= low)
            if best != mode and since >= self._dwell_steps:
                current = losses[mode]
                h = self._return_margin if best < mode else self.params.hysteresis
                if losses[best] < current * (1.0 - h) or not current < np.inf:
                    mode, since = best, 0
        return mode, since + 1

    def end(self, losses: np.ndarray | None) -> Decision:
        """Second half of :meth:`step`: the guard (19) on ``losses`` and the shared input (14)."""
        x, u_h = self._x, self._u_h
        self.mode, self._since_switch = self._guard(None if losses is None else losses.tolist())
        theta = float(self.thetas[self.mode])
        u_a = self._clip(self.expert.K @ x)
        u = self._clip(theta * u_h + (1.0 - theta) * u_a)
        self.k += 1
        mode = int(self._order[self.mode])
        if losses is not None and self._reordered:  # report in the caller's mode order
            ordered = np.empty_like(losses)
            ordered[self._order] = losses
            losses = ordered
        return Decision(u=u, theta=theta, u_a=u_a, u_h=u_h, mode=mode, losses=losses)

    @cached_property
    def batch_key(self) -> tuple:
        """Controllers with equal keys can decide together (:meth:`decide_many`): same plant
        bounds, expert, loss definition and estimator kind."""
        est = getattr(self.estimator, "batch_key", ("per-object",))  # updated one by one
        return ("hybrid", self._u_max, self.expert.K.tobytes(), self.losses.key, est)

    @staticmethod
    def decide_many(arbiters: list[HybridSharedController], X: np.ndarray, U_h: np.ndarray):
        """:meth:`step` of S controllers sharing a :attr:`batch_key`, in stacked arrays.

        The estimators are updated together (``update_many``) and the mode losses of all
        controllers past warm-up are evaluated in one :meth:`ModeLosses.many`. Returns
        ``(BatchDecision, commit)``; nothing changes until ``commit()`` (the paper preset's
        DMD estimator, which has no stacked update, is the exception: it absorbs the
        sample at once).

        Parameters
        ----------
        arbiters : list of HybridSharedController, length S
        X : ndarray, shape (S, 6)
        U_h : ndarray, shape (S, 2)
        """
        a0 = arbiters[0]
        m = a0._u_max
        u_h = _clip(U_h, m)
        ests = [a.estimator for a in arbiters]
        if hasattr(ests[0], "update_many"):
            K_n, commit_est = type(ests[0]).update_many(ests, X, u_h)
        else:
            for e, x, u in zip(ests, X, u_h):
                e.update(x, u)
            K_n, commit_est = None, no_commit
        starts = [a._c_start if a._c_start is not None else a._start_cost(x) for a, x in zip(arbiters, X)]
        need = [s for s, a in enumerate(arbiters) if a._needs_losses()]
        rows: list = [None] * len(arbiters)
        if need:
            K_need = K_n[need] if K_n is not None else np.array([ests[s].K for s in need])
            c_starts = np.array([starts[s] for s in need])
            for s, r in zip(need, a0.losses.many(X[need], K_need, c_starts).tolist()):
                rows[s] = r
        guarded = [a._guard(r) for a, r in zip(arbiters, rows)]
        theta = np.array([a.thetas[g[0]] for a, g in zip(arbiters, guarded)])
        u_a = _clip(X @ a0.expert.K.T, m)
        t = theta[:, None]
        u = _clip(t * u_h + (1.0 - t) * u_a, m)
        mode = np.array([a._order[g[0]] for a, g in zip(arbiters, guarded)], dtype=int)

        def commit() -> None:
            commit_est()
            for a, (mode_, since), c_start in zip(arbiters, guarded, starts):
                a.mode, a._since_switch, a._c_start = mode_, since, c_start
                a.k += 1

        return BatchDecision(u=u, theta=theta, u_a=u_a, u_h=u_h, mode=mode), commit

    def _clip(self, u: np.ndarray) -> np.ndarray:
        return _clip(u, self._u_max)

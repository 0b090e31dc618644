"""Parameters of the hybrid shared controller (:class:`core.hybrid.HybridSharedController`)."""

from __future__ import annotations

from dataclasses import dataclass, fields

LOSSES = ("saturated", "task", "quadratic")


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
    loss : {"saturated", "task", "quadratic"}
        How each mode's prediction is made and scored. ``"saturated"`` (default,
        :mod:`core.saturated_loss`): the prediction is the plant with its clipped inputs, walls
        and ceiling, scored by the trial's own touchdown rule, and a mode after which the
        expert could no longer land (the recoverability test) is not eligible. ``"task"``
        (:mod:`core.loss`, the previous default): the linear prediction scored by the touchdown
        rule, no recoverability test. ``"quadratic"``: eq. (16) exactly (the ``paper``
        preset), which cannot see a crash.
    horizon : int
        ``N`` in steps (paper: 200, about 7 s).
    recovery_steps : int
        Steps the expert is given to land in the recoverability test (``loss="saturated"``;
        0: no test). Default 240 (8 s: from the highest start the expert lands in ~7 s).
    recovery_after : float or None
        Seconds each mode is assumed to keep the shared input before the expert takes over
        in the recoverability test; None: ``min_dwell`` (the guard's commitment when it
        switches). At least one step.
    warmup : float
        Seconds in the mode of largest authority before the guard is used. Paper: 1.7,
        which online DMD needs to have data; the robust estimator starts from the
        expert prior (a valid estimate at once), so 0.5 s suffices and lets it help
        poor novices before they are far off course.
    estimator : {"censored", "robust", "dmd"}
        Novice-gain estimator. ``"censored"`` (default, :mod:`core.censored`): the robust
        regression with saturated samples as censored ones (the human wanted at least the
        bound); ``"robust"`` (:mod:`core.skill`, the previous default): saturated samples kept
        or dropped once, when they arrive; ``"dmd"``: the paper's online DMD.
    sigma : float
        DMD discount (``estimator="dmd"``; paper: 0.9).
    tau : float
        Memory time constant, s (``estimator="censored"`` or ``"robust"``).
    prior_weight : float
        Ridge weight toward the expert gain (``"censored"``, ``"robust"``).
    lag : int
        Reaction lag in steps the estimator assumes (``"censored"``, ``"robust"``): ``u_h(k)`` is
        explained by ``x(k - lag)``. Default 0: the loss predicts a person who answers the
        current state, so the estimate that predicts the closed loop best is the *effective*
        gain on the current state, ``K x(k - d) ~ (K Phi^-d) x(k)``, which folds the person's
        delay d into the gain. With lag > 0 the estimate is the gain on the delayed state but
        the prediction has no delay: measured worse (tests/core/test_skill_delay.py).
    skip_saturated : bool
        Skip saturated human samples the estimate already predicts (``estimator="robust"``).
    censored_window : int
        Censored samples the censored regression keeps, steps (``estimator="censored"``).
    min_dwell : float
        Minimum time in a mode after a switch, s (0: switch at every tick, eq. 19).
    hysteresis : float
        Relative margin a mode of less human authority must beat the current mode's loss by
        to take authority (5 %: against chattering).
    switch_floor : float
        A switch also needs the better mode's loss to win by this fraction of the trial's
        initial step cost ``x0^T Q x0`` (an absolute floor under the relative margins): near
        the ground every loss is a few hundredths of that and their differences say
        nothing. Default 0.01; 0 (the ``paper`` preset): relative margins only. It halved
        the trials that hover out of time on simulated studies (docs/arbitration.md).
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
    loss: str = "saturated"
    horizon: int = 200
    recovery_steps: int = 240
    recovery_after: float | None = None
    warmup: float = 0.5
    estimator: str = "censored"
    sigma: float = 0.9
    tau: float = 2.0
    prior_weight: float = 2.0
    lag: int = 0
    skip_saturated: bool = True
    censored_window: int = 30
    min_dwell: float = 0.5
    hysteresis: float = 0.05
    return_hysteresis: float | None = 0.15
    switch_floor: float = 0.01

    @classmethod
    def preset(cls, name: str, **overrides) -> HybridParams:
        """``"default"`` (works on realistic humans) or ``"paper"`` (exact settings)."""
        if name == "default":
            base = {}
        elif name == "paper":
            base = dict(estimator="dmd", sigma=0.9, alpha=10.0, warmup=1.7, min_dwell=0.0,
                        hysteresis=0.0, return_hysteresis=None, loss="quadratic", recovery_steps=0,
                        switch_floor=0.0)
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
        if self.estimator not in ("censored", "robust", "dmd"):
            raise ValueError(f"estimator must be 'censored', 'robust' or 'dmd', found {self.estimator!r}")
        if int(self.censored_window) != self.censored_window or self.censored_window < 1:
            raise ValueError(f"censored_window must be a positive whole number of steps, found {self.censored_window}")
        if int(self.recovery_steps) != self.recovery_steps or self.recovery_steps < 0:
            raise ValueError(f"recovery_steps must be a non-negative integer number of steps, found "
                             f"{self.recovery_steps}")
        if self.recovery_after is not None and self.recovery_after < 0:
            raise ValueError(f"recovery_after must be >= 0 s (or None: min_dwell), found {self.recovery_after}")
        if not self.switch_floor >= 0:
            raise ValueError(f"switch_floor must be >= 0 (a fraction of the initial step cost), found {self.switch_floor}")
        for name in ("warmup", "min_dwell"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, found {getattr(self, name)}")
        for name in ("hysteresis", "return_hysteresis"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v < 1.0:
                raise ValueError(f"{name} must be a relative margin in [0, 1) (e.g. 0.05 for 5 %), found {v}")

"""Arbiters: how the human input and the automation input become the shared input.

All arbiters share one interface::

    arbiter.reset(x0=None, steps=None)   # a trial from x0 of `steps` steps
    decision = arbiter.step(x, u_h)   # Decision(u, theta, u_a, u_h, mode, losses)

* :class:`Manual` - the human alone.
* :class:`MaxwellsDemon` - the MDA baseline (Broad et al. 2020).
* :class:`HybridSharedController` - the paper's hybrid shared controller (eqs. 13-19).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .decision import BatchDecision, Decision, no_commit
from .expert import ExpertModel
from .hybrid import HybridParams, HybridSharedController
from .plant import PlanarQuadrotor

__all__ = ["BatchDecision", "Decision", "HybridParams", "HybridSharedController", "Manual", "MaxwellsDemon"]


class Manual:
    """Manual control: ``u = clip(u_h)``, ``theta = 1``."""

    name = "manual"

    def __init__(self, plant: PlanarQuadrotor | None = None) -> None:
        self.plant = plant or PlanarQuadrotor()

    def reset(self, x0: np.ndarray | None = None, steps: int | None = None) -> None:
        pass

    def step(self, x: np.ndarray, u_h: np.ndarray) -> Decision:
        """One decision: :meth:`decide_many` of this arbiter alone (one rule, one place)."""
        return self.decide_many([self], np.asarray(x, float)[None], np.asarray(u_h, float)[None])[0].row(0)

    @cached_property
    def batch_key(self) -> tuple:
        """Arbiters with equal keys can decide together (:meth:`decide_many`)."""
        return ("manual", self.plant.params.u_max)

    @staticmethod
    def decide_many(arbiters: list[Manual], X: np.ndarray, U_h: np.ndarray):
        """:meth:`step` of S arbiters sharing a :attr:`batch_key`: X (S, 6), U_h (S, 2).

        Returns ``(BatchDecision, commit)``; ``commit()`` stores any state change (none here).
        """
        u_h = arbiters[0].plant.clip_input(U_h)
        S = X.shape[0]
        return BatchDecision(u=u_h, theta=np.ones(S), u_a=np.zeros((S, 2)), u_h=u_h,
                             mode=np.zeros(S, dtype=int)), no_commit


class MaxwellsDemon:
    """Maxwell's demon algorithm (MDA), the paper's baseline [14].

    Parameters
    ----------
    plant : PlanarQuadrotor
    expert : ExpertModel
        ``u_a = clip(K_e x)``.
    rule : {"half-plane", "per-axis"}
        ``"half-plane"`` (the paper's description, default): ``u = u_h`` if
        ``u_h . u_a >= 0`` else ``u = 0``; ``theta`` is 1 or 0.
        ``"per-axis"`` (Broad et al.'s released code): axis i passes iff
        ``sign(u_h,i) == sign(u_a,i)``, else that axis is 0; ``theta`` is the fraction
        of axes passed.
    """

    name = "mda"
    RULES = ("half-plane", "per-axis")

    def __init__(self, plant: PlanarQuadrotor, expert: ExpertModel, rule: str = "half-plane") -> None:
        if rule not in self.RULES:
            raise ValueError(f"unknown MDA rule {rule!r}; choose one of {self.RULES}")
        self.plant, self.expert, self.rule = plant, expert, rule

    def reset(self, x0: np.ndarray | None = None, steps: int | None = None) -> None:
        pass

    def step(self, x: np.ndarray, u_h: np.ndarray) -> Decision:
        """One decision: :meth:`decide_many` of this arbiter alone (one rule, one place)."""
        return self.decide_many([self], np.asarray(x, float)[None], np.asarray(u_h, float)[None])[0].row(0)

    @cached_property
    def batch_key(self) -> tuple:
        """Arbiters with equal keys can decide together (:meth:`decide_many`)."""
        return ("mda", self.rule, self.plant.params.u_max, self.expert.K.tobytes())

    @staticmethod
    def decide_many(arbiters: list[MaxwellsDemon], X: np.ndarray, U_h: np.ndarray):
        """:meth:`step` of S arbiters sharing a :attr:`batch_key`: X (S, 6), U_h (S, 2).

        Returns ``(BatchDecision, commit)``; MDA is stateless, ``commit`` does nothing.
        """
        a = arbiters[0]
        u_h = a.plant.clip_input(U_h)
        u_a = a.plant.clip_input(X @ a.expert.K.T)
        if a.rule == "half-plane":
            ok = np.einsum("si,si->s", u_h, u_a) >= 0.0
            return BatchDecision(u=np.where(ok[:, None], u_h, 0.0), theta=ok.astype(float), u_a=u_a,
                                 u_h=u_h, mode=np.where(ok, 0, 1)), no_commit
        passed = np.sign(u_h) == np.sign(u_a)
        return BatchDecision(u=np.where(passed, u_h, 0.0), theta=passed.mean(axis=1), u_a=u_a, u_h=u_h,
                             mode=2 - passed.sum(axis=1)), no_commit

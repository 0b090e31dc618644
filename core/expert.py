"""The expert model: mission objective (Q, R) and control strategy K_e (eqs. 2-6)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .ioc import fit_gain, inverse_lqr, recover_weights
from .lqr import dlqr
from .plant import PlanarQuadrotor

#: Objective of the shipped simulated expert: the guide's, with the vertical-speed weight
#: raised from 1e-6 to 3e-5 so that the expert's mission is the paper's - land *slowly*:
#: from (300, 600) it touches down after ~5.8 s at ~4 px/s (at 1e-6: 3.8 s, 51 px/s, and
#: an objective that is indifferent to hard landings).
DEFAULT_Q = np.diag([3e-5, 3e-5, 1e-6, 3e-5, 0.1, 0.01])
DEFAULT_R = np.eye(2)

FIT_METHODS = ("inverse-lqr", "kkt")


def _json_safe(value):
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value


@dataclass
class ExpertModel:
    """Quadratic objective and LQR gain of the expert.

    Attributes
    ----------
    w : ndarray, shape (8,)
        Feature weights ``[diag Q, diag R]``, ``||w|| = 1`` (eq. 4).
    Q : ndarray, shape (6, 6)
    R : ndarray, shape (2, 2)
    K : ndarray, shape (2, 6)
        ``u_e = K x`` (eq. 6); ``A + B K`` is Schur stable.
    diagnostics : dict
        How the model was obtained (method, demonstrations, fit errors).
    """

    w: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    diagnostics: dict = field(default_factory=dict)

    @classmethod
    def from_weights(cls, plant: PlanarQuadrotor, w: np.ndarray, diagnostics: dict | None = None) -> "ExpertModel":
        """Model from feature weights ``w`` (8,), normalised to unit norm."""
        w = np.asarray(w, dtype=float)
        if w.shape != (8,):
            raise ValueError(f"w must be (8,), found {w.shape}")
        if np.any(w[:6] < 0) or np.any(w[6:] <= 0):
            raise ValueError(f"state weights must be >= 0 and input weights > 0, found {w}")
        w = w / np.linalg.norm(w)
        Q, R = np.diag(w[:6]), np.diag(w[6:])
        K = dlqr(plant.A, plant.B, Q, R)
        if np.max(np.abs(np.linalg.eigvals(plant.A + plant.B @ K))) >= 1:
            raise ValueError("the expert gain does not stabilise the plant")
        return cls(w=w, Q=Q, R=R, K=K, diagnostics=dict(diagnostics or {}))

    @classmethod
    def from_qr(cls, plant: PlanarQuadrotor, Q: np.ndarray, R: np.ndarray) -> "ExpertModel":
        """Model from a known diagonal objective (scaled so that ``||w|| = 1``)."""
        Q, R = np.asarray(Q, float), np.asarray(R, float)
        if Q.shape != (6, 6) or R.shape != (2, 2):
            raise ValueError(f"Q must be (6, 6) and R (2, 2), found {Q.shape} and {R.shape}")
        if np.any(Q != np.diag(np.diag(Q))) or np.any(R != np.diag(np.diag(R))):
            raise ValueError("Q and R must be diagonal (the features are x_i^2 and u_j^2)")
        return cls.from_weights(plant, np.concatenate([np.diag(Q), np.diag(R)]),
                                {"method": "from_qr"})

    @classmethod
    def default(cls, plant: PlanarQuadrotor) -> "ExpertModel":
        """The objective of the shipped simulated expert."""
        return cls.from_qr(plant, DEFAULT_Q, DEFAULT_R)

    @classmethod
    def fit(cls, plant: PlanarQuadrotor, demos, method: str = "inverse-lqr") -> "ExpertModel":
        """Fit from demonstrations ``[(xs (T+1, 6), us (T, 2)), ...]``.

        ``"inverse-lqr"`` (default, noise-robust): least-squares gain over the
        unsaturated samples of all demonstrations, then the diagonal ``(Q, R = I)``
        whose LQR gain matches it. ``"kkt"`` (the paper): KKT recovery (eq. 5) per
        demonstration, weights averaged and renormalised. Cut demonstrations at
        touchdown (the ground contact is not part of the linear model).
        """
        if method not in FIT_METHODS:
            raise ValueError(f"unknown fit method {method!r}; choose one of {FIT_METHODS}")
        demos = list(demos)
        if not demos:
            raise ValueError("need at least one demonstration")
        if method == "kkt":
            results = [recover_weights(plant.A, plant.B, xs, us) for xs, us in demos]
            w = np.mean([r.w for r in results], axis=0)
            # Noise can push weights below zero; project onto w >= 0 and report it.
            clipped = [int(i) for i in np.flatnonzero(w[:6] < 0)]
            w[:6] = np.maximum(w[:6], 0.0)
            diag = {"method": "kkt", "demos": len(demos), "clipped_weights": clipped,
                    "rank": [r.rank for r in results],
                    "condition": [r.condition for r in results]}
            return cls.from_weights(plant, w, diag)
        K_ls = fit_gain(demos)
        Q, R, info = inverse_lqr(plant.A, plant.B, K_ls)
        w = np.concatenate([np.diag(Q), np.diag(R)])
        diag = {"method": "inverse-lqr", "demos": len(demos), "gain_fit_error": info["gain_error"],
                "samples": int(sum(len(us) for _, us in demos))}
        return cls.from_weights(plant, w, diag)

    def to_dict(self) -> dict:
        """JSON-ready form (numpy scalars to floats, non-finite numbers to None)."""
        return {"w": self.w.tolist(), "K": self.K.tolist(), "diagnostics": _json_safe(self.diagnostics)}

    @classmethod
    def from_dict(cls, plant: PlanarQuadrotor, data: dict) -> "ExpertModel":
        """The model of :meth:`to_dict`; only ``w`` is read (``K`` is recomputed by LQR)."""
        if not isinstance(data, dict) or "w" not in data:
            found = sorted(data) if isinstance(data, dict) else type(data).__name__
            raise ValueError(f"an expert model needs 'w', its 8 objective weights (diag Q, then diag R), "
                             f"as ExpertModel.to_dict() writes it; found {found}")
        return cls.from_weights(plant, np.asarray(data["w"], float), data.get("diagnostics"))

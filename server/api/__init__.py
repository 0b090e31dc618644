"""The experimenter REST API under /api: :func:`build_router` (experimenter.py), one module per
resource (studies, participants, trials, results, checks)."""

from .experimenter import build_router

__all__ = ["build_router"]

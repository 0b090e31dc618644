"""The experimenter REST API under /api: :func:`build_router` (experimenter.py, studies.py)."""

from .experimenter import build_router

__all__ = ["build_router"]

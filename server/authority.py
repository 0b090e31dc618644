"""The authority indicator of each condition for the server's own displays and the page.

The participant page, the dashboard and the 3D monitor show the human's authority theta with
the colours and words of the condition registry (:mod:`studies.conditions`, docs/participant.md):
the page reads :func:`table` as ``/static/authority.json``; this module reads it for the monitor.
"""

from __future__ import annotations

from studies import conditions


def table() -> dict:
    """The page's authority table (every registered condition's indicator)."""
    return conditions.page_table()


def theta_stops(condition: str = "hybrid") -> tuple[tuple[float, tuple[int, int, int]], ...]:
    """``((theta, (r, g, b)), ...)`` of ``condition``'s indicator, by increasing theta."""
    return conditions.get(condition).theta_stops()


def legend(condition: str = "hybrid") -> str:
    """``"red 0 · yellow 0.5 · blue 1"``: the colour names of ``condition``'s theta values."""
    return conditions.get(condition).legend()

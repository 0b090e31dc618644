"""The authority table (``web/authority.json``) for the server's own displays.

The participant page, the dashboard and the 3D monitor show the human's authority theta with
the colours and words of that one file (docs/participant.md); this module reads it for the
monitor. Read once, on first use.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

TABLE_PATH = Path(__file__).resolve().parent.parent / "web" / "authority.json"  # beside server/, as the page


@lru_cache(maxsize=1)
def table() -> dict:
    try:
        return json.loads(TABLE_PATH.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RuntimeError(f"the authority table {TABLE_PATH} is missing; it ships with the page in web/ "
                           "(the monitor's colours and the page's indicator come from it)") from None


def theta_stops(condition: str = "hybrid") -> tuple[tuple[float, tuple[int, int, int]], ...]:
    """``((theta, (r, g, b)), ...)`` of ``condition``'s indicator, by increasing theta."""
    entry = table()["conditions"][condition]
    return tuple((float(s["theta"]), tuple(int(c) for c in s["color"]))
                 for s in sorted(entry["states"], key=lambda s: s["theta"]))


def legend(condition: str = "hybrid") -> str:
    """``"red 0 · yellow 0.5 · blue 1"``: the colour names of ``condition``'s theta values."""
    entry = table()["conditions"][condition]
    return " \u00b7 ".join(f"{s['name']} {s['theta']:g}" for s in sorted(entry["states"], key=lambda s: s["theta"]))

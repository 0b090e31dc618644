"""The keyboard table (``web/keyboard.json``) for the server: the levelling on release.

The participant page reads the keys and the ramp from the same file; while a keyboard's
horizontal axis is released the page flags its input ``level`` and the session's tick sets
``u_x`` from the tick's state with this file's ``level_on_release`` gains
(:func:`core.keyboard.level_input`; docs/participant.md, *Keyboard*). Read once, on first use.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from core.keyboard import Keyboard, Levelling, level_input

TABLE_PATH = Path(__file__).resolve().parent.parent / "web" / "keyboard.json"  # beside server/, as the page


@lru_cache(maxsize=1)
def keyboard() -> Keyboard:
    try:
        return Keyboard.from_dict(json.loads(TABLE_PATH.read_text(encoding="utf-8")))
    except FileNotFoundError:
        raise RuntimeError(f"the keyboard table {TABLE_PATH} is missing; it ships with the page in web/ "
                           "(the page's keys and the server's levelling on release come from it)") from None


def levelling(enabled: bool) -> Levelling | None:
    """The levelling a session applies: the table's, or None (``studies.plan.keyboard_levelled``)."""
    return keyboard().levelling if enabled else None


def tick_input(lev: Levelling | None, u: tuple, level: bool, x) -> tuple[tuple, int]:
    """The input a tick applies and its stored ``levelled``: ``u`` levelled on this tick's state
    ``x`` when the page flagged ``level`` and the session levels, else ``u`` as it is."""
    if lev is None or not level:
        return u, 0
    return tuple(level_input(u, True, x, lev).tolist()), 1

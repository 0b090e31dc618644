"""What the store's query modules share: decoded rows, checked ids, the NotFound error."""

from __future__ import annotations

import json
import sqlite3

MAX_ID = 2**63 - 1  # SQLite's INTEGER range: larger ids cannot exist (and cannot be bound)


class NotFound(LookupError):
    pass


def check_id(kind: str, value: int) -> None:
    """An id outside SQLite's integer range names nothing (and SQLite could not bind it)."""
    if not -MAX_ID - 1 <= value <= MAX_ID:
        raise NotFound(f"no {kind} with id {value}")


def decode(row: sqlite3.Row | None, json_cols: tuple[str, ...] = ()) -> dict | None:
    if row is None:
        return None
    d = dict(row)
    for c in json_cols:
        if d.get(c) is not None:
            d[c] = json.loads(d[c])
    return d

"""What the store tests share: a store with trials, tick rows in the stored column order, the
tables of earlier releases (to migrate from)."""

from __future__ import annotations

import numpy as np

from records.store import Store

OLD_TICKS_TABLE = """
CREATE TABLE ticks (
    trial_id INTEGER NOT NULL, k INTEGER NOT NULL, t REAL NOT NULL, lateness REAL NOT NULL,
    x0 REAL, x1 REAL, x2 REAL, x3 REAL, x4 REAL, x5 REAL,
    xn0 REAL, xn1 REAL, xn2 REAL, xn3 REAL, xn4 REAL, xn5 REAL,
    uh0 REAL, uh1 REAL, ua0 REAL, ua1 REAL, u0 REAL, u1 REAL,
    theta REAL NOT NULL, mode INTEGER NOT NULL, stale INTEGER NOT NULL,
    PRIMARY KEY (trial_id, k)) WITHOUT ROWID;
"""


def make_trials(store: Store, n: int) -> list[int]:
    study = store.create_study("s", {}, seed=1)
    pid = store.conn().execute(
        "INSERT INTO participants (study_id, token, role, enrollment_index, condition_order, seed, created_at) "
        "VALUES (?, 'tok', 'novice', 0, '[]', 0, 0) RETURNING id", (study["id"],)).fetchone()[0]
    return [store.create_trial(pid, i, 0, "manual", [0.0] * 6, i, 300, 0.033)["id"] for i in range(n)]


def tick_rows(trial_id: int, ks, rng, first_layout: bool = False) -> list[tuple]:
    """Random tick rows in records.ticks.COLUMNS order; ``first_layout``: the first release's 24
    values a tick (before the guard's evidence and the latency)."""
    rows = []
    for k in ks:
        row = (trial_id, k, k * 0.033, float(rng.uniform(0, 1e-3)), *rng.normal(0, 100, 12).tolist(),
               *rng.uniform(-1, 1, 6).tolist(), float(rng.choice([0.0, 0.5, 1.0])), int(rng.integers(0, 3)),
               int(rng.integers(0, 2)))
        if not first_layout:
            row += (*rng.uniform(0, 1e4, 3).tolist(), float(rng.integers(0, 2)), *rng.uniform(0, 200, 2).tolist(),
                    float(rng.integers(0, 2)))
        rows.append(row)
    return rows


def expected(row: tuple) -> dict:
    """A tick of the first layout as it reads back today: the fields appended since are empty (NaN)."""
    nan = float("nan")
    later = list(row[25:]) if len(row) > 25 else [nan] * 7
    return {"k": row[1], "t": row[2], "lateness": row[3], "x": list(row[4:10]), "x_next": list(row[10:16]),
            "u_h": list(row[16:18]), "u_a": list(row[18:20]), "u": list(row[20:22]), "theta": row[22],
            "mode": row[23], "stale": bool(row[24]), "losses": later[:3], "recoverable": later[3],
            "rtt_ms": later[4], "input_age_ms": later[5], "levelled": later[6]}


def assert_ticks(got: list[dict], want: list[dict]) -> None:
    """Ticks equal field by field, NaN (not recorded) equal to NaN. Exactly: the store keeps
    float64 as it was given (no arithmetic between), so a tolerance would hide a lossy layout."""
    np.testing.assert_equal(got, want)


# The tick table of the releases before the compact layout (server/store.py at 5479c95, now records/):
# blocks of 8 ticks (1.5 KB) in a WITHOUT ROWID table keyed by (trial_id, k0).


V1_BLOCKS_TABLE = """
CREATE TABLE tick_blocks (
    trial_id INTEGER NOT NULL, k0 INTEGER NOT NULL, k1 INTEGER NOT NULL, n INTEGER NOT NULL,
    data BLOB NOT NULL, PRIMARY KEY (trial_id, k0)) WITHOUT ROWID;
"""


def encode(rows: list[tuple]) -> bytes:
    """Rows (of either layout) as block bytes of their own layout."""
    return np.array([r[1:] for r in rows], dtype="<f8").tobytes()


def encode_today(rows: list[tuple]) -> bytes:
    """Rows of the first layout as a block of today's layout (the later fields NaN)."""
    from records import ticks
    return ticks.widen(np.array([r[1:] for r in rows], dtype="<f8")).tobytes()

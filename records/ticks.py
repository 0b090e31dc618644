"""One tick as stored: the layout every writer and reader of ticks uses, defined once.

A tick is the :data:`FIELDS` in order. Eight of them are the fields of a
:class:`core.batch.BatchRecord` row (what the plant and the arbiter did); the session adds
``t`` (s since the trial's first tick), ``lateness`` (s after the deadline) and ``stale``.
A stored block holds consecutive ticks of one trial as little-endian float64, row-major,
:data:`WIDTH` values per tick (the columns without ``trial_id``).

* :func:`encode_batch` - the rows of one batched tick of S trials (the clock, the simulation);
* :func:`encode_rows` - rows given as tuples in :data:`COLUMNS` order (tests, old layouts);
* :func:`decode` / :func:`tick_dict` - back to one dict per tick (``Store.iter_ticks``);
* :data:`EXPORT_COLUMNS` / :func:`export_values` - the columns of the long-format CSV export.
"""

from __future__ import annotations

from dataclasses import dataclass
from operator import itemgetter

import numpy as np

#: Names of the six state components (x, y in px; their rates; attitude psi in rad and its rate).
STATE_NAMES = ("x", "y", "xdot", "ydot", "psi", "psidot")


@dataclass(frozen=True)
class Field:
    """One field of a tick.

    ``name`` is its key in a decoded tick (and its attribute in a ``core.batch.BatchRecord``
    where it has one); ``columns`` its stored column names (the first release's ``ticks``
    table, still read by the migration); ``export`` its columns in the CSV export (none: not
    exported); ``kind`` how a value is decoded (``float``: a list when there are several).
    """

    name: str
    columns: tuple[str, ...]
    export: tuple[str, ...]
    kind: type = float


FIELDS = (
    Field("k", ("k",), ("k",), int),
    Field("t", ("t",), ("t",)),
    Field("lateness", ("lateness",), ("lateness",)),
    Field("x", tuple(f"x{i}" for i in range(6)), tuple(f"x_{n}" for n in STATE_NAMES)),
    Field("x_next", tuple(f"xn{i}" for i in range(6)), ()),
    Field("u_h", ("uh0", "uh1"), ("uh_x", "uh_y")),
    Field("u_a", ("ua0", "ua1"), ("ua_x", "ua_y")),
    Field("u", ("u0", "u1"), ("u_x", "u_y")),
    Field("theta", ("theta",), ("theta",)),
    Field("mode", ("mode",), ("mode",), int),
    Field("stale", ("stale",), ("stale",), bool),
)
#: The fields the session (not the batch) supplies.
SESSION_FIELDS = ("t", "lateness", "stale")
#: Stored columns of a tick, trial_id first (a block stores them without trial_id).
COLUMNS = ("trial_id", *(c for f in FIELDS for c in f.columns))
WIDTH = len(COLUMNS) - 1
DTYPE = "<f8"  # on every machine
BYTES = 8 * WIDTH  # one tick in a block
#: Ticks per stored block by default: a 5-tick block (960 bytes) takes a quarter of a 4 KiB
#: page, so the pages of a table written in arrival order hold the data with ~7 % to spare
#: (8-tick blocks, 1.5 KB, fit only two to a page: 33 %).
BLOCK = 5
#: Tick columns of the long-format export (after trial_id, participant_id and condition).
EXPORT_COLUMNS = tuple(c for f in FIELDS for c in f.export)


def _spans() -> list[tuple[Field, int, int]]:
    out, start = [], 0
    for f in FIELDS:
        out.append((f, start, start + len(f.columns)))
        start += len(f.columns)
    return out


_SPANS = _spans()


def _getter(f: Field, a: int, b: int):
    if b - a > 1:
        return itemgetter(slice(a, b))
    if f.kind is float:
        return itemgetter(a)
    kind = f.kind
    return lambda r: kind(r[a])


_DECODE = tuple((f.name, _getter(f, a, b)) for f, a, b in _SPANS)
_EXPORTED = tuple((f.name, len(f.columns) > 1, f.kind is bool) for f in FIELDS if f.export)


def encode_batch(batch, t, lateness, stale) -> np.ndarray:
    """Stored rows of one batched tick of S trials, shape (S, WIDTH), little-endian float64.

    ``batch`` is a :class:`core.batch.BatchRecord`; ``t``, ``lateness``, ``stale`` are (S,)
    (or scalars, the same for every row).
    """
    given = {"t": t, "lateness": lateness, "stale": stale}
    out = np.empty((len(batch), WIDTH), dtype=DTYPE)
    for f, a, b in _SPANS:
        value = given[f.name] if f.name in given else getattr(batch, f.name)
        if b - a > 1:
            out[:, a:b] = value
        else:
            out[:, a] = value
    return out


def encode_rows(rows) -> bytes:
    """The block bytes of tick rows given as tuples in :data:`COLUMNS` order (trial_id first)."""
    for r in rows:
        if len(r) != len(COLUMNS):
            raise ValueError(f"tick rows must have {len(COLUMNS)} values ({', '.join(COLUMNS)}), found {len(r)}")
    return np.array([r[1:] for r in rows], dtype=DTYPE).tobytes()


def check_block(n: int, data: bytes) -> None:
    """A block of ``n`` ticks must hold exactly ``n`` rows' bytes."""
    if len(data) != BYTES * n:
        raise ValueError(f"a block of {n} ticks must hold {BYTES * n} bytes, found {len(data)}")


def decode(data: bytes) -> np.ndarray:
    """A stored block as rows, shape (n, WIDTH)."""
    return np.frombuffer(data, dtype=DTYPE).reshape(-1, WIDTH)


def tick_dict(row: list[float]) -> dict:
    """One decoded row (a list of WIDTH floats) as a tick: list-valued x, x_next, u_h, u_a, u."""
    return {name: get(row) for name, get in _DECODE}


def export_values(tick: dict) -> list:
    """A decoded tick's values in :data:`EXPORT_COLUMNS` order (a flag as 0 or 1)."""
    out: list = []
    for name, several, flag in _EXPORTED:
        v = tick[name]
        if several:
            out += v
        else:
            out.append(int(v) if flag else v)
    return out

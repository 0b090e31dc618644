"""One tick as stored: the layout every writer and reader of ticks uses, defined once.

A tick is the :data:`FIELDS` in order. Ten of them are the fields of a
:class:`core.batch.BatchRecord` row (what the plant and the arbiter did, the guard's evidence);
the session adds ``t`` (s since the trial's first tick), ``lateness`` (s after the deadline),
``stale``, the participant's path: ``rtt_ms`` and ``input_age_ms``, and ``levelled`` (the
keyboard's levelling on release set the torque).
A stored block holds consecutive ticks of one trial as little-endian float64, row-major,
:data:`WIDTH` values per tick (the columns without ``trial_id``).

Fields are only ever appended. A block written by an earlier layout (fewer columns a tick:
:data:`LAYOUT_WIDTHS`) is read back with the later fields empty (NaN), so an old database needs
no rewrite of its ticks (:func:`decode_block`). NaN in a stored tick means "not recorded":
``loss_*`` when the guard did not evaluate the modes that tick, ``rtt_ms`` when no state had
acknowledged an input yet.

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
    unit: str = ""
    description: str = ""


FIELDS = (
    Field("k", ("k",), ("k",), int, "step", "Step of the trial (0 = the first tick); the tick's input is applied at step k."),
    Field("t", ("t",), ("t",), unit="s", description="Server time of the tick since the trial's first tick."),
    Field("lateness", ("lateness",), ("lateness",), unit="s",
          description="How long after its 30 Hz deadline the server stepped the tick."),
    Field("x", tuple(f"x{i}" for i in range(6)), tuple(f"x_{n}" for n in STATE_NAMES),
          unit="px, px, px/s, px/s, rad, rad/s",
          description="State at the start of the tick: horizontal and vertical position (pad centre and ground "
                      "at 0), their rates, attitude (positive: tilted so that the craft accelerates left) and its rate."),
    Field("x_next", tuple(f"xn{i}" for i in range(6)), (), unit="as x", description="State after the tick."),
    Field("u_h", ("uh0", "uh1"), ("uh_x", "uh_y"), unit="1 (in [-1, 1])",
          description="Human input as the plant sees it (torque, thrust), clipped to [-1, 1]."),
    Field("u_a", ("ua0", "ua1"), ("ua_x", "ua_y"), unit="1 (in [-1, 1])",
          description="Automation (expert) input clip(K_e x); 0 under manual control."),
    Field("u", ("u0", "u1"), ("u_x", "u_y"), unit="1 (in [-1, 1])",
          description="Shared input applied: clip(theta u_h + (1 - theta) u_a)."),
    Field("theta", ("theta",), ("theta",), unit="1", description="Human control authority this tick (1, 0.5 or 0 for hybrid)."),
    Field("mode", ("mode",), ("mode",), int, "index", description="The arbiter's mode (hybrid: index into its modes)."),
    Field("stale", ("stale",), ("stale",), bool, "0/1",
          description="1 if the tick held zero input because none arrived for 0.5 s or the page was hidden."),
    Field("losses", ("loss_1", "loss_half", "loss_0"), ("loss_1", "loss_half", "loss_0"), unit="1 (cost)",
          description="The hybrid guard's loss of each mode (theta = 1, 0.5, 0) this tick; inf: the mode was "
                      "not eligible (after its 0.5 s commitment the expert alone could no longer land); empty: "
                      "not evaluated (not hybrid, or a previous guard in warm-up or dwell)."),
    Field("recoverable", ("recoverable",), ("recoverable",), unit="0/1",
          description="1 if the chosen mode passed the hybrid guard's recoverability test this tick, 0 if no "
                      "mode did (none was excluded; the losses decided alone); empty where it was not evaluated."),
    Field("rtt_ms", ("rtt_ms",), ("rtt_ms",), unit="ms",
          description="The page's newest round trip, as its input applied this tick reported it: input sent -> "
                      "the state that applied it received (page clock), minus how long the server held that input "
                      "(server clock; docs/latency.md); empty until known. Simulated studies: the simulated path."),
    Field("input_age_ms", ("input_age_ms",), ("input_age_ms",), unit="ms",
          description="Age of the input this tick applied: server receipt -> this tick (server clock); empty "
                      "when the tick held no input."),
    Field("levelled", ("levelled",), ("levelled",), unit="0/1",
          description="1 if the keyboard's levelling on release set u_h's torque this tick: the participant's "
                      "left/right keys were released, and u_h_x = clip(-(kp psi + kd psidot)) from x with "
                      "web/keyboard.json's gains (docs/participant.md, Keyboard); 0 if not; empty where not "
                      "recorded (simulations, ticks stored before it existed)."),
)
#: The fields the session (not the batch) supplies.
SESSION_FIELDS = ("t", "lateness", "stale", "rtt_ms", "input_age_ms", "levelled")
#: Stored columns of a tick, trial_id first (a block stores them without trial_id).
COLUMNS = ("trial_id", *(c for f in FIELDS for c in f.columns))
WIDTH = len(COLUMNS) - 1
DTYPE = "<f8"  # on every machine
BYTES = 8 * WIDTH  # one tick in a block
#: Values a tick of each earlier layout stored (a block of those is read with the later fields
#: empty): 24 before the guard's evidence and the participant's latency, 30 before ``levelled``.
LAYOUT_WIDTHS = (24, 30, WIDTH)
#: Ticks per stored block by default: a 4-tick block (992 bytes, 31 values a tick) takes a
#: quarter of a 4 KiB page, so the pages of a table written in arrival order hold the data with
#: ~3 % to spare (960-byte blocks of 30 values: ~7 %; 5-tick blocks of 30 values, 1.2 KB, fit
#: three to a page: ~12 %; 8-tick blocks of the first layout, 1.5 KB, fit only two: 33 %).
BLOCK = 4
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


def encode_batch(batch, t, lateness, stale, rtt_ms=np.nan, input_age_ms=np.nan, levelled=np.nan) -> np.ndarray:
    """Stored rows of one batched tick of S trials, shape (S, WIDTH), little-endian float64.

    ``batch`` is a :class:`core.batch.BatchRecord`; the session fields ``t``, ``lateness``,
    ``stale``, ``rtt_ms``, ``input_age_ms``, ``levelled`` are (S,) (or scalars, the same for
    every row).
    """
    given = {"t": t, "lateness": lateness, "stale": stale, "rtt_ms": rtt_ms, "input_age_ms": input_age_ms,
             "levelled": levelled}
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
    """A block in the current layout as rows, shape (n, WIDTH)."""
    return np.frombuffer(data, dtype=DTYPE).reshape(-1, WIDTH)


def widen(rows: np.ndarray) -> np.ndarray:
    """Rows of an earlier layout, shape (n, w) with w in :data:`LAYOUT_WIDTHS`, as (n, WIDTH):
    the fields appended since are empty (NaN)."""
    n, w = rows.shape
    if w == WIDTH:
        return rows
    if w not in LAYOUT_WIDTHS:
        raise ValueError(f"a tick row of {w} values is of no known layout (widths {LAYOUT_WIDTHS})")
    out = np.full((n, WIDTH), np.nan, dtype=DTYPE)
    out[:, :w] = rows
    return out


def decode_block(n: int, data: bytes) -> np.ndarray:
    """A stored block of ``n`` ticks in any layout of :data:`LAYOUT_WIDTHS`, shape (n, WIDTH)."""
    if n <= 0 or len(data) % (8 * n):
        raise ValueError(f"a block of {n} ticks cannot hold {len(data)} bytes")
    return widen(np.frombuffer(data, dtype=DTYPE).reshape(n, len(data) // (8 * n)))


def tick_dict(row: list[float]) -> dict:
    """One decoded row (a list of WIDTH floats) as a tick: list-valued x, x_next, u_h, u_a, u."""
    return {name: get(row) for name, get in _DECODE}


def _missing(v: float):
    return None if v != v else v  # NaN: not recorded


def export_values(tick: dict) -> list:
    """A decoded tick's values in :data:`EXPORT_COLUMNS` order (a flag as 0 or 1; NaN, "not
    recorded", as None: an empty CSV cell, a JSON null)."""
    out: list = []
    for name, several, flag in _EXPORTED:
        v = tick[name]
        if several:
            out += map(_missing, v)
        else:
            out.append(int(v) if flag else _missing(v))
    return out


def json_value(v):
    """A tick value for strict JSON: NaN (not recorded) as null, an infinite loss (a mode not
    eligible) as the string ``"inf"``; lists element-wise."""
    if isinstance(v, list):
        return [json_value(e) for e in v]
    if isinstance(v, float) and not -np.inf < v < np.inf:
        return None if v != v else ("inf" if v > 0 else "-inf")
    return v


def json_tick(tick: dict) -> dict:
    """A decoded tick (:func:`tick_dict`) with every value made strict JSON (:func:`json_value`)."""
    return {k: json_value(v) for k, v in tick.items()}

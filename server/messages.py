"""Wire messages of the participant protocol (docs/protocol.md): parse, validate, build.

Parsing never lets a non-finite or out-of-range number through: every problem becomes a
:class:`BadMessage` with a stable ``code`` and a message saying what was expected.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import orjson

CLIENT_TYPES = ("input", "ready", "meta", "visibility")


class BadMessage(ValueError):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


@dataclass(frozen=True)
class ClientMessage:
    type: str
    u: tuple[float, float] | None = None  # input
    hidden: bool | None = None  # visibility
    data: dict | None = None  # meta


def _reject_constant(name: str):
    raise BadMessage("non_finite", f"{name} is not allowed: numbers must be finite JSON numbers")


def _number(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadMessage("bad_message", f"{what} must be a number, found {type(v).__name__} {v!r}"[:200])
    if isinstance(v, float) and not math.isfinite(v):
        raise BadMessage("non_finite", f"{what} must be finite, found {v!r}")
    return float(v) if abs(v) <= 1e300 else math.copysign(math.inf, v)


def parse_client(text: str) -> ClientMessage:
    """One client frame to a :class:`ClientMessage`, or :class:`BadMessage`."""
    try:
        obj = orjson.loads(text)  # fast path: strict JSON (no NaN/Infinity literals)
    except orjson.JSONDecodeError:
        try:  # the standard parser names what is wrong (NaN/Infinity: non_finite)
            obj = json.loads(text, parse_constant=_reject_constant)
        except BadMessage:
            raise
        except (ValueError, RecursionError) as exc:
            raise BadMessage("invalid_json", f"the frame is not valid JSON ({exc}); "
                                             "send one JSON object per frame") from None
    if not isinstance(obj, dict):
        raise BadMessage("bad_message", f"a message must be a JSON object with a \"type\", found {type(obj).__name__}")
    kind = obj.get("type")
    if not isinstance(kind, str):
        raise BadMessage("bad_message", "a message needs a string field \"type\"; "
                                        f"expected one of {list(CLIENT_TYPES)}")
    if kind == "input":
        u = obj.get("u")
        if not isinstance(u, list) or len(u) != 2:
            found = f"a list of {len(u)}" if isinstance(u, list) else type(u).__name__
            raise BadMessage("bad_message", f"input.u must be a list of 2 numbers [u_x, u_y], found {found}")
        ux, uy = _number(u[0], "u[0]"), _number(u[1], "u[1]")
        if not (math.isfinite(ux) and math.isfinite(uy)):
            raise BadMessage("non_finite", f"input.u must be finite, found {u!r}"[:200])
        if abs(ux) > 1.0 or abs(uy) > 1.0:
            raise BadMessage("out_of_range", f"input.u must lie in [-1, 1] per axis, found [{ux:g}, {uy:g}]; "
                                             "scale the stick axes to [-1, 1] (the input was ignored)")
        return ClientMessage("input", u=(ux, uy))
    if kind == "ready":
        return ClientMessage("ready")
    if kind == "visibility":
        hidden = obj.get("hidden")
        if not isinstance(hidden, bool):
            raise BadMessage("bad_message", f"visibility.hidden must be true or false, found {hidden!r}"[:200])
        reason = obj.get("reason")
        if reason is not None and not (isinstance(reason, str) and len(reason) <= 40):
            raise BadMessage("bad_message", "visibility.reason must be a short string "
                                            "(e.g. \"blur\", \"visibilitychange\") when given")
        return ClientMessage("visibility", hidden=hidden, data={"reason": reason} if reason else None)
    if kind == "meta":
        data = {k: v for k, v in obj.items() if k != "type"}
        try:
            json.dumps(data, allow_nan=False)
        except ValueError:
            raise BadMessage("non_finite", "meta must not contain non-finite numbers") from None
        return ClientMessage("meta", data=data)
    raise BadMessage("unknown_type", f"unknown message type {kind!r}"[:120] + f"; expected one of {list(CLIENT_TYPES)}")


def dumps(msg: dict) -> str:
    """Server messages are strict JSON (no NaN/Infinity)."""
    return json.dumps(msg, allow_nan=False, separators=(",", ":"))


def dumps_state(msg: dict) -> bytes:
    """The 30 Hz ``state`` frame as UTF-8 JSON, with orjson (~10x faster than json on float lists).

    Its numbers come from the plant, which only ever sees finite inputs and states; orjson
    would write a non-finite float as ``null`` rather than fail, so :func:`dumps` stays the
    strict path for everything else.
    """
    return orjson.dumps(msg)


def error(code: str, message: str, **extra) -> str:
    return dumps({"type": "error", "code": code, "message": message, **extra})

"""Wire messages of the participant protocol (docs/protocol.md): parse, validate, build.

The server's messages are built here (the ``server messages`` section at the end): the
protocol decides what to say and hands the values; the shape of each frame lives in one place.

Parsing never lets a non-finite or out-of-range number through: every problem becomes a
:class:`BadMessage` with a stable ``code`` and a message saying what was expected.

Nothing here recurses over client data: orjson parses (natively, nesting capped at 1024),
and the shape checks walk with an explicit stack. ``meta`` frames are at most
``META_MAX_BYTES`` and ``META_MAX_DEPTH`` deep; ``visibility`` takes only its two fields; the
latency messages (``ping``, ``device_check``, ``latency``) take only theirs, each number bounded.
"""

from __future__ import annotations

import json
import math
from typing import NamedTuple

import orjson

#: Version of the participant WebSocket protocol (docs/protocol.md). 2: input sequence numbers
#: and the page's clock, state acknowledgements, ping/pong, the device check, latency summaries.
PROTOCOL_VERSION = 2
CLIENT_TYPES = ("input", "ready", "meta", "visibility", "answers", "ping", "device_check", "latency")
META_MAX_BYTES = 4096  # a whole meta frame, as sent
META_MAX_DEPTH = 8  # nesting of objects and arrays, the frame itself counting as 1
VISIBILITY_FIELDS = frozenset({"type", "hidden", "reason"})
ANSWERS_FIELDS = frozenset({"type", "questionnaire", "block", "answers"})
ANSWERS_MAX_BYTES = 16384  # a whole answers frame, as sent (a free-text item holds at most 2000 characters)
ANSWERS_MAX_ITEMS = 30
LATENCY_MAX_BYTES = 1024  # a whole ping, device_check or latency frame, as sent
PAGE_CLOCK_MAX = 1e12  # ms: performance.now() of a page open for 30 years
SEQ_MAX, RTT_MAX, FPS_MAX = 2**53, 60_000.0, 1000.0
#: An input's optional path fields: name -> (lo, hi); ``seq`` an integer (docs/protocol.md).
INPUT_PATH = {"seq": (0, SEQ_MAX), "t": (0.0, PAGE_CLOCK_MAX), "rtt": (0.0, RTT_MAX), "fps": (0.0, FPS_MAX)}
#: The fields of the latency messages: name -> (lo, hi, integer); every one may be null.
PING_FIELDS = {"id": (0, 2**31, True), "t": (0.0, PAGE_CLOCK_MAX, False)}
CHECK_FIGURES = {"rtt_ms_median": (0.0, 60_000.0, False), "rtt_ms_p95": (0.0, 60_000.0, False),
                 "pings": (0, 1000, True), "fps": (0.0, 1000.0, False), "width": (0, 100_000, True),
                 "height": (0, 100_000, True), "drift": (0.0, 2.0, False)}
LATENCY_FIELDS = {"trial": (0, 2**63 - 1, True), "rtt_ms_median": (0.0, 60_000.0, False),
                  "rtt_ms_p95": (0.0, 60_000.0, False), "display_ms_median": (0.0, 60_000.0, False),
                  "display_ms_p95": (0.0, 60_000.0, False), "fps_median": (0.0, 1000.0, False),
                  "frames_dropped": (0, 10**7, True), "samples": (0, 10**7, True)}
DEVICES = ("gamepad", "keyboard")


class BadMessage(ValueError):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


class ClientMessage(NamedTuple):
    """One parsed client message (a tuple: built ~3x faster than a frozen dataclass, 60 times a
    second per session)."""

    type: str
    u: tuple[float, float] | None = None  # input
    level: bool = False  # input: a released keyboard's horizontal axis, levelled by the server
    hidden: bool | None = None  # visibility
    data: dict | None = None  # meta; answers: {"questionnaire", "block", "answers"}; ping, device_check, latency
    seq: int | None = None  # input: the page's sequence number
    sent: float | None = None  # input: the page's clock when it sent it, ms
    rtt: float | None = None  # input: the page's newest round trip, ms
    fps: float | None = None  # input: the page's frame rate, Hz


def _number(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadMessage("bad_message", f"{what} must be a number, found {type(v).__name__} {v!r}"[:200])
    v = float(v)  # orjson gives finite floats only, and ints beyond 64 bits as floats
    if not math.isfinite(v):
        raise BadMessage("non_finite", f"{what} must be finite, found {v!r}")
    return v


def _json_error(text: str, exc: orjson.JSONDecodeError) -> BadMessage:
    """What is wrong with a frame orjson refused, in the protocol's codes."""
    at = text[exc.pos:exc.pos + 8]
    if "infinity" in exc.msg.lower() or at.startswith(("NaN", "Infinity")):
        return BadMessage("non_finite", f"a number is not finite ({exc.msg}, at character {exc.pos}): NaN, "
                                        "Infinity and numbers beyond 1.8e308 are not allowed")
    if "depth" in exc.msg.lower() or "recursion" in exc.msg.lower():
        return BadMessage("too_deep", f"the frame is nested too deeply ({exc.msg}); "
                                      f"meta may nest at most {META_MAX_DEPTH} levels")
    return BadMessage("invalid_json", f"the frame is not valid JSON ({exc.msg} at character {exc.pos}); "
                                      "send one JSON object per frame")


def _depth(obj, limit: int) -> int:
    """Nesting depth of the objects and arrays of a parsed JSON value (the outermost counts 1,
    a scalar 0), walked with a stack; stops past ``limit`` (returns limit + 1)."""
    if not isinstance(obj, (dict, list)):
        return 0
    deepest, stack = 1, [(obj, 1)]
    while stack:
        v, d = stack.pop()
        for x in (v.values() if isinstance(v, dict) else v):
            if isinstance(x, (dict, list)):
                if d + 1 > deepest:
                    deepest = d + 1
                    if deepest > limit:
                        return deepest
                stack.append((x, d + 1))
    return deepest


def parse_client(text: str) -> ClientMessage:
    """One client frame to a :class:`ClientMessage`, or :class:`BadMessage`."""
    try:
        obj = orjson.loads(text)  # strict JSON: no NaN/Infinity, no overflowing number, no lone surrogate
    except orjson.JSONDecodeError as exc:
        raise _json_error(text, exc) from None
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
        level = obj.get("level", False)
        if level is not False and level is not True:
            raise BadMessage("bad_message", f"input.level must be true or false when given, found {level!r}"[:200])
        if len(obj) == 2 + ("level" in obj):  # no path fields (a client of protocol 1)
            return ClientMessage("input", (ux, uy), level)
        seq, t, rtt, fps = obj.get("seq"), obj.get("t"), obj.get("rtt"), obj.get("fps")
        if (type(seq) is int and 0 <= seq <= SEQ_MAX and type(t) is float and 0.0 <= t <= PAGE_CLOCK_MAX
                and (rtt is None or type(rtt) is float and 0.0 <= rtt <= RTT_MAX)
                and (fps is None or type(fps) is float and 0.0 <= fps <= FPS_MAX)):  # the page's own frames
            return ClientMessage("input", (ux, uy), level, None, None, seq, t, rtt, fps)
        return ClientMessage("input", (ux, uy), level, None, None,
                             *(_bounded(obj.get(k), f"input.{k}", lo, hi, k == "seq") for k, (lo, hi) in INPUT_PATH.items()))
    if kind == "ready":
        return ClientMessage("ready")
    if kind == "visibility":
        extra = sorted(set(obj) - VISIBILITY_FIELDS)
        if extra:
            raise BadMessage("bad_message", f"visibility takes only \"hidden\" and \"reason\", found "
                                            f"{', '.join(map(repr, extra))}"[:200])
        hidden = obj.get("hidden")
        if not isinstance(hidden, bool):
            raise BadMessage("bad_message", f"visibility.hidden must be true or false, found {hidden!r}"[:200])
        reason = obj.get("reason")
        if reason is not None and not (isinstance(reason, str) and len(reason) <= 40):
            raise BadMessage("bad_message", "visibility.reason must be a short string "
                                            "(e.g. \"blur\", \"visibilitychange\") when given")
        return ClientMessage("visibility", hidden=hidden, data={"reason": reason} if reason else None)
    if kind == "meta":
        if len(text) > META_MAX_BYTES:
            raise BadMessage("too_large", f"a meta message may have at most {META_MAX_BYTES} characters, found "
                                          f"{len(text)}; send the device description only")
        if _depth(obj, META_MAX_DEPTH) > META_MAX_DEPTH:
            raise BadMessage("too_deep", f"meta may nest objects and arrays at most {META_MAX_DEPTH} levels deep")
        return ClientMessage("meta", data={k: v for k, v in obj.items() if k != "type"})
    if kind == "answers":
        return _answers(text, obj)
    if kind in LATENCY_SPECS:
        return _latency_message(text, obj, kind)
    raise BadMessage("unknown_type", f"unknown message type {kind!r}"[:120] + f"; expected one of {list(CLIENT_TYPES)}")


def _answers(text: str, obj: dict) -> ClientMessage:
    """``answers``: flat, capped (size, item count, scalar values only); the items themselves
    are checked against the questionnaire asked (``studies.steps.answer_rows``)."""
    if len(text) > ANSWERS_MAX_BYTES:
        raise BadMessage("too_large", f"an answers message may have at most {ANSWERS_MAX_BYTES} characters, "
                                      f"found {len(text)}")
    extra = sorted(set(obj) - ANSWERS_FIELDS)
    if extra:
        raise BadMessage("bad_message", f"answers takes only \"questionnaire\", \"block\" and \"answers\", found "
                                        f"{', '.join(map(repr, extra))}"[:200])
    qid, block, answers = obj.get("questionnaire"), obj.get("block"), obj.get("answers")
    if not isinstance(qid, str) or len(qid) > 40:
        raise BadMessage("bad_message", "answers.questionnaire must be the id of the questionnaire asked")
    if isinstance(block, bool) or not isinstance(block, int) or not -1 <= block <= 10_000:
        raise BadMessage("bad_message", "answers.block must be the block of the questionnaire asked (an integer)")
    if not isinstance(answers, dict) or len(answers) > ANSWERS_MAX_ITEMS:
        raise BadMessage("bad_message", f"answers.answers must be an object of at most {ANSWERS_MAX_ITEMS} "
                                        "item ids -> number, text or null")
    for k, v in answers.items():
        if len(k) > 40 or not (v is None or isinstance(v, (str, int, float)) and not isinstance(v, bool)):
            raise BadMessage("bad_message", f"answers.answers[{k[:40]!r}] must be a number, a text or null")
    return ClientMessage("answers", data={"questionnaire": qid, "block": block, "answers": answers})


def _bounded(v, what: str, lo: float, hi: float, integer: bool = False):
    """An optional number (None when absent or null) in [lo, hi]."""
    if v is None:
        return None
    if integer and (isinstance(v, bool) or not isinstance(v, int)):
        raise BadMessage("bad_message", f"{what} must be an integer or null, found {v!r}"[:200])
    v = _number(v, what)
    if not lo <= v <= hi:
        raise BadMessage("out_of_range", f"{what} must lie in [{lo:g}, {hi:g}], found {v:g}")
    return int(v) if integer else v


def _device(v) -> dict | None:
    if v is None:
        return None
    if not isinstance(v, dict) or set(v) - {"id", "mapping"} or not all(
            isinstance(x, str) and len(x) <= 200 for x in v.values()):
        raise BadMessage("bad_message", "device_check.gamepad must be null or {\"id\": text, \"mapping\": text} "
                                        "(at most 200 characters each)")
    return dict(v)


#: message type -> its numeric fields, and its other fields with their checks.
LATENCY_SPECS = {"ping": (PING_FIELDS, {}),
                 "device_check": (CHECK_FIGURES, {"input": lambda v: v if v in DEVICES else _bad_device(v),
                                                  "gamepad": _device}),
                 "latency": (LATENCY_FIELDS, {})}


def _bad_device(v):
    raise BadMessage("bad_message", f"device_check.input must be one of {list(DEVICES)}, found {v!r}"[:200])


def _latency_message(text: str, obj: dict, kind: str) -> ClientMessage:
    """``ping``, ``device_check`` or ``latency``: small, their own fields only, each bounded."""
    if len(text) > LATENCY_MAX_BYTES:
        raise BadMessage("too_large", f"a {kind} message may have at most {LATENCY_MAX_BYTES} characters, "
                                      f"found {len(text)}")
    numbers, others = LATENCY_SPECS[kind]
    extra = sorted(set(obj) - set(numbers) - set(others) - {"type"})
    if extra:
        raise BadMessage("bad_message", f"{kind} takes only {', '.join(map(repr, [*numbers, *others]))}; found "
                                        f"{', '.join(map(repr, extra))}"[:300])
    data = {k: _bounded(obj.get(k), f"{kind}.{k}", lo, hi, integer) for k, (lo, hi, integer) in numbers.items()}
    data.update({k: check(obj.get(k)) for k, check in others.items()})
    return ClientMessage(kind, data=data)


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


# -- server messages -----------------------------------------------------------------------------
def hello(pid: int, role: str, study: dict, order: list, task: dict, progress: dict) -> str:
    """``hello``: the participant, the study's feedback settings, the condition order and task."""
    return dumps({"type": "hello", "protocol": PROTOCOL_VERSION, "participant": pid, "role": role, "study": study,
                  "order": order, "task": task, "progress": progress})


def trial(trial: dict) -> str:
    """``trial``: an announced trial (its stored id, index, condition, x0, length, countdown)."""
    return dumps({"type": "trial", "trial": trial})


def state(k: int, t: float, row, stale: bool, ack: tuple, last: bool) -> bytes:
    """The 30 Hz ``state`` frame of tick ``k`` (``row``: its :class:`core.batch.TickRow`; ``x``
    is the state after the step, ``x_next``); ``ack``: ``(seq, echo, held)`` of the applied input."""
    seq, echo, held = ack
    return dumps_state({"type": "state", "k": k, "t": round(t, 5), "x": row.x_next, "u": row.u, "u_h": row.u_h,
                        "u_a": row.u_a, "theta": row.theta, "mode": row.mode, "stale": stale, "seq": seq,
                        "echo": echo, "held": held, "last": last})


def trial_end(trial: dict, metrics: dict, progress: dict) -> str:
    """``trial_end``: the committed trial with its metrics and the participant's progress."""
    return dumps({"type": "trial_end", "trial": {**trial, **metrics, "progress": progress}})


def questionnaire(description: dict) -> str:
    return dumps({"type": "questionnaire", "questionnaire": description})


def done(progress: dict, completion: dict | None = None) -> str:
    """``done``, with the completion code or redirect when the participant gets one."""
    msg = {"type": "done", "progress": progress}
    if completion is not None:
        msg["completion"] = completion
    return dumps(msg)


def pong(data: dict) -> str:
    return dumps({"type": "pong", **data})


def check(requirements: dict, attempt: int, attempts: int) -> str:
    """``check``: what the page measures against, and which attempt this is."""
    return dumps({"type": "check", "check": {"requirements": requirements, "attempt": attempt, "attempts": attempts}})


def check_result(passed: bool, attempt: int, retries_left: int, reasons: list[dict]) -> str:
    return dumps({"type": "check_result", "result": {"passed": passed, "attempt": attempt,
                                                     "retries_left": retries_left, "reasons": reasons}})


def screened_out(reasons: list[dict], completion: dict | None) -> str:
    return dumps({"type": "screened_out", "screened_out": {"reasons": reasons, "completion": completion}})

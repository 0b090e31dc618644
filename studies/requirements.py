"""The device and connection check of a protocol (docs/latency.md, docs/studies.md): its limits
(``[requirements]``), the rule that judges a participant's measured figures, and what a
participant who fails it gets (``[screened_out]``: a completion code or redirect of its own).

A participant's page measures (the input device, a centred-stick drift test, the round trip
of ~3 s of pings, its frame rate, its window) after consent and before anything is scored; the
server judges the figures here (:meth:`Requirements.judge`), one rule for every reader. A
participant who fails ``retries + 1`` times is *screened out*: no trial runs for them, and only
the reasons and the figures are stored. Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

from .pages import Completion, Panel, PagesError, _completion, _table

INPUTS = ("gamepad", "any")
REQUIREMENT_KEYS = ("input", "max_rtt_ms", "min_fps", "min_width", "min_height", "max_drift", "retries")
#: The figures a page reports (the ``device_check`` message; docs/protocol.md) and their bounds.
FIGURES = {
    "rtt_ms_median": (0.0, 60_000.0), "rtt_ms_p95": (0.0, 60_000.0), "pings": (0, 1000),
    "fps": (0.0, 1000.0), "width": (0, 100_000), "height": (0, 100_000), "drift": (0.0, 2.0),
}


@dataclass(frozen=True)
class Reason:
    """Why a check failed: a stable ``code``, the figure measured, the limit, and a sentence."""

    code: str
    measured: Any
    limit: Any
    message: str


@dataclass(frozen=True)
class Requirements:
    """What a participant's setup must meet before the first trial (``[requirements]``).

    ``input``: ``gamepad`` (a gamepad must be connected) or ``any`` (the keyboard will do);
    ``max_rtt_ms``: the round trip's 95th percentile over the pings, ms; ``min_fps``: the page's
    frame rate (median frame interval), Hz; ``min_width`` / ``min_height``: the window, CSS px;
    ``max_drift``: how far a gamepad's resting left stick may sit from its centre (raw axes,
    the page ignores 0.12); ``retries``: checks after the first before the participant is
    screened out.
    """

    input: str = "any"
    max_rtt_ms: float = 150.0
    min_fps: float = 50.0
    min_width: int = 800
    min_height: int = 600
    max_drift: float = 0.15
    retries: int = 2

    @property
    def attempts(self) -> int:
        return self.retries + 1

    def to_dict(self) -> dict:
        return asdict(self)

    def judge(self, figures: Mapping[str, Any]) -> list[Reason]:
        """The reasons ``figures`` (a ``device_check``: ``input``, the :data:`FIGURES`) fail; [] = passed.

        A figure the page could not measure (None) fails the limit it is needed for: the check
        cannot show that the setup meets it.
        """
        out: list[Reason] = []
        device = figures.get("input")
        if self.input == "gamepad" and device != "gamepad":
            out.append(Reason("no_gamepad", device, "gamepad",
                              f"no gamepad connected (found {device or 'nothing'}); this study needs a gamepad"))
        rtt = figures.get("rtt_ms_p95")
        if rtt is None or rtt > self.max_rtt_ms:
            out.append(Reason("rtt_high", rtt, self.max_rtt_ms, "the round trip to the server could not be measured"
                              if rtt is None else f"round trip {rtt:.0f} ms (95th percentile of "
                              f"{figures.get('pings')} pings), above the study's limit of {self.max_rtt_ms:g} ms"))
        fps = figures.get("fps")
        if fps is None or fps < self.min_fps:
            out.append(Reason("fps_low", fps, self.min_fps, "the page's frame rate could not be measured"
                              if fps is None else f"the page draws {fps:.0f} frames a second, below the study's "
                              f"minimum of {self.min_fps:g}"))
        w, h = figures.get("width"), figures.get("height")
        if w is None or h is None or w < self.min_width or h < self.min_height:
            out.append(Reason("window_small", [w, h], [self.min_width, self.min_height],
                              f"the window is {w} x {h} px, smaller than the study's {self.min_width} x "
                              f"{self.min_height}"))
        drift = figures.get("drift")
        if device == "gamepad" and drift is not None and drift > self.max_drift:
            out.append(Reason("stick_drift", drift, self.max_drift,
                              f"the left stick rests {drift:.2f} from its centre when released (at most "
                              f"{self.max_drift:g}): it would steer by itself"))
        return out


@dataclass(frozen=True)
class Check:
    """The check is the participant's next step (:meth:`server.session.protocol.ParticipantProtocol.next_step`):
    ``attempt`` (1-based) of ``requirements.attempts``."""

    requirements: Requirements
    attempt: int = 1


@dataclass(frozen=True)
class ScreenedOut:
    """The participant was screened out: the reasons of their last check, the end screen's completion."""

    reasons: list = field(default_factory=list)


def _number(d: Mapping, key: str, where: str, lo: float, hi: float, integer: bool = False):
    v = d[key]
    ok = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok or not math.isfinite(v) or not lo <= v <= hi:
        kind = "an integer" if integer else "a number"
        raise PagesError(f"{where}: {key} must be {kind} in [{lo:g}, {hi:g}], found {v!r}")
    return v if integer else float(v)


def parse_requirements(d: Any, where: str) -> Requirements:
    """``[requirements]`` as :class:`Requirements`; unknown keys and bad values are errors naming them."""
    d = _table(d, where)
    bad = sorted(set(d) - set(REQUIREMENT_KEYS))
    if bad:
        raise PagesError(f"{where}: unknown key(s) {bad}; known keys: {sorted(REQUIREMENT_KEYS)}")
    base = Requirements()
    full = {k: d.get(k, getattr(base, k)) for k in REQUIREMENT_KEYS}
    if full["input"] not in INPUTS:
        raise PagesError(f"{where}: input must be one of {list(INPUTS)}, found {full['input']!r}"[:300])
    return Requirements(
        input=full["input"], max_rtt_ms=_number(full, "max_rtt_ms", where, 1.0, 10_000.0),
        min_fps=_number(full, "min_fps", where, 0.0, 240.0),
        min_width=_number(full, "min_width", where, 0, 10_000, integer=True),
        min_height=_number(full, "min_height", where, 0, 10_000, integer=True),
        max_drift=_number(full, "max_drift", where, 0.0, 1.0), retries=_number(full, "retries", where, 0, 5, True))


def parse(d: Mapping, panel: Panel, source: str) -> tuple[Requirements | None, Completion]:
    """The protocol's ``[requirements]`` (None: no check) and ``[screened_out]`` (the keys of
    ``[completion]``: code, redirect with ``{PARAM}`` of ``[panel]``, redirect_after, text)."""
    req = parse_requirements(d["requirements"], f"{source}: [requirements]") if "requirements" in d else None
    out = _completion(_table(d.get("screened_out", {}), f"{source}: [screened_out]"), panel,
                      f"{source}: [screened_out]")
    if out != Completion() and req is None:
        raise PagesError(f"{source}: [screened_out] needs a [requirements] table (nobody is screened out without one)")
    return req, out


def to_dict(req: Requirements | None, screened_out: Completion) -> dict:
    """The stored keys (only those set)."""
    d: dict = {}
    if req is not None:
        d["requirements"] = req.to_dict()
    if screened_out != Completion():
        d["screened_out"] = {k: getattr(screened_out, k) for k in ("code", "redirect", "redirect_after", "text")}
    return d

"""A study protocol as data: a validated TOML file -> a frozen :class:`Protocol`.

``load("paper")`` reads ``studies/paper.toml`` (the paper's study, the default);
``load(path)`` any other file; ``Protocol.from_dict`` the stored JSON form
(:meth:`Protocol.to_dict`) or a TOML document; :meth:`Protocol.with_overrides` applies the
overrides of ``POST /api/studies``. Unknown keys (also in nested tables) and invalid values
are errors naming them. Reference: docs/studies.md.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from records import protocol_spellings as spellings

from . import conditions as registry
from . import pages as study_pages
from . import requirements as study_requirements
from . import texts
from .pages import Completion, Pages
from .requirements import Requirements

STUDIES_DIR = Path(__file__).resolve().parent
ORDERINGS = ("blocked-random", "balanced", "interleaved")
DEFAULT_PROTOCOL = "paper"

TOP_KEYS = ("name", "description", "conditions", "condition_params", "trials_per_condition",
            "practice_trials", "trial_steps", "countdown", "feedback", "ordering",
            "same_x0_across_conditions", "expert_trials", "abandon_after", "invert_x", "keyboard_levelling",
            "target_participants", "consent", "panel", "completion", "questionnaires", "requirements", "screened_out")
#: The study pages' keys (:mod:`studies.pages`), kept out of the scalar keys.
PAGE_KEYS = ("consent", "panel", "completion", "questionnaires")
#: The device and connection check's keys (:mod:`studies.requirements`).
CHECK_KEYS = ("requirements", "screened_out")
FEEDBACK_KEYS = ("show_outcome", "show_j_ratio")
#: Earlier releases' spellings, refused with today's name in the message (stored protocols
#: were rewritten once: records.protocol_spellings, schema version 9).
RENAMED = {**spellings.RENAMED_KEYS,
           **{old: f"condition_params.{c}.{k}" for old, (c, k) in spellings.MOVED_PARAMS.items()}}


class ProtocolError(ValueError):
    """A protocol file or override that cannot be used; the message names the key (and, for a
    file that is not valid TOML, ``line`` and ``column``)."""

    def __init__(self, message: str, line: int | None = None, column: int | None = None) -> None:
        super().__init__(message)
        self.line, self.column = line, column


@dataclass(frozen=True)
class Feedback:
    """What a participant sees after a trial."""

    show_outcome: bool = True
    show_j_ratio: bool = False


@dataclass(frozen=True)
class ConditionSetting:
    """A condition of this protocol (one of :mod:`studies.conditions`) and its arbiter parameters,
    with their defaults (validated by the condition's ``params`` rule)."""

    name: str
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True)
class Protocol:
    name: str
    conditions: tuple[ConditionSetting, ...]
    description: str = ""
    trials_per_condition: int = 10
    practice_trials: int = 0
    trial_steps: int = 300
    countdown: float = 3.0
    feedback: Feedback = Feedback()
    ordering: str = "blocked-random"
    same_x0_across_conditions: bool = False
    expert_trials: int = 10
    abandon_after: float = 3600.0  # s enrolled without ever connecting -> abandoned
    invert_x: bool = False  # True: stick right = +u_x (raw torque, the craft moves left)
    target_participants: int = 0  # novices the study aims for (0: not set): progress panel, preflight
    keyboard_levelling: bool = True  # a released keyboard's torque levels the craft (docs/participant.md)
    pages: Pages = Pages()  # consent, panel IDs, completion, questionnaires (studies.pages)
    requirements: Requirements | None = None  # the device and connection check (None: none)
    screened_out: Completion = Completion()  # what a participant who fails the check gets

    @property
    def condition_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.conditions)

    def condition(self, name: str) -> ConditionSetting:
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(f"condition {name!r} is not in this protocol; it has {list(self.condition_names)}")

    def to_dict(self) -> dict:
        """The stored JSON form (``conditions`` a list of names, parameters beside)."""
        return {"name": self.name, "description": self.description,
                "conditions": list(self.condition_names),
                "condition_params": {c.name: dict(c.params) for c in self.conditions},
                "trials_per_condition": self.trials_per_condition, "practice_trials": self.practice_trials,
                "trial_steps": self.trial_steps, "countdown": self.countdown,
                "feedback": {"show_outcome": self.feedback.show_outcome,
                             "show_j_ratio": self.feedback.show_j_ratio},
                "ordering": self.ordering, "same_x0_across_conditions": self.same_x0_across_conditions,
                "expert_trials": self.expert_trials, "abandon_after": self.abandon_after,
                "invert_x": self.invert_x, "keyboard_levelling": self.keyboard_levelling,
                "target_participants": self.target_participants, **self.pages.to_dict(),
                **study_requirements.to_dict(self.requirements, self.screened_out)}

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "protocol") -> "Protocol":
        return _parse(data, source)

    def with_overrides(self, overrides: Mapping | None, source: str = "overrides") -> "Protocol":
        """A new protocol: this one with ``overrides`` (same keys as the file; ``feedback``
        merged key by key; ``conditions`` as a list of names keeps their parameters here)."""
        if not overrides:
            return self
        if not isinstance(overrides, Mapping):
            raise ProtocolError(f"{source}: must be an object of protocol keys, found {type(overrides).__name__}")
        base = self.to_dict()
        ov = dict(overrides)
        if "feedback" in ov:
            fb = ov.pop("feedback")
            if not isinstance(fb, Mapping):
                raise ProtocolError(f"{source}: feedback must be a table, found {fb!r}")
            base["feedback"] = {**base["feedback"], **fb}
        if "condition_params" in ov:
            cp = ov.pop("condition_params")
            if not isinstance(cp, Mapping):
                raise ProtocolError(f"{source}: condition_params must be a table, found {cp!r}")
            base["condition_params"] = {**base["condition_params"], **cp}
        if isinstance(ov.get("conditions"), Mapping):  # table form replaces parameters too
            base.pop("condition_params")
        base.update(ov)
        if isinstance(base["conditions"], list) and "condition_params" in base:
            keep = [c for c in base["conditions"] if isinstance(c, str)]
            base["condition_params"] = {k: v for k, v in base["condition_params"].items() if k in keep}
        return _parse(base, source)


def _unknown(d: Mapping, known, where: str, renamed: Mapping = MappingProxyType({})) -> None:
    bad = sorted(set(d) - set(known))
    if bad:
        was = [f"{k!r} is {renamed[k]!r} now" for k in bad if k in renamed]
        hint = f" ({'; '.join(was)})" if was else ""
        raise ProtocolError(f"{where}: unknown key(s) {bad}{hint}; known keys: {sorted(known)}")


def _int(d: Mapping, key: str, where: str, lo: int) -> int:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ProtocolError(f"{where}: {key} must be an integer >= {lo}, found {v!r}")
    return v


def _bool(d: Mapping, key: str, where: str) -> bool:
    v = d[key]
    if not isinstance(v, bool):
        raise ProtocolError(f"{where}: {key} must be true or false, found {v!r}")
    return v


def _num(d: Mapping, key: str, where: str, lo: float, hi: float) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        raise ProtocolError(f"{where}: {key} must be a number in [{lo:g}, {hi:g}], found {v!r}")
    return float(v)


def _condition(name: str, params: Any, where: str) -> ConditionSetting:
    w = f"{where}: [conditions.{name}]"
    known = registry.names()
    if name not in known:
        raise ProtocolError(f"{where}: unknown condition {name!r}; choose from {list(known)}")
    if not isinstance(params, Mapping):
        raise ProtocolError(f"{w} must be a table of arbiter parameters, found {params!r}")
    try:
        params = registry.get(name).params(dict(params))
    except ValueError as exc:
        raise ProtocolError(f"{w}: {exc}") from None
    return ConditionSetting(name, MappingProxyType(params))


def _conditions(raw: Any, params: Mapping, where: str) -> tuple[ConditionSetting, ...]:
    if isinstance(raw, Mapping):
        items = list(raw.items())
    elif isinstance(raw, (list, tuple)):
        if not all(isinstance(c, str) for c in raw):
            raise ProtocolError(f"{where}: conditions must be names or tables, found {raw!r}")
        items = [(c, params.get(c, {})) for c in raw]
    else:
        raise ProtocolError(f"{where}: conditions must be a table ([conditions.NAME]) or a list of names, "
                            f"found {raw!r}")
    if not items:
        raise ProtocolError(f"{where}: conditions must name at least one of {list(registry.names())}")
    names = [n for n, _ in items]
    if len(set(names)) != len(names):
        raise ProtocolError(f"{where}: conditions must be distinct, found {names}")
    extra = sorted(set(params) - set(names))
    if extra:
        raise ProtocolError(f"{where}: condition_params for condition(s) {extra} not in conditions {names}")
    return tuple(_condition(n, p, where) for n, p in items)


def _parse(data: Mapping, source: str) -> Protocol:
    if not isinstance(data, Mapping):
        raise ProtocolError(f"{source}: a protocol must be a table of keys, found {type(data).__name__}")
    d = dict(data)
    _unknown(d, TOP_KEYS, source, RENAMED)
    defaults = Protocol(name="", conditions=())
    if "conditions" not in d:
        raise ProtocolError(f"{source}: conditions missing; add [conditions.manual], [conditions.mda], ...")
    name = d.get("name", source)
    if not isinstance(name, str) or not name:
        raise ProtocolError(f"{source}: name must be a non-empty string, found {name!r}")
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise ProtocolError(f"{source}: description must be a string, found {desc!r}")
    cparams = d.get("condition_params", {})
    if not isinstance(cparams, Mapping):
        raise ProtocolError(f"{source}: condition_params must be a table, found {cparams!r}")
    conds = _conditions(d["conditions"], cparams, source)
    full = {k: d.get(k, getattr(defaults, k)) for k in TOP_KEYS
            if k not in ("name", "description", "conditions", "condition_params", "feedback", *PAGE_KEYS,
                         *CHECK_KEYS)}
    fb = d.get("feedback", {})
    if not isinstance(fb, Mapping):
        raise ProtocolError(f"{source}: feedback must be a table, found {fb!r}")
    _unknown(fb, FEEDBACK_KEYS, f"{source}: [feedback]")
    fbd = {k: fb.get(k, getattr(defaults.feedback, k)) for k in FEEDBACK_KEYS}
    feedback = Feedback(**{k: _bool(fbd, k, f"{source}: [feedback]") for k in FEEDBACK_KEYS})
    try:
        pages = study_pages.parse(d, source)
        texts.check(pages, source, desc)
        req, screened_out = study_requirements.parse(d, pages.panel, source)
    except (study_pages.PagesError, texts.TextError) as exc:
        raise ProtocolError(str(exc)) from None
    if full["ordering"] not in ORDERINGS:
        was = spellings.RENAMED_ORDERINGS.get(full["ordering"])
        raise ProtocolError(f"{source}: ordering must be one of {list(ORDERINGS)}, found {full['ordering']!r}"
                            + (f" (it is {was!r} now)" if was else ""))
    return Protocol(
        name=name, description=desc, conditions=conds,
        trials_per_condition=_int(full, "trials_per_condition", source, 1),
        practice_trials=_int(full, "practice_trials", source, 0),
        trial_steps=_int(full, "trial_steps", source, 1),
        countdown=_num(full, "countdown", source, 0.0, 30.0),
        feedback=feedback, ordering=full["ordering"],
        same_x0_across_conditions=_bool(full, "same_x0_across_conditions", source),
        expert_trials=_int(full, "expert_trials", source, 1),
        abandon_after=_num(full, "abandon_after", source, 0.0, 1e9),
        invert_x=_bool(full, "invert_x", source), keyboard_levelling=_bool(full, "keyboard_levelling", source),
        pages=pages, target_participants=_int(full, "target_participants", source, 0), requirements=req,
        screened_out=screened_out,
    )


def available(directory: Path | None = None) -> list[str]:
    """Names of the protocol files in ``directory`` (default: those shipped in ``studies/``)."""
    return sorted(p.stem for p in (directory or STUDIES_DIR).glob("*.toml"))


def load(name_or_path: str | Path = DEFAULT_PROTOCOL, directory: Path | None = None) -> Protocol:
    """A protocol by name (``"paper"``: ``directory``/paper.toml, default the shipped ones) or a
    TOML file by path."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        names = available(directory)
        if not isinstance(name_or_path, str) or "/" in name_or_path or name_or_path not in names:
            raise ProtocolError(f"unknown protocol {str(name_or_path)!r}; protocols: {names} "
                                "(or give the path of a .toml file)")
        p = (directory or STUDIES_DIR) / f"{name_or_path}.toml"
    if not p.is_file():
        raise ProtocolError(f"protocol file {p} not found")
    try:
        text = p.read_text()
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        at = re.search(r"line (\d+), column (\d+)", str(exc))
        line, col = map(int, at.groups()) if at else (text.count("\n") + 1, len(text.rsplit("\n", 1)[-1]) + 1)
        raise ProtocolError(f"{p.name}: not valid TOML: {exc}", line, col) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{p.name}: cannot be read: {exc}") from None
    return _parse(data, p.name)


def listing(directory: Path | None = None) -> list[dict]:
    """Every protocol file of ``directory``: its stored form with ``file`` (its name), or, for a
    file that cannot be used, ``{"file", "error", "line", "column"}``; one bad file spoils no other."""
    out = []
    for name in available(directory):
        try:
            out.append({"file": name, **load(name, directory).to_dict()})
        except ProtocolError as exc:
            out.append({"file": name, "error": str(exc), "line": exc.line, "column": exc.column})
    return out


def coerce(protocol: "Protocol | Mapping") -> Protocol:
    """A :class:`Protocol` from itself or its stored dict form."""
    if not isinstance(protocol, Protocol) and "keyboard_levelling" not in protocol:
        protocol = {**protocol, "keyboard_levelling": False}  # stored before the key: its keys flew unlevelled
    return protocol if isinstance(protocol, Protocol) else _parse(protocol, "stored protocol")

"""The study pages of a protocol (docs/studies.md, *Running a study online*): the consent page,
the panel's URL parameters, the completion code or redirect, and the questionnaires.

Parsed and validated from the protocol's ``[consent]``, ``[panel]``, ``[completion]`` and
``[[questionnaires]]`` tables (:mod:`studies.protocol` calls :func:`parse`); unknown keys and
bad values are errors naming them. Pure: no I/O.
"""

from __future__ import annotations

import hashlib
import math
import re
import string
from dataclasses import dataclass, field
from typing import Any, Mapping

#: NASA-TLX (raw): the six subscales, 0-100 in steps of 5, with the standard anchors
#: (Hart & Staveland 1988; Performance runs from "Perfect" to "Failure").
NASA_TLX = (
    ("mental", "Mental demand", "How mentally demanding was the task?", "Very low", "Very high"),
    ("physical", "Physical demand", "How physically demanding was the task?", "Very low", "Very high"),
    ("temporal", "Temporal demand", "How hurried or rushed was the pace of the task?", "Very low", "Very high"),
    ("performance", "Performance", "How successful were you in accomplishing what you were asked to do?",
     "Perfect", "Failure"),
    ("effort", "Effort", "How hard did you have to work to accomplish your level of performance?",
     "Very low", "Very high"),
    ("frustration", "Frustration", "How insecure, discouraged, irritated, stressed and annoyed were you?",
     "Very low", "Very high"),
)
TLX_ITEMS = tuple(i[0] for i in NASA_TLX)
PRESETS = ("nasa-tlx",)
ITEM_TYPES = ("slider", "likert", "text")
AFTER = ("block", "end")
MAX_TEXT = 2000  # characters a free-text item may allow at most
MAX_PAGE_TEXT = 20_000
ID = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
PARAM = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,39}$")

CONSENT_KEYS = ("title", "text", "checkbox", "agree", "decline", "declined_text")
PANEL_KEYS = ("params", "id_param")
COMPLETION_KEYS = ("code", "redirect", "redirect_after", "text")
QUESTIONNAIRE_KEYS = ("id", "after", "title", "preset", "items")
ITEM_KEYS = ("id", "type", "text", "label", "low", "high", "points", "max_length", "required")


class PagesError(ValueError):
    pass


@dataclass(frozen=True)
class Consent:
    text: str
    checkbox: str
    title: str = "Information and consent"
    agree: str = "Start the study"
    decline: str = "I do not want to take part"
    declined_text: str = "You declined to take part. Nothing about you has been recorded. You can close this tab."

    @property
    def digest(self) -> str:
        """SHA-256 of what the participant agreed to (title, text, checkbox), stored with the consent."""
        return hashlib.sha256("\x1f".join((self.title, self.text, self.checkbox)).encode()).hexdigest()


@dataclass(frozen=True)
class Panel:
    params: tuple[str, ...] = ()
    id_param: str | None = None


@dataclass(frozen=True)
class Completion:
    code: str = ""
    redirect: str = ""  # a URL template: {PARAM} is replaced by the panel's value, URL-encoded
    redirect_after: float = 5.0
    text: str = ""

    def for_participant(self, panel: Mapping[str, str] | None) -> dict | None:
        """What the end screen shows: the code, the redirect with the participant's values."""
        if not (self.code or self.redirect or self.text):
            return None
        from urllib.parse import quote

        values = {k: quote(str(v), safe="") for k, v in (panel or {}).items()}
        redirect = string.Formatter().vformat(self.redirect, (), _Missing(values)) if self.redirect else None
        return {"code": self.code or None, "redirect": redirect, "redirect_after": self.redirect_after,
                "text": self.text or None}


class _Missing(dict):
    def __missing__(self, key: str) -> str:
        return ""  # a parameter the visit did not carry


@dataclass(frozen=True)
class Item:
    id: str
    type: str
    text: str
    label: str = ""
    low: str = ""
    high: str = ""
    points: int = 7
    max_length: int = 500
    required: bool = True

    def to_dict(self) -> dict:
        d = {"id": self.id, "type": self.type, "text": self.text, "required": self.required}
        if self.label:
            d["label"] = self.label
        if self.type in ("slider", "likert"):
            d |= {"low": self.low, "high": self.high}
        if self.type == "likert":
            d["points"] = self.points
        if self.type == "text":
            d["max_length"] = self.max_length
        return d

    def check(self, value: Any) -> tuple[float | None, str | None]:
        """A submitted answer as (value, text) to store; ValueError says what was expected."""
        if value is None:
            if self.required:
                raise ValueError(f"item {self.id!r} must be answered")
            return None, None
        if self.type == "text":
            if not isinstance(value, str) or len(value) > self.max_length:
                raise ValueError(f"item {self.id!r} takes text of at most {self.max_length} characters")
            if self.required and not value.strip():
                raise ValueError(f"item {self.id!r} must be answered")
            return None, value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"item {self.id!r} takes a number")
        if self.type == "slider" and not (0 <= value <= 100):
            raise ValueError(f"item {self.id!r} takes a number from 0 to 100, found {value!r}")
        if self.type == "likert" and (value != int(value) or not 1 <= value <= self.points):
            raise ValueError(f"item {self.id!r} takes a whole number from 1 to {self.points}, found {value!r}")
        return float(value), None


@dataclass(frozen=True)
class Questionnaire:
    id: str
    after: str
    items: tuple[Item, ...]
    title: str = ""
    preset: str | None = None

    def to_dict(self) -> dict:
        """The stored (and TOML) form: a preset stays a preset."""
        d = {"id": self.id, "after": self.after}
        if self.title:
            d["title"] = self.title
        if self.preset:
            d["preset"] = self.preset
        else:
            d["items"] = [i.to_dict() for i in self.items]
        return d

    def describe(self) -> dict:
        """What the participant page gets (the ``questionnaire`` message): every item spelled out."""
        return {"id": self.id, "title": self.title or _DEFAULT_TITLES.get(self.preset, "A few questions"),
                "preset": self.preset, "items": [i.to_dict() for i in self.items]}


_DEFAULT_TITLES = {"nasa-tlx": "How was this block?"}


@dataclass(frozen=True)
class Pages:
    consent: Consent | None = None
    panel: Panel = Panel()
    completion: Completion = Completion()
    questionnaires: tuple[Questionnaire, ...] = field(default=())

    def after(self, when: str) -> tuple[Questionnaire, ...]:
        return tuple(q for q in self.questionnaires if q.after == when)

    def to_dict(self) -> dict:
        """The protocol's stored keys of these pages (only those set)."""
        d: dict = {}
        if self.consent is not None:
            c = self.consent
            d["consent"] = {k: getattr(c, k) for k in CONSENT_KEYS}
        if self.panel != Panel():
            d["panel"] = {"params": list(self.panel.params), **({"id_param": self.panel.id_param}
                                                                 if self.panel.id_param else {})}
        if self.completion != Completion():
            d["completion"] = {k: getattr(self.completion, k) for k in COMPLETION_KEYS}
        if self.questionnaires:
            d["questionnaires"] = [q.to_dict() for q in self.questionnaires]
        return d


# -- parsing ---------------------------------------------------------------------------------------

def _unknown(d: Mapping, known, where: str) -> None:
    bad = sorted(set(d) - set(known))
    if bad:
        raise PagesError(f"{where}: unknown key(s) {bad}; known keys: {sorted(known)}")


def _table(v: Any, where: str) -> Mapping:
    if not isinstance(v, Mapping):
        raise PagesError(f"{where} must be a table, found {v!r}"[:300])
    return v


def _text(d: Mapping, key: str, where: str, default: str | None = None, limit: int = MAX_PAGE_TEXT) -> str:
    if key not in d:
        if default is None:
            raise PagesError(f"{where}: {key} missing")
        return default
    v = d[key]
    if not isinstance(v, str) or len(v) > limit:
        raise PagesError(f"{where}: {key} must be a string of at most {limit} characters, found {v!r}"[:300])
    return v


def _consent(d: Mapping, where: str) -> Consent:
    _unknown(d, CONSENT_KEYS, where)
    defaults = Consent(text="", checkbox="")
    kw = {k: _text(d, k, where, None if k in ("text", "checkbox") else getattr(defaults, k)) for k in CONSENT_KEYS}
    if not kw["text"].strip() or not kw["checkbox"].strip():
        raise PagesError(f"{where}: text and checkbox must not be empty")
    return Consent(**kw)


def _panel(d: Mapping, where: str) -> Panel:
    _unknown(d, PANEL_KEYS, where)
    params = d.get("params", [])
    if not isinstance(params, list) or not all(isinstance(p, str) and PARAM.match(p) for p in params) \
            or len(params) > 10 or len(set(params)) != len(params):
        raise PagesError(f"{where}: params must be a list of at most 10 distinct URL parameter names "
                         f"(letters, digits, _), found {params!r}"[:300])
    id_param = d.get("id_param")
    if id_param is not None and id_param not in params:
        raise PagesError(f"{where}: id_param {id_param!r} must be one of params {params}")
    return Panel(tuple(params), id_param)


def _completion(d: Mapping, panel: Panel, where: str) -> Completion:
    _unknown(d, COMPLETION_KEYS, where)
    code = _text(d, "code", where, "", 100)
    redirect = _text(d, "redirect", where, "", 2000)
    text = _text(d, "text", where, "", 2000)
    after = d.get("redirect_after", 5.0)
    if isinstance(after, bool) or not isinstance(after, (int, float)) or not 0 <= after <= 60:
        raise PagesError(f"{where}: redirect_after must be a number of seconds in [0, 60], found {after!r}")
    if redirect:
        if not redirect.startswith(("https://", "http://")):
            raise PagesError(f"{where}: redirect must be an http(s) URL, found {redirect!r}"[:300])
        try:
            names = [f for _, f, _, _ in string.Formatter().parse(redirect) if f is not None]
        except ValueError as exc:
            raise PagesError(f"{where}: redirect is not a valid template ({exc})") from None
        bad = sorted(set(names) - set(panel.params))
        if bad:
            raise PagesError(f"{where}: redirect names {bad}, which are not [panel] params {list(panel.params)}")
    return Completion(code, redirect, float(after), text)


def _id(d: Mapping, where: str) -> str:
    v = d.get("id")
    if not isinstance(v, str) or not ID.match(v):
        raise PagesError(f"{where}: id must be a short lower-case name (a-z, 0-9, _), found {v!r}"[:300])
    return v


def _item(d: Any, where: str) -> Item:
    d = _table(d, where)
    _unknown(d, ITEM_KEYS, where)
    iid = _id(d, where)
    where = f"{where} {iid!r}"
    kind = d.get("type")
    if kind not in ITEM_TYPES:
        raise PagesError(f"{where}: type must be one of {list(ITEM_TYPES)}, found {kind!r}"[:300])
    points, max_length = d.get("points", 7), d.get("max_length", 500)
    if kind == "likert" and (isinstance(points, bool) or not isinstance(points, int) or not 2 <= points <= 11):
        raise PagesError(f"{where}: points must be an integer from 2 to 11, found {points!r}")
    if kind == "text" and (isinstance(max_length, bool) or not isinstance(max_length, int)
                           or not 1 <= max_length <= MAX_TEXT):
        raise PagesError(f"{where}: max_length must be an integer from 1 to {MAX_TEXT}, found {max_length!r}")
    required = d.get("required", kind != "text")
    if not isinstance(required, bool):
        raise PagesError(f"{where}: required must be true or false, found {required!r}")
    return Item(iid, kind, _text(d, "text", where, None, 1000), _text(d, "label", where, "", 100),
                _text(d, "low", where, "", 100), _text(d, "high", where, "", 100), points, max_length, required)


def _tlx() -> tuple[Item, ...]:
    return tuple(Item(i, "slider", text, label=label, low=low, high=high) for i, label, text, low, high in NASA_TLX)


def _questionnaire(d: Any, where: str) -> Questionnaire:
    d = _table(d, where)
    _unknown(d, QUESTIONNAIRE_KEYS, where)
    qid = _id(d, where)
    where = f"{where} {qid!r}"
    after = d.get("after", "block")
    if after not in AFTER:
        raise PagesError(f"{where}: after must be one of {list(AFTER)}, found {after!r}"[:300])
    preset = d.get("preset")
    if preset is not None:
        if preset not in PRESETS:
            raise PagesError(f"{where}: preset must be one of {list(PRESETS)}, found {preset!r}"[:300])
        if "items" in d:
            raise PagesError(f"{where}: give either preset or items, not both")
        items = _tlx()
    else:
        raw = d.get("items")
        if not isinstance(raw, list) or not 1 <= len(raw) <= 30:
            raise PagesError(f"{where}: items must be a list of 1 to 30 item tables (or give preset = \"nasa-tlx\")")
        items = tuple(_item(x, f"{where} item {n + 1}") for n, x in enumerate(raw))
        ids = [i.id for i in items]
        if len(set(ids)) != len(ids):
            raise PagesError(f"{where}: item ids must be distinct, found {ids}")
    return Questionnaire(qid, after, items, _text(d, "title", where, "", 200), preset)


def parse(d: Mapping, source: str) -> Pages:
    """The pages of protocol ``d`` (its keys consent, panel, completion, questionnaires)."""
    consent = _consent(_table(d["consent"], f"{source}: [consent]"), f"{source}: [consent]") \
        if "consent" in d else None
    panel = _panel(_table(d.get("panel", {}), f"{source}: [panel]"), f"{source}: [panel]")
    completion = _completion(_table(d.get("completion", {}), f"{source}: [completion]"), panel,
                             f"{source}: [completion]")
    raw = d.get("questionnaires", [])
    if not isinstance(raw, list) or len(raw) > 10:
        raise PagesError(f"{source}: questionnaires must be a list of at most 10 [[questionnaires]] tables")
    qs = tuple(_questionnaire(q, f"{source}: [[questionnaires]] {n + 1}") for n, q in enumerate(raw))
    ids = [q.id for q in qs]
    if len(set(ids)) != len(ids):
        raise PagesError(f"{source}: questionnaire ids must be distinct, found {ids}")
    return Pages(consent, panel, completion, qs)

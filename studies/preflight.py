"""Does a study check out before participants see it? ``check(protocol, study)`` -> problems, warnings.

A *problem* stops the public link from opening (``POST /api/studies/{id}/link`` answers 409
with them) until the study is made again from a fixed protocol; a *warning* is shown and
launching goes on. Each names the protocol key it concerns and says what to do:

* problems: a placeholder left in (``CHANGE-ME``, an ``example.org`` address) in the consent,
  the end screen or the redirect; a number in a text that disagrees with the plan ("33 short
  trials" in a study of 3: write ``{trials}``, :mod:`studies.texts`); a redirect that is not
  https (a loopback address is only a warning: a test); a consent page without contact details
  (an e-mail address, a web address or a phone number);
* warnings: no consent page; panel IDs without a completion code or redirect; panel parameters
  without ``id_param``; no ``target_participants`` or one the balanced orders cannot share
  equally; a duration in the text far from the estimate; the shipped simulated expert.

Pure: the texts are checked as participants see them (:func:`studies.texts.pages`).
"""

from __future__ import annotations

import math
import re
from urllib.parse import urlparse

from . import texts
from .protocol import Protocol

PLACEHOLDER = re.compile(r"change[-_ ]?me|\b[\w.+-]*@example\.(?:com|org|net)\b|\bexample\.(?:com|org|net)\b",
                         re.IGNORECASE)
EMAIL = re.compile(r"\b[\w.+-]+@[\w-]+(?:\.[\w-]+)+\b")
WEB = re.compile(r"\bhttps?://\S+|\bwww\.\S+", re.IGNORECASE)
PHONE = re.compile(r"\+?\d[\d ()/-]{6,}\d")
WORDS = {w: i for i, w in enumerate("zero one two three four five six seven eight nine ten eleven twelve".split())}
_N = r"(\d+|" + "|".join(WORDS) + r")"
TRIALS = re.compile(_N + r"\s+(?:[a-z-]+\s+){0,2}?(trials?|flights?|landings?)\b", re.IGNORECASE)
BLOCKS = re.compile(_N + r"\s+(?:[a-z-]+\s+)?blocks?\b", re.IGNORECASE)
MINUTES = re.compile(r"(\d+)(?:\s*(?:-|–|to)\s*(\d+))?\s*(?:min|minutes?)\b", re.IGNORECASE)
LOOPBACK = ("localhost", "127.0.0.1", "::1")


def _item(key: str, message: str) -> dict:
    return {"key": key, "message": message}


def _value(word: str) -> int:
    return int(word) if word.isdigit() else WORDS[word.lower()]


def _texts(protocol: Protocol) -> list[tuple[str, str]]:
    """(protocol key, text as participants see it) of every page text."""
    p = texts.pages(protocol)
    out = [("description", texts.description(protocol))]
    if p.consent is not None:
        out += [(f"consent.{k}", getattr(p.consent, k)) for k in ("title", "text", "checkbox", "declined_text")]
    out += [(f"completion.{k}", getattr(p.completion, k)) for k in ("code", "redirect", "text")]
    return [(k, t) for k, t in out if t]


def _numbers(key: str, text: str, n: dict, problems: list, warnings: list) -> None:
    per_block = n["trials_per_condition"]
    ok_trials = {n["trials"], n["all_trials"], n["practice_trials"], per_block}
    for m in TRIALS.finditer(text):
        if _value(m.group(1)) not in ok_trials:
            problems.append(_item(key, f"says {m.group(0)!r}, but the plan has {n['trials']} scored trials "
                                       f"({n['all_trials']} with {n['practice_trials']} practice, "
                                       f"{per_block} a block): write "
                                       "{trials}, {all_trials}, {practice_trials} or {trials_per_condition}, which "
                                       "are filled from the plan"))
    for m in BLOCKS.finditer(text):
        if _value(m.group(1)) != n["blocks"]:
            problems.append(_item(key, f"says {m.group(0)!r}, but the plan has {n['blocks']} blocks: write {{blocks}}"))
    for m in MINUTES.finditer(text):
        hi = int(m.group(2) or m.group(1))
        if not n["minutes"] / 2 <= hi <= 2 * n["minutes"]:
            warnings.append(_item(key, f"says {m.group(0)!r}, but the plan's estimate is about {n['minutes']} "
                                       "minutes: write {minutes}, or check with a pilot (the dashboard's preview)"))


def check(protocol: Protocol, study: dict | None = None) -> dict:
    """``{"problems": [...], "warnings": [...], "numbers": {...}, "texts": {...}}`` for ``protocol``
    (``study``: its stored row, for the expert model). Each item: ``{"key", "message"}``."""
    problems: list[dict] = []
    warnings: list[dict] = []
    n = texts.numbers(protocol)
    pages, shown = texts.pages(protocol), _texts(protocol)
    for key, text in shown:
        for m in sorted({m.group(0) for m in PLACEHOLDER.finditer(text)}):
            problems.append(_item(key, f"still holds the placeholder {m!r}: put in your own "
                                       f"{'completion code' if key.startswith('completion') else 'text or address'}"))
        if key != "completion.code" and (key != "description" or pages.consent is None):  # as shown
            _numbers(key, text, n, problems, warnings)
    c = pages.completion
    if c.redirect:
        url = urlparse(c.redirect)
        if url.scheme != "https":
            (warnings if url.hostname in LOOPBACK else problems).append(_item(
                "completion.redirect", f"is {url.scheme}://, not https://: the participant's browser would send "
                "their panel IDs unencrypted" + (" (a loopback address: only your own machine can follow it)"
                                                 if url.hostname in LOOPBACK else "; use the panel's https address")))
    if pages.consent is None:
        warnings.append(_item("consent", "no consent page: visitors of the public link start at once, without "
                                         "information about the study; add [consent] with text and checkbox"))
    elif not any(r.search(pages.consent.text) for r in (EMAIL, WEB, PHONE)):
        problems.append(_item("consent.text", "gives no contact details: add an e-mail address, a web address or a "
                                              "phone number for questions and requests to delete one's data"))
    panel = pages.panel
    if panel.params and not (c.code or c.redirect):
        warnings.append(_item("completion.code", "panel participants get no completion code or redirect, so the "
                                                 "panel cannot confirm who finished; add [completion] code"))
    if panel.params and not panel.id_param:
        warnings.append(_item("panel.id_param", "no id_param: a participant who opens the link again from another "
                                                "browser is enrolled again instead of resuming"))
    _target(protocol, warnings)
    if study is not None and ((study.get("expert") or {}).get("source") or {}).get("kind") == "simulated-expert":
        warnings.append(_item("expert", "the assisting expert is the shipped simulated expert's fit: record an "
                                        "expert's demonstrations and fit one (Fit expert model) if the study needs "
                                        "your expert"))
    consent = pages.consent
    return {"problems": problems, "warnings": warnings, "numbers": n, "texts": {
        "consent": None if consent is None else {k: getattr(consent, k) for k in
                                                 ("title", "text", "checkbox", "agree", "decline", "declined_text")},
        "completion": {"code": c.code or None, "redirect": c.redirect or None, "text": c.text or None}}}


def _target(protocol: Protocol, warnings: list) -> None:
    target = protocol.target_participants
    if target == 0:
        warnings.append(_item("target_participants", "not set: the progress panel cannot say how far the study is"))
    elif protocol.ordering == "balanced":
        orders = math.factorial(len(protocol.conditions))
        if target % orders:
            warnings.append(_item("target_participants", f"{target} is not a multiple of the {orders} block orders: "
                                                         f"{target % orders} of them will have one participant more"))


def refusal(result: dict) -> str:
    """The 409's sentence: why the public link stays closed."""
    items = "; ".join(f"{p['key']} {p['message']}" for p in result["problems"])
    return (f"the public link cannot open while the preflight finds {len(result['problems'])} problem"
            f"{'' if len(result['problems']) == 1 else 's'}: {items}. Fix the protocol and create the study again "
            "(GET /api/studies/{id}/preflight lists them)")

"""The conditions of a study, each defined once: :class:`Condition` and the registry.

A condition is everything its consumers need: its name (stored with every trial), label and
phrase (figures, tables, the report's sentences), colour (the figures and the 3D monitor), the
authority indicator the participant page shows (served as ``/static/authority.json``), which
parameters a protocol may give it, and how to build its arbiter (the authority rule). The
shipped ones are ``manual``, ``mda`` and ``hybrid`` (their words and colours in
``studies/conditions.json``, their arbiters here), plus ``practice``, which is no study
condition but the manual trials before the first block.

A new condition is one :func:`register` call (a plug-in or a test; registered before the
server starts or the study is planned): the protocol accepts it, the planner builds its
arbiter, the exports, the analysis, the figures and the page know it. The registry is the one
process-wide table of the platform's conditions, like :mod:`codecs`' search functions.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

from core.arbiter import HybridParams, HybridSharedController, Manual, MaxwellsDemon
from core.expert import ExpertModel
from core.plant import PlanarQuadrotor

DATA_PATH = Path(__file__).resolve().parent / "conditions.json"
PRACTICE = "practice"  # the manual trials before the first block (block -1), never a protocol's condition

#: ``build(plant, expert, params) -> arbiter`` (core.arbiter's interface: reset, step, batch_key, decide_many).
Builder = Callable[[PlanarQuadrotor, ExpertModel, Mapping[str, Any]], Any]
#: ``params(given) -> the parameters with their defaults``; raises ValueError saying what is wrong.
ParamsRule = Callable[[Mapping[str, Any]], dict]


def no_params(given: Mapping[str, Any]) -> dict:
    """The parameters of a condition that takes none."""
    _known(given, ())
    return {}


@dataclass(frozen=True)
class Condition:
    """One condition of the platform.

    ``indicator`` is the page's entry: ``{"indicator": bool, "summary": str}`` and, where an
    indicator is shown, ``"states"`` (``{"theta", "color", "name", "label"}`` each, by theta) and
    ``"between"`` (the words between two states; ``{you}`` and ``{automation}`` in %).
    ``order``: the position in figures and tables (lower first; ties by name); None: after every
    condition registered before it.
    """

    name: str
    label: str
    phrase: str
    colour: tuple[int, int, int]
    colour_name: str
    indicator: Mapping[str, Any]
    build: Builder
    params: ParamsRule = no_params
    order: float | None = None
    studied: bool = True  # False: not a protocol's condition (practice)

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str) or not self.name.replace("-", "_").isidentifier():
            raise ValueError(f"a condition's name must be a word (letters, digits, _ or -), found {self.name!r}")
        if len(self.colour) != 3 or not all(isinstance(c, int) and 0 <= c <= 255 for c in self.colour):
            raise ValueError(f"condition {self.name}: colour must be three integers 0-255, found {self.colour!r}")
        ind = self.indicator
        if not isinstance(ind.get("indicator"), bool) or not isinstance(ind.get("summary"), str):
            raise ValueError(f"condition {self.name}: indicator needs 'indicator' (true/false) and 'summary' (text)")
        if ind["indicator"]:
            thetas = [s.get("theta") for s in ind.get("states", ())]
            if not thetas or thetas != sorted(thetas) or thetas[0] != 0 or thetas[-1] != 1 or "between" not in ind:
                raise ValueError(f"condition {self.name}: a shown indicator needs 'states' by increasing theta "
                                 f"from 0 to 1 and 'between'; found thetas {thetas}")
        object.__setattr__(self, "colour", tuple(self.colour))
        object.__setattr__(self, "indicator", MappingProxyType(dict(ind)))

    @property
    def hex(self) -> str:
        """The colour as ``#rrggbb`` (matplotlib)."""
        return hex_colour(self.colour)

    def theta_stops(self) -> tuple[tuple[float, tuple[int, int, int]], ...]:
        """``((theta, (r, g, b)), ...)`` of the indicator, by increasing theta (none: empty)."""
        return tuple((float(s["theta"]), tuple(int(c) for c in s["color"])) for s in self.indicator.get("states", ()))

    def legend(self) -> str:
        """``"red 0 · yellow 0.5 · blue 1"``: the colour names of the indicator's theta values."""
        return " \u00b7 ".join(f"{s['name']} {s['theta']:g}" for s in self.indicator.get("states", ()))


# ---- the shipped conditions' parameters and arbiters ------------------------------------------

def _known(given: Mapping[str, Any], keys) -> None:
    bad = sorted(set(given) - set(keys))
    if bad:
        raise ValueError(f"unknown key(s) {bad}; known keys: {sorted(keys)}")


def _mda_params(given: Mapping[str, Any]) -> dict:
    _known(given, ("rule",))
    p = {"rule": "half-plane", **given}
    if p["rule"] not in MaxwellsDemon.RULES:
        raise ValueError(f"rule must be one of {list(MaxwellsDemon.RULES)}, found {p['rule']!r}")
    return p


def hybrid_params(params: Mapping[str, Any]) -> HybridParams:
    """The hybrid controller's parameters: the ``preset`` with the other keys overriding it."""
    p = dict(params)
    return HybridParams.preset(p.pop("preset", "default"), **p)


def _hybrid_params(given: Mapping[str, Any]) -> dict:
    p = {"preset": "default", **given}
    if p["preset"] not in ("default", "paper"):
        raise ValueError(f"preset must be 'default' or 'paper', found {p['preset']!r}")
    if isinstance(p.get("modes"), (list, tuple)):
        p["modes"] = list(p["modes"])
    try:
        hybrid_params(p)
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    return p


def _hybrid(plant: PlanarQuadrotor, expert: ExpertModel, params: Mapping[str, Any]):
    p = dict(params)
    return HybridSharedController(plant, expert, preset=p.pop("preset", "default"), **p)


BUILT_IN: dict[str, tuple[Builder, ParamsRule]] = {
    PRACTICE: (lambda plant, expert, params: Manual(plant), no_params),
    "manual": (lambda plant, expert, params: Manual(plant), no_params),
    "mda": (lambda plant, expert, params: MaxwellsDemon(plant, expert, rule=params.get("rule", "half-plane")),
            _mda_params),
    "hybrid": (_hybrid, _hybrid_params),
}


def _shipped() -> dict[str, Condition]:
    data = json.loads(DATA_PATH.read_text(encoding="utf-8"))
    out = {}
    for i, e in enumerate(data["conditions"]):
        build, params = BUILT_IN[e["name"]]
        out[e["name"]] = Condition(name=e["name"], label=e["label"], phrase=e["phrase"], colour=tuple(e["colour"]),
                                   colour_name=e["colour_name"], indicator=e["indicator"], build=build,
                                   params=params, order=float(i), studied=e.get("studied", True))
    return out


# ---- the registry ------------------------------------------------------------------------------

@dataclass
class Registry:
    """The platform's conditions by name (the shipped ones first)."""

    entries: dict[str, Condition] = field(default_factory=_shipped)

    def register(self, condition: Condition) -> Condition:
        if condition.name in self.entries:
            raise ValueError(f"condition {condition.name!r} is already registered; pick another name "
                             f"(registered: {sorted(self.entries)})")
        if condition.order is None:
            condition = replace(condition, order=max((c.order for c in self.entries.values()), default=-1.0) + 1)
        self.entries[condition.name] = condition
        return condition

    def unregister(self, name: str) -> None:
        if name in BUILT_IN:
            raise ValueError(f"condition {name!r} ships with the platform and cannot be unregistered")
        self.entries.pop(name, None)

    def get(self, name: str) -> Condition:
        try:
            return self.entries[name]
        except KeyError:
            raise KeyError(f"unknown condition {name!r}; choose from {list(names())}") from None


REGISTRY = Registry()


def register(condition: Condition) -> Condition:
    """Add a condition to the platform (before a study that uses it is created or run)."""
    return REGISTRY.register(condition)


def unregister(name: str) -> None:
    """Remove a registered condition (not a shipped one)."""
    REGISTRY.unregister(name)


@contextmanager
def registered(condition: Condition) -> Iterator[Condition]:
    """``condition`` registered inside the ``with`` block only (tests, one-off scripts)."""
    entry = register(condition)
    try:
        yield entry
    finally:
        unregister(condition.name)


def get(name: str) -> Condition:
    """The condition called ``name``; a KeyError naming the known ones otherwise."""
    return REGISTRY.get(name)


def ordered(conditions=None) -> list[Condition]:
    """The registered conditions (or those named in ``conditions``), in figure order."""
    chosen = REGISTRY.entries.values() if conditions is None else [get(c) for c in conditions]
    return sorted(chosen, key=lambda c: (c.order, c.name))


def names() -> tuple[str, ...]:
    """The names a protocol may list, in figure order (practice excluded)."""
    return tuple(c.name for c in ordered() if c.studied)


#: How a condition the registry does not know (in old data) is drawn: figures and monitor alike.
UNREGISTERED_COLOUR, UNREGISTERED_COLOUR_NAME = (150, 60, 170), "purple"


def hex_colour(rgb) -> str:
    """``(r, g, b)`` (0-255) as ``#rrggbb``."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def appearance(name: str) -> tuple[tuple[int, int, int], str]:
    """``((r, g, b), colour name)`` of condition ``name``: the registry's, or
    :data:`UNREGISTERED_COLOUR` for a name it does not know (old data is still drawn)."""
    entry = REGISTRY.entries.get(name)
    if entry is None:
        return UNREGISTERED_COLOUR, UNREGISTERED_COLOUR_NAME
    return entry.colour, entry.colour_name


def sort(items) -> list[str]:
    """Condition names in figure order; names not registered (old data) last, by name."""
    known = {c.name: (c.order, c.name) for c in ordered()}
    return sorted(items, key=lambda n: (0, *known[n]) if n in known else (1, 0.0, n))


def build_arbiter(name: str, plant: PlanarQuadrotor, expert: ExpertModel, params: Mapping[str, Any] | None = None):
    """The arbiter of condition ``name`` with its ``params`` (defaults where not given)."""
    cond = get(name)
    return cond.build(plant, expert, cond.params(params or {}))


def page_table() -> dict:
    """The page's authority table (``/static/authority.json``): every condition's indicator."""
    return {"about": "The authority indicator per condition, from the platform's condition registry "
                     "(studies/conditions.py, studies/conditions.json).",
            "conditions": {c.name: dict(c.indicator) for c in ordered()}}

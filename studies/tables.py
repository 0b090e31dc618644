"""The exported tables, each defined once: every column's name, type, unit and meaning.

The exports (:mod:`studies.results`), the codebook (``GET /api/codebook``) and the Frictionless
``datapackage.json`` beside ``hsc export --package`` (:mod:`studies.datapackage`) all read these
definitions, so a column is added by one :class:`Column` entry here: a trial column without a
getter is read from the trial's stored metrics under its name (what a session or the simulation
measured), so a new metric needs nothing else. The tick table's columns come from
:data:`records.ticks.FIELDS` (the one tick layout), after the trial's ids.

Types are Table Schema's (``integer``, ``number``, ``boolean``, ``string``, ``datetime``,
``object``). A ``datetime`` is a wall-clock time, stored as seconds since the epoch and
exported as ISO 8601 in UTC (``2024-06-01T12:00:00.123Z``); an empty cell is a missing value.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from records import ticks
from records.status import TrialStatus

from .enrollment import ROLES
from .lifecycle import STATUSES
from . import conditions
from .ordering import PRACTICE, trial_number

INTEGER, NUMBER, BOOLEAN, STRING, DATETIME, OBJECT = "integer", "number", "boolean", "string", "datetime", "object"
TYPES = (INTEGER, NUMBER, BOOLEAN, STRING, DATETIME, OBJECT)


@dataclass(frozen=True)
class Column:
    """One exported column. ``get(source) -> value`` (default: the source's ``metrics[name]``,
    see :func:`studies.results.trial_source`); ``values``: the only values it takes, if closed."""

    name: str
    type: str
    unit: str
    description: str
    get: Callable[[dict], Any] | None = None
    values: tuple[str, ...] | Callable[[], tuple[str, ...]] = ()  # a callable: read when asked

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"column {self.name}: type must be one of {TYPES}, found {self.type!r}")

    def read(self, source: dict):
        return self.get(source) if self.get is not None else source["metrics"].get(self.name)

    def exported(self, v):
        """The value as exported (CSV and JSON): a wall-clock time as ISO 8601 UTC."""
        if self.type == DATETIME and isinstance(v, (int, float)):
            return iso_utc(v)
        return v

    @property
    def allowed(self) -> tuple[str, ...]:
        """The only values the column takes (empty: any), read now (a condition registered late counts)."""
        return tuple(self.values()) if callable(self.values) else self.values

    def describe(self) -> dict:
        d = {"name": self.name, "type": self.type, "unit": self.unit, "description": self.description}
        return {**d, "values": list(self.allowed)} if self.allowed else d


@dataclass(frozen=True)
class Table:
    name: str
    description: str
    columns: tuple[Column, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    def row(self, source: dict) -> dict:
        """The table's row of one source (the values as stored, not yet exported)."""
        return {c.name: c.read(source) for c in self.columns}

    def describe(self) -> dict:
        return {"name": self.name, "description": self.description, "columns": [c.describe() for c in self.columns]}


def iso_utc(t: float) -> str:
    """Seconds since the epoch as ISO 8601 in UTC, to the millisecond: ``2024-06-01T12:00:00.123Z``."""
    return dt.datetime.fromtimestamp(t, dt.timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _of(part: str, key: str):
    return lambda s: s[part].get(key)


def _trial(key: str):
    return _of("trial", key)


def _person(key: str):
    return _of("participant", key)


def _x0(i: int):
    return lambda s: s["trial"]["x0"][i]


def _duration(s: dict):
    steps = s["metrics"].get("steps")
    return None if steps is None else steps * s["trial"]["dt"]


def _number(s: dict):
    t = s["trial"]
    return trial_number(t["idx"], t["condition"], s["practice_trials"])


_STATE_UNITS = ticks.FIELDS[[f.name for f in ticks.FIELDS].index("x")].unit.split(", ")
def condition_values() -> tuple[str, ...]:
    """The values of a condition column: the registered conditions (studies.conditions), practice included."""
    return tuple(c.name for c in conditions.ordered())


ID = ""
WHEN = "ISO 8601, UTC"

def _latency(key: str):
    return lambda s: (s["trial"].get("latency") or {}).get(key)


#: The page's latency summary of each trial (the ``latency`` message, stored in ``trials.latency``;
#: docs/latency.md). Empty where the page sent none (a bot sends no display figures; a trial
#: interrupted before its last tick).
LATENCY_COLUMNS = tuple(Column(name, kind, unit, what, _latency(name)) for name, kind, unit, what in (
    ("rtt_ms_median", NUMBER, "ms", "Median round trip over the trial: input sent -> the state that applied it "
                                    "received (page clock), minus the server's hold of that input (server clock)."),
    ("rtt_ms_p95", NUMBER, "ms", "95th percentile of the same round trips."),
    ("display_ms_median", NUMBER, "ms", "Median input-to-display latency: stick read -> the first frame drawn after "
                                        "the state that applied it arrived (page clock)."),
    ("display_ms_p95", NUMBER, "ms", "95th percentile of the same input-to-display latencies."),
    ("fps_median", NUMBER, "Hz", "The page's frame rate during the trial: 1000 / median frame interval."),
    ("frames_dropped", INTEGER, "frames", "Frames skipped: each interval over 1.5 median intervals counts the "
                                          "frames it spans minus one."),
))

TRIALS = Table("trials", "One row per trial attempt (a trial restarted after an interruption has attempts 1, 2, ...).", (
    Column("trial_id", INTEGER, ID, "The trial attempt's id (ticks.csv's trial_id).", _trial("id")),
    Column("study_id", INTEGER, ID, "The study's id.", _trial("study_id")),
    Column("participant_id", INTEGER, ID, "The participant's id.", _trial("participant_id")),
    Column("external_id", STRING, "", "The participant's panel ID (the protocol's [panel] id_param), if any.",
           _person("external_id")),
    Column("role", STRING, "", "novice (analysed), expert (demonstrations) or pilot (a preview; not analysed).",
           _person("role"), ROLES),
    Column("enrollment_index", INTEGER, "index", "Order of enrollment within the study and role, from 0.",
           _person("enrollment_index")),
    Column("withdrawn", BOOLEAN, "", "The participant was withdrawn (their data are kept, left out of the analysis).",
           lambda s: s["participant"].get("withdrawn_at") is not None),
    Column("condition", STRING, "", "The trial's condition (studies/conditions.json: manual, mda, hybrid, ...), or "
           "practice (manual trials before the first block).", _trial("condition"), condition_values),
    Column("block", INTEGER, "index", "Block position from 0 (-1: practice; interleaved ordering: the round).",
           _trial("block")),
    Column("trial_index", INTEGER, "index", "Position in the participant's whole sequence, practice included, from 0.",
           _trial("idx")),
    Column("trial_number", INTEGER, "count", "The number the participant saw: scored trials from 1 ('Trial 1 of "
           "30'), practice trials from 1 on their own ('Practice 1 of 3').", _number),
    Column("attempt", INTEGER, "count", "Attempt of this trial, from 1.", _trial("attempt")),
    Column("practice", BOOLEAN, "", "A practice trial (not scored, not analysed).",
           lambda s: s["trial"]["condition"] == PRACTICE),
    *(Column(f"x0_{n}", NUMBER, u, f"Initial state: {n} (see ticks.csv's x_{n}).", _x0(i))
      for i, (n, u) in enumerate(zip(ticks.STATE_NAMES, _STATE_UNITS))),
    Column("seed", INTEGER, "", "Seed of the trial's initial state.", _trial("seed")),
    Column("j_e", NUMBER, "1 (cost)", "The participant's cost J_e (paper eq. 3, the expert's objective; an early "
           "touchdown charges the rest of the trial by the touchdown rule)."),
    Column("j_expert", NUMBER, "1 (cost)", "The expert reference's cost from the same initial state."),
    Column("j_ratio", NUMBER, "1 (ratio)", "J_e / j_expert (paper Sec. IV-C): 1 = as good as the expert, higher is worse."),
    Column("theta_avg", NUMBER, "1 (in [0, 1])", "Mean human authority over the trial's ticks (1 under manual control)."),
    Column("mode_switches", INTEGER, "count", "Ticks at which the authority changed."),
    Column("touched_down", BOOLEAN, "", "The craft reached the ground before the time was up."),
    Column("landed", BOOLEAN, "", "Touched down softly, level and on the pad."),
    Column("crashed", BOOLEAN, "", "Touched down too fast or too tilted."),
    Column("touchdown_speed", NUMBER, "px/s", "Vertical speed at touchdown (50 px/s = 1 m/s); empty: no touchdown."),
    Column("landing_error", NUMBER, "px", "|x| at touchdown, the distance from the pad's centre; empty: no touchdown."),
    Column("time_to_land", NUMBER, "s", "Time from the first tick to touchdown; empty: no touchdown."),
    Column("steps", INTEGER, "step", "Ticks run (the protocol's trial_steps unless it touched down earlier)."),
    Column("duration", NUMBER, "s", "steps x dt (dt = 1/30 s).", _duration),
    Column("stale_ticks", INTEGER, "count", "Ticks that held zero input: none arrived for 0.5 s, or the page was hidden."),
    Column("dropped_ticks", INTEGER, "count", "Ticks the server could not keep: the store was unreachable past the "
           "writer's memory bound (64 MB); 0 in a trial with every tick stored.",
           lambda s: s["trial"].get("dropped_ticks") or 0),
    Column("expert_model", STRING, "", "Which expert model assisted: v0:<digest> the study's initial model, vN:<digest> "
           "the N-th fitted one (digest of its gain K)."),
    Column("status", STRING, "", "created, running, interrupted, completed or aborted; only completed trials are scored.",
           _trial("status"), tuple(s.value for s in TrialStatus)),
    Column("end_reason", STRING, "", "Why the attempt ended when it did not complete (connection lost, server stopped, ...).",
           _trial("end_reason")),
    Column("started_at", DATETIME, WHEN, "When its first tick ran.", _trial("started_at")),
    Column("ended_at", DATETIME, WHEN, "When it ended.", _trial("ended_at")),
    *LATENCY_COLUMNS,
))


def _tick_columns() -> tuple[Column, ...]:
    kinds = {int: INTEGER, bool: BOOLEAN, float: NUMBER}
    out = []
    for f in ticks.FIELDS:
        parts = f.unit.split(", ")  # "px, px, px/s, ...": one unit a column; "1 (in [-1, 1])": one for all
        units = parts if len(parts) == len(f.export) > 1 and "(" not in f.unit else None
        for i, name in enumerate(f.export):
            what = f.description if len(f.export) == 1 else f"{f.description} This column: {name}."
            out.append(Column(name, kinds[f.kind], units[i] if units else f.unit, what, lambda s, n=name: s[n]))
    return tuple(out)


TICKS = Table("ticks", "One row per trial attempt and tick (30 Hz), in long format.", (
    Column("trial_id", INTEGER, ID, "The trial attempt (trials.csv's trial_id).", lambda s: s["trial_id"]),
    Column("participant_id", INTEGER, ID, "The participant's id.", lambda s: s["participant_id"]),
    Column("condition", STRING, "", "The trial's condition.", lambda s: s["condition"], condition_values),
    *_tick_columns(),
))

QUESTIONNAIRES = Table("questionnaires", "One row per answered questionnaire item.", (
    Column("study_id", INTEGER, ID, "The study's id.", _of("answer", "study_id")),
    Column("participant_id", INTEGER, ID, "The participant's id.", _of("answer", "participant_id")),
    Column("external_id", STRING, "", "The participant's panel ID, if any.", _person("external_id")),
    Column("role", STRING, "", "The participant's role (pilots preview the flow; only novices are analysed).",
           _person("role"), ROLES),
    Column("questionnaire", STRING, "", "The questionnaire's id in the protocol.", _of("answer", "questionnaire")),
    Column("preset", STRING, "", "nasa-tlx for the raw NASA-TLX; empty for the protocol's own items.",
           lambda s: s["preset"]),
    Column("after", STRING, "", "block: asked after a scored block; end: after the last trial.",
           lambda s: "end" if s["end"] else "block", ("block", "end")),
    Column("block", INTEGER, "index", "The block it was asked after (as trials.csv's block); empty at the end.",
           lambda s: None if s["end"] else s["answer"]["block"]),
    Column("condition", STRING, "", "The condition of that block; empty at the end or for a mixed block.",
           _of("answer", "condition"), condition_values),
    Column("item", STRING, "", "The item's id (NASA-TLX: mental, physical, temporal, performance, effort, frustration).",
           _of("answer", "item")),
    Column("value", NUMBER, "slider 0-100, Likert 1-points", "The answer of a slider or Likert item (NASA-TLX "
           "performance runs from 0 = perfect to 100 = failure).", _of("answer", "value")),
    Column("text", STRING, "", "The answer of a free-text item.", _of("answer", "text")),
    Column("answered_at", DATETIME, WHEN, "When the answers were stored.", _of("answer", "t_wall")),
))

PARTICIPANTS = Table("participants", "One row per participant (deleted ones are gone; see the audit).", (
    Column("participant_id", INTEGER, ID, "The participant's id.", _person("id")),
    Column("study_id", INTEGER, ID, "The study's id.", _person("study_id")),
    Column("external_id", STRING, "", "Panel ID (the protocol's [panel] id_param), if any.", _person("external_id")),
    Column("panel", OBJECT, "", "Every panel URL parameter the visit carried, as a JSON object.",
           lambda s: json.dumps(s["participant"]["panel"]) if s["participant"].get("panel") else None),
    Column("role", STRING, "", "novice, expert or pilot.", _person("role"), ROLES),
    Column("enrollment_index", INTEGER, "index", "Order of enrollment within the study and role, from 0.",
           _person("enrollment_index")),
    Column("condition_order", STRING, "", "The condition blocks in the order assigned, space-separated.",
           lambda s: " ".join(s["participant"]["condition_order"])),
    Column("status", STRING, "", "enrolled, consented, in progress, completed, withdrawn, abandoned, declined or screened_out "
           "(docs/studies.md, Participant lifecycle).", _person("status"), STATUSES),
    Column("completed_trials", INTEGER, "count", "Distinct trials completed.", _person("completed_trials")),
    Column("planned_trials", INTEGER, "count", "Trials the protocol plans for the role (practice included).",
           _person("planned_trials")),
    Column("consented_at", DATETIME, WHEN, "When they agreed to the consent page.", _person("consented_at")),
    Column("consent_digest", STRING, "", "SHA-256 of the consent title, text and checkbox they agreed to.",
           _person("consent_digest")),
    Column("completion_shown_at", DATETIME, WHEN, "When the end screen (with the completion code, if any) first went "
           "out: the participant finished.",
           _person("completion_shown_at")),
    Column("withdrawn_at", DATETIME, WHEN, "When the experimenter withdrew them.", _person("withdrawn_at")),
    Column("created_at", DATETIME, WHEN, "When they were enrolled.", _person("created_at")),
    Column("screened_out_at", DATETIME, WHEN, "When the device and connection check screened them out (empty: "
           "not screened out).", _person("screened_out_at")),
    Column("screened_out_reason", STRING, "", "Why the check screened them out: its reasons' codes (no_gamepad, rtt_high, fps_low, "
           "window_small, stick_drift), comma-separated (docs/latency.md).", _person("screened_out_reason")),
))

TABLES = {t.name: t for t in (TRIALS, TICKS, QUESTIONNAIRES, PARTICIPANTS)}


def codebook() -> dict:
    """Every exported table with its columns (``GET /api/codebook``)."""
    return {"tables": [t.describe() for t in TABLES.values()],
            "missing": "an empty CSV cell (JSON null): not recorded or not applicable",
            "datetime": "ISO 8601 in UTC, e.g. 2024-06-01T12:00:00.123Z",
            "infinite": "a tick's loss of a mode that was not eligible: inf in CSV, \"inf\" in JSON"}

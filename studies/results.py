"""Results of a study from the store: the tidy trial table, tick export, analysis, figures.

* :func:`trial_table` - one row per trial attempt (columns :data:`TRIAL_COLUMNS`).
* :func:`iter_trials_csv` / :func:`iter_trials_json` / :func:`iter_ticks_csv` /
  :func:`iter_ticks_json` - exports as text chunks (streamed by the REST API and the CLI).
* :func:`analysis_table` - the rows the statistics use: novices, not withdrawn, not practice.
* :func:`analyze_study`, :func:`figure` - :mod:`studies.analysis` and :mod:`studies.figures`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator

import numpy as np
import pandas as pd

from records import ticks
from records.status import TrialStatus
from records.store import Store

from . import analysis, evidence, figures
from .ordering import PRACTICE

X0_NAMES = ticks.STATE_NAMES
TRIAL_COLUMNS = (
    "trial_id", "study_id", "participant_id", "external_id", "role", "enrollment_index", "withdrawn", "condition",
    "block", "trial_index", "attempt", "practice", *(f"x0_{n}" for n in X0_NAMES), "seed",
    "j_e", "j_expert", "j_ratio", "theta_avg", "mode_switches", "touched_down", "landed", "crashed",
    "touchdown_speed", "landing_error", "steps", "duration", "stale_ticks", "expert_model", "status",
    "end_reason",
    "started_at", "ended_at")
#: The long-format tick export: the trial's ids and condition, then the tick (:mod:`records.ticks`).
TICK_COLUMNS = ("trial_id", "participant_id", "condition", *ticks.EXPORT_COLUMNS)
#: The questionnaire table: one row per answered item (tidy), the participant's panel ID beside.
QUESTIONNAIRE_COLUMNS = ("study_id", "participant_id", "external_id", "questionnaire", "preset", "after", "block",
                         "condition", "item", "value", "text", "answered_at")
#: The participant table: one row per participant, with status, panel IDs and consent.
PARTICIPANT_COLUMNS = ("participant_id", "study_id", "external_id", "panel", "role", "enrollment_index",
                       "condition_order", "status", "completed_trials", "planned_trials", "consented_at",
                       "consent_digest", "completion_shown_at", "withdrawn_at", "created_at")
METRICS = ("j_e", "j_expert", "j_ratio", "theta_avg", "mode_switches", "touched_down", "landed", "crashed",
           "touchdown_speed", "landing_error", "steps", "stale_ticks", "expert_model")


def _trial_rows(store: Store, study_id: int) -> Iterator[dict]:
    people = {p["id"]: p for p in store.list_participants(study_id)}
    for t in store.list_trials(study_id=study_id):
        p = people[t["participant_id"]]
        m = t.get("metrics") or {}
        row = {"trial_id": t["id"], "study_id": t["study_id"], "participant_id": t["participant_id"],
               "external_id": p.get("external_id"), "role": p["role"], "enrollment_index": p["enrollment_index"],
               "withdrawn": p.get("withdrawn_at") is not None, "condition": t["condition"],
               "block": t["block"], "trial_index": t["idx"], "attempt": t["attempt"],
               "practice": t["condition"] == PRACTICE,
               **{f"x0_{n}": v for n, v in zip(X0_NAMES, t["x0"])}, "seed": t["seed"],
               **{k: m.get(k) for k in METRICS},
               "duration": (m["steps"] * t["dt"]) if m.get("steps") is not None else None,
               "status": t["status"], "end_reason": t["end_reason"],
               "started_at": t["started_at"], "ended_at": t["ended_at"]}
        yield row


def trial_table(store: Store, study_id: int) -> pd.DataFrame:
    """The tidy trial table: one row per trial attempt, columns :data:`TRIAL_COLUMNS`."""
    return pd.DataFrame(list(_trial_rows(store, study_id)), columns=list(TRIAL_COLUMNS))


def analysis_table(table: pd.DataFrame) -> pd.DataFrame:
    """Rows for the statistics: novices' non-practice trials, withdrawn participants excluded."""
    t = table
    if "role" in t.columns:
        t = t[t["role"] == "novice"]
    if "withdrawn" in t.columns:
        t = t[~t["withdrawn"].astype(bool)]
    if "practice" in t.columns:
        t = t[~t["practice"].astype(bool)]
    return t.reset_index(drop=True)


def _csv_line(values) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(["" if v is None else v for v in values])
    return buf.getvalue()


def _json_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _questionnaire_rows(store: Store, study_id: int) -> Iterator[dict]:
    from .protocol import coerce
    from .steps import END_BLOCK

    people = {p["id"]: p for p in store.list_participants(study_id)}
    presets = {q.id: q.preset for q in coerce(store.get_study(study_id)["protocol"]).pages.questionnaires}
    for a in store.list_answers(study_id):
        end = a["block"] == END_BLOCK
        yield {"study_id": a["study_id"], "participant_id": a["participant_id"],
               "external_id": people.get(a["participant_id"], {}).get("external_id"),
               "questionnaire": a["questionnaire"], "preset": presets.get(a["questionnaire"]),
               "after": "end" if end else "block", "block": None if end else a["block"],
               "condition": a["condition"], "item": a["item"], "value": a["value"], "text": a["text"],
               "answered_at": a["t_wall"]}


def questionnaire_table(store: Store, study_id: int) -> pd.DataFrame:
    """The tidy questionnaire table: one row per answered item, columns :data:`QUESTIONNAIRE_COLUMNS`."""
    return pd.DataFrame(list(_questionnaire_rows(store, study_id)), columns=list(QUESTIONNAIRE_COLUMNS))


def _participant_rows(store: Store, study_id: int) -> Iterator[dict]:
    from .lifecycle import participants

    for p in participants(store, study_id):
        yield {"participant_id": p["id"], **{k: p.get(k) for k in PARTICIPANT_COLUMNS[1:] if k in p},
               "panel": json.dumps(p["panel"]) if p.get("panel") else None,
               "condition_order": " ".join(p["condition_order"])}


def _table_csv(columns: tuple[str, ...], rows: Iterator[dict]) -> Iterator[str]:
    yield _csv_line(columns)
    for r in rows:
        yield _csv_line(r.get(c) for c in columns)


def _table_json(rows: Iterator[dict]) -> Iterator[str]:
    """A JSON array of row objects, one per line."""
    yield "["
    for i, r in enumerate(rows):
        yield ("," if i else "") + "\n" + json.dumps({k: _json_value(v) for k, v in r.items()})
    yield "\n]\n"


def iter_trials_csv(store: Store, study_id: int) -> Iterator[str]:
    return _table_csv(TRIAL_COLUMNS, _trial_rows(store, study_id))


def iter_trials_json(store: Store, study_id: int) -> Iterator[str]:
    """A JSON array of trial objects, one per line."""
    return _table_json(_trial_rows(store, study_id))


def _tick_rows(store: Store, study_id: int) -> Iterator[tuple]:
    for t in store.list_trials(study_id=study_id):
        for k in store.iter_ticks(t["id"]):
            yield (t["id"], t["participant_id"], t["condition"], *ticks.export_values(k))


def iter_ticks_csv(store: Store, study_id: int) -> Iterator[str]:
    """Per-tick samples in long format (one row per trial and tick), CSV, in chunks."""
    yield _csv_line(TICK_COLUMNS)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for i, row in enumerate(_tick_rows(store, study_id), 1):
        w.writerow(row)
        if i % 2000 == 0:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
    if buf.tell():
        yield buf.getvalue()


def iter_ticks_json(store: Store, study_id: int) -> Iterator[str]:
    yield "["
    for i, row in enumerate(_tick_rows(store, study_id)):
        yield ("," if i else "") + "\n" + json.dumps(dict(zip(TICK_COLUMNS, map(ticks.json_value, row))))
    yield "\n]\n"


EXPORTS = {
    ("csv", "trials"): iter_trials_csv, ("csv", "ticks"): iter_ticks_csv,
    ("json", "trials"): iter_trials_json, ("json", "ticks"): iter_ticks_json,
    ("csv", "questionnaires"): lambda s, i: _table_csv(QUESTIONNAIRE_COLUMNS, _questionnaire_rows(s, i)),
    ("json", "questionnaires"): lambda s, i: _table_json(_questionnaire_rows(s, i)),
    ("csv", "participants"): lambda s, i: _table_csv(PARTICIPANT_COLUMNS, _participant_rows(s, i)),
    ("json", "participants"): lambda s, i: _table_json(_participant_rows(s, i)),
}
FORMATS = ("csv", "json")
TABLES = ("trials", "ticks", "questionnaires", "participants")


def export(store: Store, study_id: int, fmt: str = "csv", ticks: bool = False, table: str | None = None
           ) -> Iterator[str]:
    """The study's ``table`` (default trials; ``ticks=True`` = the ticks) as text chunks."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {FORMATS}")
    table = table or ("ticks" if ticks else "trials")
    if table not in TABLES:
        raise ValueError(f"unknown table {table!r}; choose one of {TABLES}")
    store.get_study(study_id)  # NotFound before the first chunk
    return EXPORTS[(fmt, table)](store, study_id)


def analyze_study(store: Store, study_id: int) -> dict:
    """:func:`studies.analysis.analyze` of the study's analysis table, with what it covers."""
    study = store.get_study(study_id)
    table = analysis_table(trial_table(store, study_id))
    out = {"study": {"id": study["id"], "name": study["name"],
                     "ordering": study["protocol"].get("ordering"),
                     "participants": int(table["participant_id"].nunique()),
                     "completed_trials": int((table["status"] == TrialStatus.COMPLETED.value).sum())}}
    out.update(analysis.analyze(table))
    answers = analysis_answers(questionnaire_table(store, study_id), trial_table(store, study_id))
    if not answers.empty:
        out["tlx_rm_anova"] = analysis.tlx_anova(answers)
    return out


def analysis_answers(answers: pd.DataFrame, trials: pd.DataFrame) -> pd.DataFrame:
    """Questionnaire rows of the participants the statistics use (novices, not withdrawn)."""
    keep = set(analysis_table(trials)["participant_id"]) if not trials.empty else set()
    return answers[answers["participant_id"].isin(keep)].reset_index(drop=True)


def trajectories(store: Store, study_id: int) -> dict[str, list[np.ndarray]]:
    """(x, y) of every completed analysed trial per condition (Fig. 6 input)."""
    table = analysis_table(trial_table(store, study_id))
    out: dict[str, list[np.ndarray]] = {}
    for _, r in table[table.status == TrialStatus.COMPLETED.value].iterrows():
        xy = [k["x"][:2] for k in store.iter_ticks(int(r.trial_id))]
        if xy:
            out.setdefault(r.condition, []).append(np.array(xy))
    return out


def figure(store: Store, study_id: int, name: str, fmt: str = "png", trial: int | None = None) -> bytes:
    """``fig5`` or ``fig6`` of the study as PNG or SVG bytes. Fig. 5's evidence panel shows
    ``trial`` (one of the study's), by default the hybrid trial of most mode switches."""
    if name == "fig5":
        table = analysis_table(trial_table(store, study_id))
        if trial is not None and trial not in set(trial_table(store, study_id)["trial_id"]):
            raise ValueError(f"trial {trial} is not a trial of study {study_id}; pick one from its trials")
        chosen = trial if trial is not None else evidence.pick_trial(table)
        return figures.fig5(table, fmt, None if chosen is None else evidence.trial_evidence(store, chosen))
    if name == "fig6":
        return figures.fig6(trajectories(store, study_id), fmt)
    raise ValueError(f"unknown figure {name!r}; choose fig5 or fig6")

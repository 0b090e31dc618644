"""Results of a study from the store: the tidy trial table, tick export, analysis, figures.

* :func:`trial_table` - one row per trial attempt (columns :data:`TRIAL_COLUMNS`; every table's
  columns are defined once in :mod:`studies.tables`, the codebook's source).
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
from records.status import Role, TrialStatus
from records.store import Store

from . import analysis, evidence, figures, latency, tables

#: The exported tables' columns, defined once in :mod:`studies.tables` (the codebook's source).
TRIAL_COLUMNS = tables.TRIALS.names
#: The long-format tick export: the trial's ids and condition, then the tick (:mod:`records.ticks`).
TICK_COLUMNS = tables.TICKS.names
QUESTIONNAIRE_COLUMNS = tables.QUESTIONNAIRES.names
PARTICIPANT_COLUMNS = tables.PARTICIPANTS.names
#: The page's latency summary of each trial (issue 24), among the trial columns.
LATENCY_COLUMNS = tuple(c.name for c in tables.LATENCY_COLUMNS)
if TICK_COLUMNS != ("trial_id", "participant_id", "condition", *ticks.EXPORT_COLUMNS):  # the fast path below
    raise RuntimeError("studies.tables.TICKS must be the trial's ids and condition, then records.ticks.EXPORT_COLUMNS")


def _trial_sources(store: Store, study_id: int) -> Iterator[dict]:
    """Per trial attempt: its row, participant, metrics and the practice block the participant had."""
    from .protocol import coerce

    practice = coerce(store.get_study(study_id)["protocol"]).practice_trials
    people = {p["id"]: p for p in store.list_participants(study_id)}
    for t in store.list_trials(study_id=study_id):
        p = people[t["participant_id"]]
        yield {"trial": t, "participant": p, "metrics": t.get("metrics") or {},
               "practice_trials": 0 if p["role"] == Role.EXPERT else practice}


def _trial_rows(store: Store, study_id: int) -> Iterator[dict]:
    return map(tables.TRIALS.row, _trial_sources(store, study_id))


def trial_table(store: Store, study_id: int) -> pd.DataFrame:
    """The tidy trial table: one row per trial attempt, columns :data:`TRIAL_COLUMNS` (values as
    stored: wall-clock times in s since the epoch)."""
    return pd.DataFrame(list(_trial_rows(store, study_id)), columns=list(TRIAL_COLUMNS))


def analysis_table(table: pd.DataFrame) -> pd.DataFrame:
    """Rows for the statistics: novices' non-practice trials, withdrawn participants excluded."""
    t = table
    if "role" in t.columns:
        t = t[t["role"] == Role.NOVICE.value]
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


def _questionnaire_sources(store: Store, study_id: int) -> Iterator[dict]:
    from .protocol import coerce
    from .steps import END_BLOCK

    people = {p["id"]: p for p in store.list_participants(study_id)}
    presets = {q.id: q.preset for q in coerce(store.get_study(study_id)["protocol"]).pages.questionnaires}
    for a in store.list_answers(study_id):
        yield {"answer": a, "participant": people.get(a["participant_id"], {}),
               "preset": presets.get(a["questionnaire"]), "end": a["block"] == END_BLOCK}


def questionnaire_table(store: Store, study_id: int) -> pd.DataFrame:
    """The tidy questionnaire table: one row per answered item, columns :data:`QUESTIONNAIRE_COLUMNS`."""
    return pd.DataFrame([tables.QUESTIONNAIRES.row(s) for s in _questionnaire_sources(store, study_id)],
                        columns=list(QUESTIONNAIRE_COLUMNS))


def _participant_sources(store: Store, study_id: int) -> Iterator[dict]:
    from .lifecycle import participants

    return ({"participant": p} for p in participants(store, study_id))


def _table_csv(table: tables.Table, sources: Iterator[dict]) -> Iterator[str]:
    yield _csv_line(table.names)
    cols = table.columns
    for s in sources:
        yield _csv_line(c.exported(c.read(s)) for c in cols)


def _table_json(table: tables.Table, sources: Iterator[dict]) -> Iterator[str]:
    """A JSON array of row objects, one per line."""
    yield "["
    for i, s in enumerate(sources):
        yield ("," if i else "") + "\n" + json.dumps({c.name: _json_value(c.exported(c.read(s))) for c in table.columns})
    yield "\n]\n"


def iter_trials_csv(store: Store, study_id: int) -> Iterator[str]:
    return _table_csv(tables.TRIALS, _trial_sources(store, study_id))


def iter_trials_json(store: Store, study_id: int) -> Iterator[str]:
    """A JSON array of trial objects, one per line."""
    return _table_json(tables.TRIALS, _trial_sources(store, study_id))


def _tick_rows(store: Store, study_id: int) -> Iterator[tuple]:
    trials = store.list_trials(study_id=study_id)
    with store.stream() as conn:  # one connection for the whole export, not one a trial
        for t in trials:
            for k in store.iter_ticks(t["id"], conn=conn):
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
    ("csv", "questionnaires"): lambda s, i: _table_csv(tables.QUESTIONNAIRES, _questionnaire_sources(s, i)),
    ("json", "questionnaires"): lambda s, i: _table_json(tables.QUESTIONNAIRES, _questionnaire_sources(s, i)),
    ("csv", "participants"): lambda s, i: _table_csv(tables.PARTICIPANTS, _participant_sources(s, i)),
    ("json", "participants"): lambda s, i: _table_json(tables.PARTICIPANTS, _participant_sources(s, i)),
}
FORMATS = ("csv", "json")
TABLES = tuple(tables.TABLES)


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


def analyze_study(store: Store, study_id: int, exclude_latency: bool = False) -> dict:
    """:func:`studies.analysis.analyze` of the study's analysis table, with what it covers;
    ``exclude_latency``: without the participants above the latency limits (:mod:`studies.latency`)."""
    from .protocol import coerce

    study = store.get_study(study_id)
    table = analysis_table(trial_table(store, study_id))
    requirements = coerce(study["protocol"]).requirements
    lat = analysis.computed("latency", lambda: latency.analyze(table, requirements, excluded=exclude_latency))
    if exclude_latency and "error" not in lat:
        table = latency.exclude(table, lat)
    out = {"study": {"id": study["id"], "name": study["name"],
                     "ordering": study["protocol"].get("ordering"),
                     "participants": int(table["participant_id"].nunique()),
                     "completed_trials": int((table["status"] == TrialStatus.COMPLETED.value).sum())}}
    out.update(analysis.analyze(table))
    out["latency"] = lat
    out["tlx_rm_anova"] = analysis.computed("tlx_rm_anova", _tlx_part, store, study, set(table["participant_id"]))
    return out


def _tlx_part(store: Store, study: dict, analysed: set) -> dict:
    """The raw NASA-TLX rm-ANOVA of the ``analysed`` participants (after any exclusion), or why
    there is none (no TLX in the protocol, no answers yet)."""
    from .protocol import coerce

    if not any(q.preset == "nasa-tlx" for q in coerce(study["protocol"]).pages.questionnaires):
        return {"error": "the protocol has no NASA-TLX questionnaire", "conditions": {}}
    answers = analysis_answers(questionnaire_table(store, study["id"]), trial_table(store, study["id"]))
    answers = answers[answers["participant_id"].isin(analysed)]
    if answers.empty:
        return {"error": "no analysed participant has answered a NASA-TLX yet", "conditions": {}}
    return analysis.tlx_anova(answers)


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

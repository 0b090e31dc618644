"""A study's export as a Frictionless Data Package: every table's CSV and ``datapackage.json``.

``hsc export --package DIR`` calls :func:`write_package`: ``trials.csv``, ``ticks.csv``,
``questionnaires.csv``, ``participants.csv`` and the descriptor beside them, whose Table Schema
per file comes from :mod:`studies.tables` (the codebook): each column's type, unit, meaning and,
for a closed set, its values. R (``frictionless``), pandas (``frictionless`` /
``datapackage``) and ``frictionless validate`` read the types from it. An empty cell is missing;
an infinite number (a tick's loss of an ineligible mode) is written ``inf``, which Table Schema's
``number`` reads as infinity.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

from records.store import Store

from . import results, tables

PROFILE = "tabular-data-resource"
#: Booleans as exported: Python's True/False in the tables, 0/1 in a tick's stale flag.
TRUE_VALUES, FALSE_VALUES = ["True", "true", "1"], ["False", "false", "0"]


def field(c: tables.Column) -> dict:
    """The Table Schema field of a column (``unit`` kept as a property of its own, and in the description)."""
    f = {"name": c.name, "type": c.type, "description": f"{c.description}{f' Unit: {c.unit}.' if c.unit else ''}"}
    if c.unit:
        f["unit"] = c.unit
    if c.type == tables.BOOLEAN:
        f |= {"trueValues": TRUE_VALUES, "falseValues": FALSE_VALUES}
    if c.allowed:
        f["constraints"] = {"enum": list(c.allowed)}
    return f


def schema(table: tables.Table) -> dict:
    return {"fields": [field(c) for c in table.columns], "missingValues": [""]}


def resource(table: tables.Table) -> dict:
    return {"name": table.name, "path": f"{table.name}.csv", "profile": PROFILE, "format": "csv",
            "mediatype": "text/csv", "encoding": "utf-8", "description": table.description, "schema": schema(table)}


def descriptor(study: dict) -> dict:
    """The package descriptor of a study's four tables."""
    name = re.sub(r"[^a-z0-9._-]+", "-", f"hsc-study{study['id']}-{study['name']}".lower()).strip("-")
    return {"name": name, "title": f"hsc study {study['id']}: {study['name']}", "profile": "tabular-data-package",
            "description": (f"Exported by hsc from study {study['id']} ({study['protocol'].get('name')} protocol, "
                            f"seed {study['seed']}). Wall-clock times are ISO 8601 in UTC; an empty cell is missing."),
            "created": tables.iso_utc(time.time()),
            "resources": [resource(t) for t in tables.TABLES.values()]}


def write_package(store: Store, study_id: int, folder: Path | str) -> list[Path]:
    """Write the study's tables as CSV and ``datapackage.json`` into ``folder`` (made if missing);
    returns the files written."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--package needs a folder, found the file {folder}")
    folder.mkdir(parents=True, exist_ok=True)
    study = store.get_study(study_id)
    written = []
    for name in tables.TABLES:
        path = folder / f"{name}.csv"
        with open(path, "w", newline="", encoding="utf-8") as f:
            for chunk in results.export(store, study_id, "csv", table=name):
                f.write(chunk)
        written.append(path)
    path = folder / "datapackage.json"
    path.write_text(json.dumps(descriptor(study), indent=1) + "\n", encoding="utf-8")
    return [*written, path]

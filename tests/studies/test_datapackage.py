"""Issue 22, acceptance 4: ``hsc export --package`` writes the tables and a Frictionless
``datapackage.json`` that ``frictionless validate`` passes, and every exported column is in the
codebook (studies/tables.py). The study is simulated (seeded novices through the real store),
with what a simulation does not make added through the store: panel IDs and a consent, TLX
answers, and ticks whose guard losses are infinite (an ineligible mode) or not recorded (NaN).
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import subprocess
import sys
from pathlib import Path

import frictionless
import pytest

from records import ticks
from records.store import Store, db_path
from server.cli import main
from studies import tables
from studies.pages import TLX_ITEMS

FRICTIONLESS = Path(sys.executable).parent / "frictionless"


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    data = tmp_path_factory.mktemp("pkg-data")
    assert main(["simulate", "--data", str(data), "--participants", "2", "--trials", "1", "--seed", "4",
                 "--protocol", "online", "--quiet"]) == 0
    store = Store(db_path(data))
    try:
        (study,) = store.list_studies()
        sid = study["id"]
        p0, p1 = store.list_participants(sid)
        store.set_panel(p0["id"], "PID-0", {"PROLIFIC_PID": "PID-0", "STUDY_ID": "s,1 \"q\""}, 1.7e9, "ab" * 32)
        store.save_answers([(p0["id"], sid, "tlx", 0, p0["condition_order"][0], item, 35.0, None)
                            for item in TLX_ITEMS] + [(p0["id"], sid, "end", -1, None, "comments", None, "fine, thanks")])
        trial = store.create_trial(p1["id"], 99, 2, "hybrid", [1.0] * 6, 5, 30, 1 / 30)
        rows = []
        for k in range(3):
            losses = (math.inf, 2.5, 0.5) if k else (math.nan,) * 3
            rows.append((trial["id"], k, k / 30, 0.001, *[0.0] * 12, *[0.1] * 6, 1.0, 0, 0.0, *losses,
                         1.0 if k else math.nan, 42.0, math.nan, float(k == 2)))  # ..., rtt_ms, input_age_ms, levelled
        assert len(rows[0]) == len(ticks.COLUMNS)
        store.insert_ticks(rows)
    finally:
        store.close()
    out = tmp_path_factory.mktemp("pkg") / "export"
    assert main(["export", "--data", str(data), "--package", str(out)]) == 0
    return out, data


def read(path: Path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


def test_frictionless_validate_passes_on_the_package(package):
    out, _ = package
    assert sorted(p.name for p in out.iterdir()) == sorted([*(f"{t}.csv" for t in tables.TABLES), "datapackage.json"])
    res = subprocess.run([str(FRICTIONLESS), "validate", str(out / "datapackage.json")], capture_output=True,
                         text=True, timeout=300, cwd=out)
    assert res.returncode == 0, res.stdout + res.stderr
    report = frictionless.validate(str(out / "datapackage.json"))
    assert report.valid, report.flatten(["rowNumber", "fieldName", "type", "note"])
    rows = {t.name: t.stats["rows"] for t in report.tasks}
    assert rows["trials"] >= 8 and rows["questionnaires"] == 7 and rows["participants"] == 2 and rows["ticks"] > 100


def test_the_hard_cells_are_there_and_validate(package):
    """The premises of the test above: an infinite loss ('inf'), empty cells for NaN, a panel as JSON
    with a comma and quotes, wall-clock times as ISO 8601 UTC."""
    out, data = package
    tick_rows = read(out / "ticks.csv")
    head = tick_rows[0]
    mine = [dict(zip(head, r)) for r in tick_rows[1:] if r[head.index("k")] in ("0", "1") and r[1] and
            dict(zip(head, r))["loss_half"] in ("", "2.5")]
    assert {r["loss_1"] for r in mine} >= {"inf", ""} and {r["input_age_ms"] for r in mine} == {""}
    people = {r[0]: dict(zip(read(out / "participants.csv")[0], r)) for r in read(out / "participants.csv")[1:]}
    (panel,) = [json.loads(p["panel"]) for p in people.values() if p["panel"]]
    assert panel == {"PROLIFIC_PID": "PID-0", "STUDY_ID": "s,1 \"q\""}
    store = Store(db_path(data))
    try:
        stored = {p["id"]: p for p in store.list_participants(store.list_studies()[0]["id"])}
    finally:
        store.close()
    for pid, p in people.items():
        assert p["created_at"].endswith("Z")
        parsed = dt.datetime.fromisoformat(p["created_at"].replace("Z", "+00:00"))
        assert parsed.tzinfo is not None and abs(parsed.timestamp() - stored[int(pid)]["created_at"]) < 1e-3
    assert [p["consented_at"] for p in people.values() if p["panel"]] == ["2023-11-14T22:13:20.000Z"]


def test_a_bad_cell_fails_validation(package, tmp_path):
    """The validation is no formality: a number column holding text fails it."""
    out, _ = package
    for f in out.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    rows = read(tmp_path / "trials.csv")
    rows[1][rows[0].index("j_ratio")] = "about two"
    with open(tmp_path / "trials.csv", "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    report = frictionless.validate(str(tmp_path / "datapackage.json"))
    assert not report.valid
    errors = report.flatten(["fieldName", "type"])
    assert errors == [["j_ratio", "type-error"]]


def test_every_exported_column_is_in_the_codebook(package):
    out, _ = package
    descriptor = json.loads((out / "datapackage.json").read_text())
    book = {t["name"]: t for t in tables.codebook()["tables"]}
    for res in descriptor["resources"]:
        header = read(out / res["path"])[0]
        assert header == [c["name"] for c in book[res["name"]]["columns"]] == [f["name"] for f in res["schema"]["fields"]]
        for c in book[res["name"]]["columns"]:
            assert c["description"] and c["type"] in tables.TYPES
    assert set(book) == set(tables.TABLES) == {"trials", "ticks", "questionnaires", "participants"}
    # The tick columns are the one tick layout's export columns, with their units.
    ticks_book = {c["name"]: c for c in book["ticks"]["columns"]}
    assert list(ticks_book)[3:] == list(ticks.EXPORT_COLUMNS)
    assert ticks_book["x_psi"]["unit"] == "rad" and ticks_book["rtt_ms"]["unit"] == "ms"


def test_package_refuses_other_options(package, capsys):
    _, data = package
    assert main(["export", "--data", str(data), "--package", "x", "--table", "ticks"]) == 2
    assert "--package writes every table" in capsys.readouterr().err

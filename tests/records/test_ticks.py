"""The tick layout is defined once (records/ticks.py): a batched tick encoded, stored, decoded and
exported comes back field by field, compared by name - with core's batch, with the stored
columns and with the CSV export's header."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from core.arbiter import HybridSharedController, Manual, MaxwellsDemon
from core.batch import BatchRecord, step_many
from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from core.trial import TrialRun
from records import ticks
from records.status import TrialStatus
from studies import results

PLANT = PlanarQuadrotor()
EXPERT = ExpertModel.default(PLANT)


def batch_ticks(n: int):
    """n batched ticks of three trials (one per arbiter) with the session's t, lateness and stale."""
    runs = [TrialRun(PLANT, a, PLANT.sample_initial_state(np.random.default_rng(i)))
            for i, a in enumerate((Manual(PLANT), MaxwellsDemon(PLANT, EXPERT), HybridSharedController(PLANT, EXPERT)))]
    rng = np.random.default_rng(5)
    out = []
    for k in range(n):
        batch = step_many(runs, rng.uniform(-1, 1, (3, 2)))
        session = {"t": k * PLANT.dt + rng.uniform(0, 1e-3, 3), "lateness": rng.uniform(0, 2e-3, 3),
                   "stale": np.array([0, 1, k % 2]), "rtt_ms": rng.uniform(5, 200, 3),
                   "input_age_ms": rng.uniform(0, 33, 3), "levelled": np.array([k % 2, 0, 1])}
        out.append((batch, session))
    return out


def expected_value(batch: BatchRecord, session: dict, s: int, field: ticks.Field):
    """What the tick of trial s should hold under ``field``'s name, from the batch or the session.

    Compared exactly: a tick is those same float64 values encoded and read back, no arithmetic."""
    value = session[field.name][s] if field.name in ticks.SESSION_FIELDS else getattr(batch, field.name)[s]
    value = np.asarray(value).tolist()
    return field.kind(value) if field.kind is not float else value


def test_every_field_is_a_batch_field_or_a_session_field():
    batch_fields = set(BatchRecord.__dataclass_fields__)
    names = [f.name for f in ticks.FIELDS]
    assert len(set(names)) == len(names)
    assert set(names) == batch_fields | set(ticks.SESSION_FIELDS)
    assert ticks.COLUMNS[0] == "trial_id" and ticks.WIDTH == sum(len(f.columns) for f in ticks.FIELDS) == 31
    assert all(f.unit and f.description for f in ticks.FIELDS)  # the codebook reads them
    assert len(set(ticks.COLUMNS)) == len(ticks.COLUMNS) and len(set(ticks.EXPORT_COLUMNS)) == len(ticks.EXPORT_COLUMNS)


def test_a_batch_encodes_and_decodes_field_by_field():
    for batch, session in batch_ticks(4):
        rows = ticks.encode_batch(batch, **session)
        assert rows.shape == (3, ticks.WIDTH) and rows.dtype == np.dtype(ticks.DTYPE)
        decoded = [ticks.tick_dict(r) for r in ticks.decode(rows.tobytes()).tolist()]
        for s, tick in enumerate(decoded):
            assert list(tick) == [f.name for f in ticks.FIELDS]
            for f in ticks.FIELDS:
                np.testing.assert_equal(tick[f.name], expected_value(batch, session, s, f), err_msg=f"{s} {f.name}")
            # The stored columns, by name: column c of the row is component i of field f.
            by_column = dict(zip(ticks.COLUMNS[1:], rows[s].tolist()))
            for f in ticks.FIELDS:
                values = tick[f.name] if isinstance(tick[f.name], list) else [tick[f.name]]
                np.testing.assert_equal([by_column[c] for c in f.columns], [float(v) for v in values], err_msg=f.name)


def test_stored_and_exported_ticks_match_the_batch_by_name(store):
    study = store.create_study("ticks", {}, seed=1)
    pid = store.add_participant(study["id"], "tok", "novice", 0, ["manual"], 0)
    tids = [store.create_trial(pid, i, 0, c, [0.0] * 6, i, 300, PLANT.dt)["id"]
            for i, c in enumerate(("manual", "mda", "hybrid"))]
    for t in tids:
        store.transition_trial(t, TrialStatus.RUNNING)
    made = batch_ticks(6)
    blocks = {t: b"" for t in tids}
    for batch, session in made:
        data = ticks.encode_batch(batch, **session).tobytes()
        for s, t in enumerate(tids):
            blocks[t] += data[s * ticks.BYTES:(s + 1) * ticks.BYTES]
    assert store.insert_tick_bytes([(t, pid, 0, len(made), blocks[t]) for t in tids]) == 0

    for s, t in enumerate(tids):  # stored, read back by name
        stored = store.get_ticks(t)
        assert [list(tick) for tick in stored] == [[f.name for f in ticks.FIELDS]] * len(made)
        for (batch, session), tick in zip(made, stored):
            np.testing.assert_equal(tick, {f.name: expected_value(batch, session, s, f) for f in ticks.FIELDS})

    text = "".join(results.export(store, study["id"], "csv", ticks=True))  # exported, read back by the header
    table = list(csv.DictReader(io.StringIO(text)))
    header = text.splitlines()[0].split(",")
    assert header == ["trial_id", "participant_id", "condition", *ticks.EXPORT_COLUMNS]
    assert len(table) == 3 * len(made)
    for s, t in enumerate(tids):
        rows = [r for r in table if int(r["trial_id"]) == t]
        for (batch, session), row in zip(made, rows):
            for f in ticks.FIELDS:
                if not f.export:
                    continue
                want = expected_value(batch, session, s, f)
                want = want if isinstance(want, list) else [int(want) if f.kind is bool else want]
                np.testing.assert_equal([float(row[c]) if row[c] != "" else np.nan for c in f.export],
                                        [float(v) for v in want], err_msg=f.name)


def test_a_block_of_the_wrong_size_or_rows_of_the_wrong_width_are_refused():
    ticks.check_block(2, b"\0" * (2 * ticks.BYTES))
    with pytest.raises(ValueError, match="bytes"):
        ticks.check_block(2, b"\0" * ticks.BYTES)
    with pytest.raises(ValueError, match="32 values"):
        ticks.encode_rows([(1, 0, 0.0)])


@pytest.mark.parametrize("width, since", [(24, {"losses", "recoverable", "rtt_ms", "input_age_ms", "levelled"}),
                                          (30, {"levelled"})])
def test_a_block_of_an_earlier_layout_reads_back_with_the_later_fields_empty(store, width, since):
    """An old database's blocks (24 or 30 values a tick) are read as they are: the fields appended
    since (the guard's evidence, the participant's latency, the keyboard's levelling) come back NaN,
    everything else unchanged."""
    assert width in ticks.LAYOUT_WIDTHS[:-1]
    study = store.create_study(f"old-ticks-{width}", {}, seed=1)
    pid = store.add_participant(study["id"], f"tok-old-{width}", "novice", 0, ["manual"], 0)
    tid = store.create_trial(pid, 0, 0, "manual", [0.0] * 6, 0, 300, PLANT.dt)["id"]
    store.transition_trial(tid, TrialStatus.RUNNING)
    made = batch_ticks(3)
    rows = np.array([ticks.encode_batch(batch, **session)[2] for batch, session in made])  # the hybrid trial's
    old = np.ascontiguousarray(rows[:, :width])  # what that layout stored
    with store.tx() as tx:
        tx.execute("INSERT INTO tick_blocks (trial_id, participant_id, k0, n, data) VALUES (?, ?, ?, ?, ?)",
                   (tid, pid, 0, 3, old.tobytes()))
    stored = store.get_ticks(tid)
    assert [t["k"] for t in stored] == [0, 1, 2]
    appended = [f for f in ticks.FIELDS if ticks.COLUMNS.index(f.columns[0]) > width]
    assert {f.name for f in appended} == since
    for (batch, session), tick in zip(made, stored):
        s = 2
        for f in ticks.FIELDS:
            if f in appended:
                assert np.all(np.isnan(tick[f.name])), f.name
            else:
                np.testing.assert_equal(tick[f.name], expected_value(batch, session, s, f), err_msg=f.name)
    with pytest.raises(ValueError, match="no known layout"):
        ticks.decode_block(2, b"\0" * (2 * 8 * 25))

"""The sweep store (gear_harness.points, gear_harness.studies.sweep.SweepStore) given the results store's safety:
damaged, truncated, zeroed, garbage, foreign and read-only files refused with one message naming the file and the
results store's exit codes, read-only opening that creates nothing, a transaction per point, files of today's
format adopted as they are, and its points read by ``gear_harness.load`` and ``gear-harness export``."""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import pandas as pd
import pytest
from store_checks import folder_state, refused

from gear_harness.export import load
from gear_harness.points import POINT_COLUMNS, PointStore
from gear_harness.sqlite_file import OtherKindError, SchemaError, StoreError
from gear_harness.store import Store
from gear_harness.studies.sweep import SweepPoint, SweepSpec, SweepStore

SPEC = SweepSpec(0.6, 0.7, 0.05, settle_periods=10, measured_periods=4, method="scipy-dop853")


def _point(index, **changes):
    fields = {"index": index, "value": SPEC.values()[index], "status": "ok", "amplitude": 0.1 * (index + 1),
              "period": 1, "poincare_x": (1.0, 1.5), "start_state": (0.0, 0.0), "end_state": (1.0, 0.5),
              "regime": "no impact", **changes}
    return SweepPoint(**fields)


def _sweep_store(db, n=3, message=""):
    with SweepStore(db) as store:
        for i in range(n):
            store.put(SPEC, _point(i, message=message))


def _refused(path, exit_code, *words, readonly=(False, True), opener=SweepStore):
    return refused(opener, path, exit_code, *words, readonly=readonly)


# -- files of today's format ----------------------------------------------------------------------------


def _store_as_before(db, points):
    """A sweep store as ``gear_harness.studies.sweep_store.PointStore`` wrote it before the shared base: the
    same statements, a rollback journal, no mark but its tables and ``meta.schema_version``."""
    conn = sqlite3.connect(db, isolation_level=None)
    conn.execute("BEGIN IMMEDIATE")
    conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
    conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", ("1",))
    conn.execute("CREATE TABLE IF NOT EXISTS sweeps (sweep_key TEXT PRIMARY KEY, created TEXT)")
    conn.execute("""CREATE TABLE IF NOT EXISTS sweep_points (
                    sweep_key TEXT, idx INTEGER, value REAL, status TEXT, point TEXT, finished TEXT,
                    PRIMARY KEY (sweep_key, idx))""")
    conn.execute("COMMIT")
    for point in points:
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("INSERT OR IGNORE INTO sweeps VALUES (?, ?)", (SweepStore.key_of(SPEC), "2025-01-01T00:00:00Z"))
        conn.execute("INSERT OR REPLACE INTO sweep_points VALUES (?, ?, ?, ?, ?, ?)",
                     (SweepStore.key_of(SPEC), point.index, point.value, point.status, point.to_json(),
                      "2025-01-01T00:00:00Z"))
        conn.execute("COMMIT")
    conn.close()


def _tables(db):
    with sqlite3.connect(db) as conn:
        return {name: conn.execute(f"SELECT * FROM {name} ORDER BY 1, 2").fetchall()
                for name in ("meta", "sweeps", "sweep_points")}


def test_a_store_written_before_the_shared_base_opens_as_it_is(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    points = [_point(0), _point(1)]
    _store_as_before(db, points)
    before = _tables(db)
    with SweepStore(db, readonly=True) as store:
        assert store.points(SPEC) == points and store.specs() == [SPEC] and store.version == 1
    assert _tables(db) == before  # read: nothing changed
    with SweepStore(db) as store:
        assert store.points(SPEC) == points
        store.put(SPEC, _point(2))
    after = _tables(db)
    assert after["meta"] == before["meta"] == [("schema_version", "1")]  # no mark added, no migration
    assert after["sweeps"] == before["sweeps"] and after["sweep_points"][:2] == before["sweep_points"]
    assert sorted(os.listdir(tmp_path)) == ["sweeps.sqlite"]  # at rest: one file
    assert db.read_bytes()[18:20] == b"\x01\x01"


# -- files that are not (usable) sweep stores ----------------------------------------------------------


@pytest.mark.parametrize("content", [b"hello, world\n" * 40, b"SQLite format 3\x00", os.urandom(4096), bytes(8192)])
def test_a_garbage_or_zeroed_file_is_refused_and_left_as_it_was(tmp_path, content):
    db = tmp_path / "sweeps.sqlite"
    db.write_bytes(content)
    _refused(db, 2, "is not an SQLite database", "use another --db")


def test_a_truncated_store_is_refused_and_left_as_it_was(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db, message="x" * 3000)
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 2])
    _refused(db, 2, "is truncated")


def test_a_damaged_store_is_refused_and_left_as_it_was(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db, message="x" * 3000)
    data = bytearray(db.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    data[page:] = b"\xa5" * (len(data) - page)
    db.write_bytes(bytes(data))
    _refused(db, 2, "is damaged", "malformed")


def test_a_store_with_a_zeroed_last_page_is_refused_before_it_is_written(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db, n=3, message="x" * 3000)
    data = bytearray(db.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    data[-page:] = bytes(page)
    db.write_bytes(bytes(data))
    _refused(db, 2, "is damaged", readonly=(False,))


def test_a_foreign_sqlite_database_is_refused_and_nothing_added(tmp_path):
    db = tmp_path / "theirs.sqlite"
    with sqlite3.connect(db) as conn:
        conn.execute("CREATE TABLE users (name TEXT)")
        conn.execute("CREATE TABLE sweep_points (x)")
    _refused(db, 2, "is an SQLite database not written by gear-harness (tables: sweep_points, users)",
             "use another --db")


def test_a_store_of_the_other_kind_is_named_for_what_it_is(tmp_path):
    results, sweeps = tmp_path / "harness.sqlite", tmp_path / "sweeps.sqlite"
    with Store(results) as store:
        store.start_run({})
    _sweep_store(sweeps)
    message = _refused(results, 2, "is a results database, not a sweep store")
    assert "not written by gear-harness" not in message
    _refused(sweeps, 2, "is a sweep store, not a results database", opener=Store)
    with pytest.raises(OtherKindError):
        PointStore(results, readonly=True)


def test_another_schema_version_or_a_version_that_is_not_an_integer_is_refused(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db)
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
    for readonly in (False, True):
        with pytest.raises(SchemaError, match="schema version 2, this harness writes version 1") as caught:
            SweepStore(db, readonly=readonly)
        assert caught.value.exit_code == 2 and str(db) in str(caught.value)
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE meta SET value = 'one' WHERE key = 'schema_version'")
    _refused(db, 2, "not an integer", "'one'")


def test_a_folder_or_a_path_under_a_file_is_refused(tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    _refused(folder, 2, "is a folder, not a sweep store", str(folder / "sweeps.sqlite"))
    (tmp_path / "notes.txt").write_text("a file")
    _refused(tmp_path / "notes.txt" / "sweeps.sqlite", 2, "notes.txt is a file, not a folder")


def test_a_read_only_file_or_folder_is_refused_for_writing(tmp_path, monkeypatch):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db)
    read_only = {db}
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: (Path(p) not in read_only or not mode & os.W_OK)
                        and real_access(p, mode, **kw))
    _refused(db, 1, "is read-only: the file cannot be written", readonly=(False,))
    read_only = {tmp_path}
    _refused(db, 1, f"is read-only: its folder {tmp_path} cannot be written", readonly=(False,))
    with SweepStore(db, readonly=True) as store:  # reading needs neither
        assert len(store.points(SPEC)) == 3


# -- read-only opening -------------------------------------------------------------------------------


def test_read_only_a_missing_store_creates_nothing(tmp_path):
    db = tmp_path / "nowhere" / "sweeps.sqlite"
    _refused(db, 2, "no sweep store at", "run `gear-harness sweep` first", readonly=(True,))
    assert not db.parent.exists()
    (tmp_path / "empty.sqlite").touch()
    _refused(tmp_path / "empty.sqlite", 2, "is an empty file, not a sweep store yet", readonly=(True,))


def test_read_only_reads_and_changes_nothing(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db)
    before = folder_state(tmp_path)
    with SweepStore(db, readonly=True) as store:
        assert [p.index for p in store.points(SPEC)] == [0, 1, 2] and store.specs() == [SPEC]
        with pytest.raises(StoreError, match="is open read-only") as caught:
            store.put(SPEC, _point(0))
        assert caught.value.exit_code == 2
    assert folder_state(tmp_path) == before


# -- a transaction per point -------------------------------------------------------------------------------


def test_a_full_disk_keeps_the_points_stored_so_far(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    store = SweepStore(db)
    for i in range(2):
        store.put(SPEC, _point(i))
    pages = store.conn.execute("PRAGMA page_count").fetchone()[0]
    store.conn.execute(f"PRAGMA max_page_count={pages}")  # SQLite answers SQLITE_FULL beyond it
    with pytest.raises(StoreError) as caught:
        store.put(SPEC, _point(2, message="x" * 200_000))
    assert caught.value.exit_code == 1 and "the disk is full" in str(caught.value) and str(db) in str(caught.value)
    store.close()
    with SweepStore(db, readonly=True) as again:
        assert [p.index for p in again.points(SPEC)] == [0, 1]


def test_a_store_locked_beyond_the_timeout_is_an_environment_error(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db)
    store = SweepStore(db, timeout=0.1)
    other = sqlite3.connect(db, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    try:
        with pytest.raises(StoreError, match="is locked by another process") as caught:
            store.put(SPEC, _point(0))
        assert caught.value.exit_code == 1
    finally:
        other.execute("ROLLBACK")
        other.close()
    store.put(SPEC, _point(0))
    store.close()


# -- points that cannot be read --------------------------------------------------------------------------


def _rewrite_point(db, index, text):
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE sweep_points SET point = ? WHERE idx = ?", (text, index))


@pytest.mark.parametrize(("text", "words"), [
    ('{"index": 1, "value": 0.6', "not valid JSON"),
    ("[1, 2]", "not a JSON object"),
    (None, "not a JSON object"),
    (json.dumps({"index": 1, "value": 0.65, "status": "ok"}), "no field 'start_state'"),
    (json.dumps({"value": 0.65, "status": "ok", "start_state": [0, 0]}), "index"),
])
def test_a_point_that_cannot_be_read_is_one_message_naming_the_file_and_the_point(tmp_path, text, words):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db)
    _rewrite_point(db, 1, text)
    with SweepStore(db, readonly=True) as store, pytest.raises(StoreError) as caught:
        store.points(SPEC)
    message = str(caught.value)
    assert caught.value.exit_code == 2 and str(db) in message and "point 1 of a sweep" in message, message
    assert words in message and "\n" not in message, message


def test_a_sweep_key_that_is_not_a_spec_is_one_message_naming_the_file(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    with PointStore(db) as store:
        store.put('{"start": 0.6}', 0, 0.6, "ok", _point(0).to_json())
    with SweepStore(db, readonly=True) as store, pytest.raises(StoreError, match="the key of a sweep") as caught:
        store.specs()
    assert str(db) in str(caught.value) and "no field 'fixed'" in str(caught.value)


# -- the points as a table: load and export ---------------------------------------------------------------


def test_load_reads_a_sweep_store_one_row_per_point(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db)
    before = folder_state(tmp_path)
    frame = load(db)
    assert folder_state(tmp_path) == before
    assert list(frame.columns[: len(POINT_COLUMNS)]) == list(POINT_COLUMNS)
    assert list(frame["index"]) == [0, 1, 2] and list(frame["value"]) == list(SPEC.values())
    assert set(frame["sweep_key"]) == {SweepStore.key_of(SPEC)} and set(frame["status"]) == {"ok"}
    assert list(frame["amplitude"]) == pytest.approx([0.1, 0.2, 0.3])
    assert list(frame["poincare_x"][0]) == [1.0, 1.5] and pd.isna(frame["rms"][0])  # NaN stored as null
    # the fields of the sweep's spec: the selection of load and of the report works on them
    assert set(frame["problem"]) == {"gear-pair"} and set(frame["method"]) == {"scipy-dop853"}
    assert set(frame["direction"]) == {"up"}
    assert json.loads(frame["fixed"][0]) == json.loads(SweepStore.key_of(SPEC))["fixed"]  # as JSON text
    assert len(load(db, problems=["gear-pair"], methods=["scipy-dop853"])) == 3
    assert load(db, methods=["rk4"]).empty


def test_load_of_an_empty_sweep_store_is_empty(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    SweepStore(db).close()
    assert load(db).empty and load(db, problems=["gear-pair"]).empty


def test_export_writes_the_points_of_a_sweep_store(tmp_path, capsys, monkeypatch):
    from gear_harness.cli import main

    monkeypatch.chdir(tmp_path)
    db = tmp_path / "sweeps.sqlite"
    _sweep_store(db)
    out = tmp_path / "points.csv"
    assert main(["export", "--db", str(db), "--out", str(out)]) == 0
    assert "wrote 3 rows" in capsys.readouterr().out
    table = pd.read_csv(out)
    assert list(table["index"]) == [0, 1, 2] and set(table["method"]) == {"scipy-dop853"}
    assert main(["export", "--db", str(db), "--out", str(tmp_path / "p.json"), "--format", "json"]) == 0
    assert len(json.loads((tmp_path / "p.json").read_text())) == 3
    # a sweep store given to a command that reads results: named for what it is, exit code 2
    assert main(["report", "--name", "x", "--db", str(db), "-p", "gear-pair"]) == 2
    assert "is a sweep store, not a results database" in capsys.readouterr().err


def test_the_sweep_command_refuses_a_damaged_store_with_exit_code_2_and_leaves_it(tmp_path, capsys):
    from gear_harness.cli import main

    db = tmp_path / "sweeps.sqlite"
    db.write_bytes(b"not a database\n" * 100)
    before = folder_state(tmp_path)
    argv = ["sweep", "--from", "0.6", "--to", "0.7", "--step", "0.05", "--settle", "10", "--periods", "8",
            "--method", "scipy-dop853", "--db", str(db)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("gear-harness: error: ") and str(db) in err and "is not an SQLite database" in err
    assert err.count("\n") == 1 and folder_state(tmp_path) == before

"""Issue 20, items 7 and 13: every opening of a store checked the same way.

A target SQLite keeps nothing of (``:memory:``, a ``file:`` URI such as ``file:x?mode=memory``, an empty path) is
refused with exit 2 and a line saying why, by every command and by the API (results store, sweep store, read-only
openings, :func:`gear_harness.load`); a sweep store whose stored point cannot be read is one message naming the
file, exit 2, and the file is left byte for byte as it was; a full disk while a point is stored is one message
naming the file (exit 1: the environment), the points stored before it kept.
"""

from __future__ import annotations

import hashlib
import json
import re
import sqlite3
from pathlib import Path

import pytest

import gear_harness
from gear_harness import cli
from gear_harness.points import PointStore
from gear_harness.sqlite_file import SQLiteFile, StoreError, open_readonly
from gear_harness.store import Store
from gear_harness.studies.sweep_store import SweepStore

#: a sweep of three short points (about a second)
SWEEP = ["sweep", "--from", "0.4", "--to", "0.5", "--step", "0.05", "--settle", "5", "--periods", "4",
         "--direction", "up"]
NOT_FILES = [":memory:", "file:x?mode=memory", "file::memory:?cache=shared", ""]


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_error_line(err: str) -> str:
    """The one error line of ``err``, a sweep's `k/N points` progress lines aside (cli.studies.PointProgress)."""
    lines = [line for line in err.strip().splitlines() if not re.match(r"gear-harness: \d+/\d+ points", line)]
    assert len(lines) == 1, err
    assert lines[0].startswith("gear-harness: error: ") and "internal error" not in lines[0], err
    return lines[0]


@pytest.mark.parametrize("target", NOT_FILES)
@pytest.mark.parametrize("opening", ["results", "results read-only", "points", "sweeps", "sweeps read-only",
                                     "open_readonly", "load"])
def test_a_target_that_keeps_nothing_is_refused_by_every_opening(tmp_path, monkeypatch, target, opening):
    monkeypatch.chdir(tmp_path)
    open_it = {"results": lambda: Store(target), "results read-only": lambda: Store(target, readonly=True),
               "points": lambda: PointStore(target), "sweeps": lambda: SweepStore(target),
               "sweeps read-only": lambda: SweepStore(target, readonly=True),
               "open_readonly": lambda: open_readonly(target, (Store, PointStore)),
               "load": lambda: gear_harness.load(target)}[opening]
    with pytest.raises(StoreError) as caught:
        store = open_it()
        if isinstance(store, SQLiteFile):
            store.close()
    assert caught.value.exit_code == 2
    assert repr(target) in str(caught.value)
    assert ("nothing would be kept" in str(caught.value)) or (target == "" and "is empty" in str(caught.value))
    assert list(tmp_path.iterdir()) == []  # nothing created, not even results/


@pytest.mark.parametrize("target", [":memory:", "file:x?mode=memory"])
@pytest.mark.parametrize("command", [
    ["run", "-m", "rk4", "--h", "0.01", "--repeats", "1", "--time-budget", "0.01"],
    SWEEP,
    ["report", "--name", "memory"],
    ["export", "--out", "out.csv"],
])
def test_the_commands_refuse_a_database_in_memory_with_exit_2(tmp_path, monkeypatch, capsys, target, command):
    monkeypatch.chdir(tmp_path)
    assert cli.main([*command, "--db", target]) == 2
    out, err = capsys.readouterr()
    line = _one_error_line(err)
    assert target in line and "nothing would be kept" in line
    assert out == ""  # nothing ran: no "1 run (1 ok)"
    assert list(tmp_path.iterdir()) == []


def test_sweep_refuses_an_empty_db_instead_of_writing_the_default_store(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main([*SWEEP, "--db", ""]) == 2
    assert "is empty" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "results").exists()


@pytest.fixture(scope="module")
def sweep_store(tmp_path_factory) -> Path:
    """A sweep store of three points, made by the command line."""
    path = tmp_path_factory.mktemp("sweep") / "sweeps.sqlite"
    assert cli.main([*SWEEP, "--db", str(path)]) == 0
    with PointStore(path, readonly=True) as store:
        assert sum(len(store.records(key)) for key in store.keys()) == 3
    return path


def _edit_points(path: Path, change) -> None:
    conn = sqlite3.connect(path)
    for key, index, text in conn.execute("SELECT sweep_key, idx, point FROM sweep_points").fetchall():
        conn.execute("UPDATE sweep_points SET point = ? WHERE sweep_key = ? AND idx = ?",
                     (change(json.loads(text)), key, index))
    conn.commit()
    conn.close()


def _without(field: str):
    def change(point: dict) -> str:
        point.pop(field, None)
        return json.dumps(point)

    return change


@pytest.mark.parametrize("damage, said", [
    (lambda point: '{"index": 0, "status": "ok", ', "not valid JSON"),
    (lambda point: "[1, 2]", "not a JSON object"),
    (_without("start_state"), "no field 'start_state'"),
])
def test_a_sweep_over_a_store_with_an_unreadable_point_names_it_and_leaves_the_file_as_it_was(
        tmp_path, capsys, sweep_store, damage, said):
    db = tmp_path / "sweeps.sqlite"
    db.write_bytes(sweep_store.read_bytes())
    _edit_points(db, damage)
    before = _digest(db)
    for command in (SWEEP, ["export", "--out", str(tmp_path / "out.csv")]):
        code = cli.main([*command, "--db", str(db)])
        err = capsys.readouterr().err
        if command is SWEEP or said != "no field 'start_state'":  # export shows the fields there are
            assert code == 2, err
            line = _one_error_line(err)
            assert str(db) in line and said in line
        assert _digest(db) == before  # byte for byte: not even SQLite's change counter moved
        assert sorted(p.name for p in tmp_path.iterdir()) in (["sweeps.sqlite"], ["out.csv", "sweeps.sqlite"])


def test_a_store_opened_for_writing_and_only_read_is_left_byte_for_byte(tmp_path, sweep_store):
    db = tmp_path / "sweeps.sqlite"
    db.write_bytes(sweep_store.read_bytes())
    before = _digest(db)
    with PointStore(db) as store:
        assert store.keys()
    assert _digest(db) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweeps.sqlite"]
    with PointStore(db) as store:  # a write still puts it in write-ahead-log mode, and closing takes it back
        key = store.keys()[0]
        index, text = store.indexed_records(key)[0]
        store.put(key, index, 0.4, "ok", text)
        assert store.conn.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    with open(db, "rb") as file:
        assert file.read(20)[18:20] == b"\x01\x01"  # a rollback journal at rest


class _FullDisk:
    """A connection whose inserts fail as SQLite's do on a full disk (``error``; "disk I/O error" past a
    file-size limit)."""

    def __init__(self, conn: sqlite3.Connection, error: str):
        self._conn = conn
        self._error = error

    def execute(self, sql: str, *args):
        if sql.lstrip().upper().startswith("INSERT"):
            raise sqlite3.OperationalError(self._error)
        return self._conn.execute(sql, *args)

    def __getattr__(self, name: str):
        return getattr(self._conn, name)


@pytest.mark.parametrize("error, said", [("database or disk is full", "disk is full"),
                                         ("disk I/O error", "a full disk, a file-size limit")])
def test_a_full_disk_while_a_sweep_stores_a_point_is_one_line_naming_the_file(tmp_path, monkeypatch, capsys, error,
                                                                             said):
    db = tmp_path / "sweeps.sqlite"
    real_put = PointStore.put
    calls = []

    def put(self, *args, **kwargs):
        calls.append(args)
        if len(calls) == 2:  # the second point finds the disk full
            self.conn = _FullDisk(self.conn, error)
        return real_put(self, *args, **kwargs)

    monkeypatch.setattr(PointStore, "put", put)
    assert cli.main([*SWEEP, "--db", str(db)]) == 1  # the environment's fault
    line = _one_error_line(capsys.readouterr().err)
    assert str(db) in line and said in line
    with PointStore(db, readonly=True) as store:  # the point stored before is kept, intact
        assert [index for key in store.keys() for index, _ in store.indexed_records(key)] == [0]

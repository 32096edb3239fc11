"""The store faced with damaged, foreign, read-only, full and locked databases (issue 8, items 2 and 3),
its text cleaning, and the claims that keep two runs on one database from running one cell twice
(item 11). A file the store refuses is left byte for byte as it was, with nothing added beside it."""

import datetime as dt
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest
from store_checks import folder_state, refused

from gear_harness.store import SCHEMA_VERSION, Owner, SchemaError, Store, StoreError, process_start


def _row(key, **extra):
    return {"key": key, "problem": "p", "method": "m", "setting": "rtol=1e-06", "status": "ok", "rtol": 1e-6,
            "h": None, "problem_hash": "ph", "method_hash": "mh", "reference_hash": "none", "message": "", **extra}


def _store_with_rows(db, n=3, **extra):
    with Store(db) as store:
        run_id = store.start_run({"git_commit": "abc"})
        for i in range(n):
            store.put(_row(f"k{i}", **extra), run_id)
    return run_id


def _refused(path, exit_code, *words, readonly=(False, True), opener=Store):
    return refused(opener, path, exit_code, *words, readonly=readonly)


# ---------------------------------------------------------------------------------------------
# A. Files that are not (usable) results databases
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("content", [b"hello, world\n" * 40, b"SQLite format 3\x00", os.urandom(4096),
                                     b"SQLite format 3\x00" + b"\xff" * 4080])
def test_a_file_that_is_not_an_sqlite_database_is_refused_and_left_as_it_was(tmp_path, content):
    db = tmp_path / "results.sqlite"
    db.write_bytes(content)
    _refused(db, 2, "is not an SQLite database", "use another --db")


def test_a_truncated_store_is_refused_and_left_as_it_was(tmp_path):
    db = tmp_path / "results.sqlite"
    _store_with_rows(db, n=40, message="x" * 2000)
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 2])
    _refused(db, 2, "is truncated")


def test_a_damaged_store_is_refused_and_left_as_it_was(tmp_path):
    """Page 1 intact, the other pages overwritten: SQLite's "database disk image is malformed"."""
    db = tmp_path / "results.sqlite"
    _store_with_rows(db, n=20, message="x" * 2000)
    data = bytearray(db.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    data[page:] = b"\xa5" * (len(data) - page)
    db.write_bytes(bytes(data))
    _refused(db, 2, "is damaged", "malformed")


def test_a_store_with_a_zeroed_last_page_is_refused_before_it_is_written(tmp_path):
    """The schema pages are intact, a data page is not: found by quick_check before the file is changed
    (before the fix, the switch to write-ahead-log mode changed the file, then reading failed)."""
    from gear_harness.runner import Matrix, RunOptions, run_matrix

    db = tmp_path / "results.sqlite"
    run_matrix(Matrix(problems=["dahlquist"], methods=["rk4", "scipy-rk45"], rtols=(1e-4, 1e-6)), db=db,
               options=RunOptions(repeats=1, time_budget=0.01), progress=False)
    data = bytearray(db.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    data[-page:] = bytes(page)
    db.write_bytes(bytes(data))
    _refused(db, 2, "is damaged", readonly=(False,))


def _foreign_results(conn):
    conn.execute("CREATE TABLE results (id INTEGER PRIMARY KEY, score REAL)")
    conn.execute("INSERT INTO results VALUES (1, 0.5)")


def _foreign_others(conn):
    conn.execute("CREATE TABLE users (name TEXT)")
    conn.execute("CREATE TABLE orders (id INTEGER)")


def _foreign_meta(conn):
    conn.execute("CREATE TABLE meta (name TEXT, data BLOB)")
    conn.execute("CREATE TABLE runs (x)")
    conn.execute("CREATE TABLE results (x)")


@pytest.mark.parametrize("journal", ["delete", "wal"])
@pytest.mark.parametrize("make", [_foreign_results, _foreign_others, _foreign_meta])
def test_a_foreign_sqlite_database_is_refused_and_nothing_added(tmp_path, make, journal):
    db = tmp_path / "theirs.sqlite"
    conn = sqlite3.connect(db, isolation_level=None)
    conn.execute(f"PRAGMA journal_mode={journal}")
    make(conn)
    conn.close()
    assert sorted(os.listdir(tmp_path)) == ["theirs.sqlite"]  # a WAL database at rest: no log beside it
    message = _refused(db, 2, "is an SQLite database not written by gear-harness (tables: ", "use another --db")
    with sqlite3.connect(db) as conn:
        tables = sorted(n for (n,) in conn.execute("SELECT name FROM sqlite_master WHERE type='table'"))
    assert ", ".join(tables) in message


@pytest.mark.parametrize("value", ["two", "2.5", ""])
def test_a_schema_version_that_is_not_an_integer_is_refused(tmp_path, value):
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (value,))
    _refused(db, 2, "not an integer", repr(value))


def test_another_schema_version_is_a_schema_error_with_exit_code_2(tmp_path):
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE meta SET value = '999' WHERE key = 'schema_version'")
    for readonly in (False, True):
        with pytest.raises(SchemaError, match="schema version 999") as caught:
            Store(db, readonly=readonly)
        assert isinstance(caught.value, StoreError) and caught.value.exit_code == 2


def test_a_folder_or_a_path_under_a_file_is_refused(tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    _refused(folder, 2, "is a folder")
    (tmp_path / "notes.txt").write_text("a file")
    _refused(tmp_path / "notes.txt" / "results.sqlite", 2, "notes.txt is a file, not a folder")
    _refused(tmp_path / "notes.txt" / "deeper" / "results.sqlite", 2, "notes.txt is a file, not a folder")
    assert sorted(os.listdir(tmp_path)) == ["notes.txt", "results"]


def test_an_empty_or_missing_file_is_a_new_store(tmp_path):
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    _store_with_rows(empty)
    missing = tmp_path / "new" / "deeper" / "results.sqlite"
    _store_with_rows(missing)
    for db in (empty, missing):
        with Store(db, readonly=True) as store:
            assert list(store.frame()["key"]) == ["k0", "k1", "k2"]
    assert sorted(os.listdir(missing.parent)) == ["results.sqlite"]  # at rest: one file


def test_a_read_only_file_or_folder_is_refused_for_a_run(tmp_path, monkeypatch):
    """Whoever runs the tests (root ignores file modes): the store asks os.access, as a user would see."""
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    read_only = {db}
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: (Path(p) not in read_only or not mode & os.W_OK)
                        and real_access(p, mode, **kw))
    _refused(db, 1, "is read-only: the file cannot be written", readonly=(False,))
    read_only = {tmp_path}
    _refused(db, 1, f"is read-only: its folder {tmp_path} cannot be written", readonly=(False,))
    _refused(tmp_path / "sub" / "new.sqlite", 1, "is read-only", readonly=(False,))
    with Store(db, readonly=True) as store:  # reading needs neither
        assert len(store.frame()) == 3


def test_a_full_disk_keeps_the_rows_stored_so_far(tmp_path):
    db = tmp_path / "results.sqlite"
    store = Store(db)
    run_id = store.start_run({})
    for i in range(3):
        store.put(_row(f"k{i}"), run_id)
    pages = store.conn.execute("PRAGMA page_count").fetchone()[0]
    store.conn.execute(f"PRAGMA max_page_count={pages}")  # SQLite answers SQLITE_FULL beyond it
    with pytest.raises(StoreError) as caught:
        store.put(_row("big", message="x" * 200_000), run_id)
    assert caught.value.exit_code == 1 and "the disk is full" in str(caught.value) and str(db) in str(caught.value)
    assert store.claim("k9", run_id, 0)  # the store is still usable
    store.close()
    with Store(db, readonly=True) as again:
        assert list(again.frame()["key"]) == ["k0", "k1", "k2"]


def test_no_space_for_the_folder_is_an_environment_error(tmp_path, monkeypatch):
    def full(self, *args, **kwargs):
        raise OSError(28, "No space left on device", str(self))

    monkeypatch.setattr(Path, "mkdir", full)
    _refused(tmp_path / "new" / "results.sqlite", 1, "the disk is full", readonly=(False,))


@pytest.mark.parametrize("journal", ["wal", "delete"])
def test_a_database_locked_beyond_the_timeout(tmp_path, journal):
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    other = sqlite3.connect(db, isolation_level=None)
    other.execute(f"PRAGMA journal_mode={journal}")
    other.execute("BEGIN EXCLUSIVE")
    try:
        readers_wait = journal == "delete"  # in a rollback journal, a writer's exclusive lock stops readers too
        _refused(db, 1, "is locked by another process", "0.1 s", readonly=(False, True) if readers_wait else (False,))
    finally:
        other.execute("ROLLBACK")
        other.close()
    store = Store(db, timeout=0.1)
    run_id = store.start_run({})
    other = sqlite3.connect(db, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    with pytest.raises(StoreError, match="is locked by another process") as caught:
        store.put(_row("k9"), run_id)
    assert caught.value.exit_code == 1
    other.execute("ROLLBACK")
    other.close()
    store.put(_row("k9"), run_id)
    assert len(store.frame()) == 4
    store.close()


# ---------------------------------------------------------------------------------------------
# B. Read-only mode
# ---------------------------------------------------------------------------------------------


def test_read_only_a_missing_database_creates_nothing(tmp_path):
    db = tmp_path / "nowhere" / "results.sqlite"
    _refused(db, 2, "no results database at", "run `gear-harness run` first or give --db", readonly=(True,))
    assert not db.parent.exists()
    (tmp_path / "empty.sqlite").touch()
    _refused(tmp_path / "empty.sqlite", 2, "empty", readonly=(True,))


def _to_wal_at_rest(db):
    """As an older harness left its databases: in write-ahead-log mode, with no log beside it."""
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA journal_mode=WAL").fetchone() == ("wal",)
    conn.close()
    assert not Path(f"{db}-wal").exists()


@pytest.mark.parametrize("at_rest", ["rollback", "wal"])
def test_read_only_reads_and_changes_nothing(tmp_path, at_rest):
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    if at_rest == "wal":
        _to_wal_at_rest(db)
    before = folder_state(tmp_path)
    with Store(db, readonly=True) as store:
        assert list(store.frame()["key"]) == ["k0", "k1", "k2"]
        assert set(store.finished()) == {"k0", "k1", "k2"} and store.last_run_id() == 1
        assert store.provenance()[1]["git_commit"] == "abc" and store.running().empty
        for write in (lambda: store.start_run({}), lambda: store.put(_row("k9"), 1),
                      lambda: store.claim("k9", 1, 0), lambda: store.release(1)):
            with pytest.raises(StoreError, match="is open read-only"):
                write()
    assert folder_state(tmp_path) == before


def test_read_only_while_a_run_writes(tmp_path):
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    _to_wal_at_rest(db)
    reader = Store(db, readonly=True)  # no log beside it: read as immutable
    assert len(reader.frame()) == 3
    writer = Store(db)
    run_id = writer.start_run({})
    writer.put(_row("k3"), run_id)
    assert list(reader.frame()["key"]) == ["k0", "k1", "k2", "k3"]  # the writer's log is read
    files = sorted(os.listdir(tmp_path))
    with Store(db, readonly=True) as second:
        assert len(second.frame()) == 4 and list(second.running()["key"]) == []
    assert sorted(os.listdir(tmp_path)) == files
    reader.close()
    writer.close()
    assert sorted(os.listdir(tmp_path)) == ["results.sqlite"]


def test_a_run_on_a_store_left_in_wal_mode_by_an_older_harness(tmp_path):
    """Read as immutable to be checked, then written as usual; at rest again as one file."""
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    _to_wal_at_rest(db)
    with Store(db) as store:
        assert len(store.frame()) == 3 and store.provenance()[1]["git_commit"] == "abc"
        store.put(_row("k3"), store.start_run({}))
    assert sorted(os.listdir(tmp_path)) == ["results.sqlite"]
    assert db.read_bytes()[18:20] == b"\x01\x01"  # a rollback journal: readers need no file beside it
    with Store(db, readonly=True) as store:
        assert len(store.frame()) == 4


#: the user the read-only checks run as when the tests run as root, whom file modes do not stop: nobody
NOBODY = 65534

#: Opens each database read-only and for a run, as the user ``sys.argv[1]``. It imports the store first and only
#: then, when that user is not the one running it, drops to it: another user need not reach the checkout or the
#: venv, which may sit in a folder private to whoever cloned them (``mktemp -d``, a private home). What is still
#: imported after the drop is reported, since that import would fail in such a clone only.
NOT_ROOT_SCRIPT = textwrap.dedent(
    """
    import importlib.util, json, os, sys
    from gear_harness.store import Store, StoreError
    # pandas >= 3 backs its strings with pyarrow when it is installed (the dev extra installs it for Parquet) and
    # imports these two on the first frame: loaded here, before the drop, as the harness's own modules are
    if importlib.util.find_spec("pyarrow") is not None:
        import pyarrow.pandas_compat, pyarrow.vendored.version
    uid, paths = int(sys.argv[1]), sys.argv[2:]
    if uid != os.geteuid():
        try:
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
        except OSError as exc:
            print(json.dumps({"cannot become": f"uid {uid}: {exc}"}))
            sys.exit()
    imported = set(sys.modules)
    out = {}
    for path in paths:
        with Store(path, readonly=True) as store:
            out[path + " read"] = len(store.frame())
        try:
            Store(path).close()
            out[path + " write"] = "opened"
        except StoreError as exc:
            out[path + " write"] = [exc.exit_code, str(exc)]
    out["imported after the drop"] = sorted(set(sys.modules) - imported)
    print(json.dumps(out))
    """
)


@pytest.fixture
def shared_dir():
    """A folder another user can enter (pytest's tmp_path is private to whoever runs the tests). The checks
    start in it and name its files relative to it, so the folders above it need not be reachable."""
    folder = Path(tempfile.mkdtemp(prefix="gear-harness-store-"))
    folder.chmod(0o755)
    yield folder
    for path in [folder, *folder.rglob("*")]:
        if path.is_dir():
            path.chmod(0o755)
    shutil.rmtree(folder)


def test_read_only_on_a_database_the_user_can_only_read(shared_dir):
    """File 0444 in a folder 0555, and each alone: readable, never written, refused for a run (exit 1).
    Run as another user than root (``nobody``) when the tests run as root, whom file modes do not stop; that
    user reads no file of the checkout or the venv (NOT_ROOT_SCRIPT), so the test runs wherever it is cloned."""
    paths = []
    for folder_mode, file_mode in ((0o555, 0o444), (0o755, 0o444), (0o555, 0o666)):
        folder = shared_dir / f"{folder_mode:o}-{file_mode:o}"
        folder.mkdir()
        for at_rest in ("rollback", "wal"):
            db = folder / f"{at_rest}.sqlite"
            _store_with_rows(db)
            if at_rest == "wal":
                _to_wal_at_rest(db)
            db.chmod(file_mode)
            paths.append(db.relative_to(shared_dir))
        folder.chmod(folder_mode)
    before = {p.parent: folder_state(shared_dir / p.parent) for p in paths}
    user = NOBODY if os.geteuid() == 0 else os.geteuid()
    done = subprocess.run([sys.executable, "-c", NOT_ROOT_SCRIPT, str(user), *map(str, paths)], capture_output=True,
                          text=True, cwd=shared_dir, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    if "cannot become" in out:
        pytest.skip(f"running as root, but cannot become another user, whom file modes stop: {out['cannot become']}")
    assert out.pop("imported after the drop") == [], "imported as another user: fails where the venv is private"
    for db in paths:
        assert out[f"{db} read"] == 3
        exit_code, message = out[f"{db} write"]
        assert exit_code == 1 and message.startswith(f"{db} is read-only: "), message
    assert {p.parent: folder_state(shared_dir / p.parent) for p in paths} == before


def _downgrade(db, version):
    """The store at ``db`` as schema ``version`` wrote it."""
    with sqlite3.connect(db) as conn:
        conn.execute("DROP TABLE claims")
        if version == 1:
            conn.execute("ALTER TABLE results DROP COLUMN reference_hash")
        conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(version),))


@pytest.mark.parametrize("version", [1, 2])
def test_an_older_store_is_read_as_it_is_and_migrated_for_a_run(tmp_path, version):
    db = tmp_path / "results.sqlite"
    _store_with_rows(db)
    _downgrade(db, version)
    before = folder_state(tmp_path)
    with Store(db, readonly=True) as store:
        frame = store.frame()
        assert list(frame["key"]) == ["k0", "k1", "k2"] and store.running().empty
        assert list(frame["reference_hash"]) == ["unrecorded" if version == 1 else "none"] * 3
    assert folder_state(tmp_path) == before
    with Store(db) as store:
        assert store.claim("k9", store.start_run({}), 0)
        assert list(store.running()["key"]) == ["k9"]
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT value FROM meta").fetchone() == (str(SCHEMA_VERSION),) == ("3",)


# ---------------------------------------------------------------------------------------------
# C. Clean text
# ---------------------------------------------------------------------------------------------


def test_text_is_cleaned_on_the_way_in_and_on_the_way_out(tmp_path):
    db = tmp_path / "results.sqlite"
    with Store(db) as store:
        run_id = store.start_run({"cpu": "fast \udcff"})
        store.put(_row("k0", message="bad \udcff and \x00 here", method="m\udcff", extra={"note": ["x\x00"]}), run_id)
        with sqlite3.connect(db) as conn:  # a row stored before cleaning
            text = json.dumps({**_row("k1"), "message": "old \udcff and \x00"})
            conn.execute("INSERT INTO results (key, problem, method, status, run_id, row) VALUES (?, ?, ?, ?, ?, ?)",
                         ("k1", "p", "m", "ok", run_id, text))
        frame = store.frame().set_index("key")
    assert frame.loc["k0", "message"] == "bad \ufffd and \ufffd here"
    assert frame.loc["k0", "method"] == "m\ufffd" and frame.loc["k0", "extra"] == {"note": ["x\ufffd"]}
    assert frame.loc["k1", "message"] == "old \ufffd and \ufffd"
    assert frame.loc["k0", "cpu"] == "fast \ufffd"
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT method FROM results WHERE key = 'k0'").fetchone() == ("m\ufffd",)


# ---------------------------------------------------------------------------------------------
# D. Claims
# ---------------------------------------------------------------------------------------------


def _hold(store, key, run_id, owner, started=None):
    """A claim row as another process would have written it."""
    started = started or dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    store.conn.execute("INSERT OR REPLACE INTO claims (key, run_id, pid, host, boot_id, pid_ns, pid_start, started) "
                       "VALUES (?, ?, ?, ?, ?, ?, ?, ?)", (key, run_id, *owner, started))


def _begin(store):
    """What the runner does: the snapshot, the run's id."""
    store.finished()
    since = store.last_run_id()
    return since, store.start_run({})


def test_last_run_id(tmp_path):
    with Store(tmp_path / "results.sqlite") as store:
        assert store.last_run_id() == 0
        first = store.start_run({})
        assert store.last_run_id() == first == 1 and store.start_run({}) == store.last_run_id() == 2


def test_claim_put_and_release(tmp_path):
    db = tmp_path / "results.sqlite"
    with Store(db) as first, Store(db) as second:
        since1, run1 = _begin(first)
        since2, run2 = _begin(second)
        assert first.claim("a", run1, since1) and first.claim("a", run1, since1)  # again: still ours
        assert first.claim("b", run1, since1) and first.claim("c", run1, since1)
        assert not second.claim("a", run2, since2)  # held by run 1, whose process (this one) lives
        first.put(_row("a"), run1)  # the row and the end of its claim, together
        assert sorted(first.running()["key"]) == ["b", "c"]
        assert not second.claim("a", run2, since2)  # finished by run 1 since run 2's snapshot
        first.put(_row("b", status="unavailable"), run1)  # a status that is retried
        assert second.claim("b", run2, since2)
        second.put(_row("c"), run2)  # run 2 did not hold c: run 1's claim stays
        assert first.release(run1) == 1 and list(first.running()["run_id"]) == [run2]
        assert second.release(run2) == 1 and first.running().empty


def test_a_cell_finished_by_a_run_that_began_before_the_snapshot_is_not_claimed(tmp_path):
    db = tmp_path / "results.sqlite"
    with Store(db) as first, Store(db) as second:
        since1, run1 = _begin(first)
        first.put(_row("stale"), run1)
        since2, run2 = _begin(second)  # sees "stale" (and will rerun it, say its method changed)
        first.put(_row("late"), run1)  # run 1, still going, finishes "late" after run 2's snapshot
        assert since2 == run1
        assert not second.claim("late", run2, since2)
        assert second.claim("stale", run2, since2)


def _process():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    for _ in range(100):
        start = process_start(proc.pid)
        if start is not None:
            return proc, start
    proc.kill()
    pytest.skip("no /proc/<pid>/stat here: a process's start time cannot be read")


@pytest.mark.parametrize("recorded", ["full", "pid and host only"])
def test_a_claim_whose_process_is_gone_is_taken_over(tmp_path, recorded):
    proc, start = _process()
    proc.kill()
    proc.wait()
    with Store(tmp_path / "results.sqlite") as store:
        since, run_id = _begin(store)
        if recorded == "full":
            _hold(store, "a", run_id - 1, Owner.current()._replace(pid=proc.pid, pid_start=start))
        else:
            store.conn.execute("INSERT INTO claims (key, run_id, pid, host) VALUES (?, ?, ?, ?)",
                               ("a", run_id - 1, proc.pid, os.uname().nodename))
        assert not store.running().set_index("key").loc["a", "alive"]
        assert store.claim("a", run_id, since)
        held = store.running().set_index("key").loc["a"]
        assert held["pid"] == os.getpid() and held["run_id"] == run_id and held["alive"]


def test_a_claim_whose_process_lives_is_refused_and_a_reused_pid_is_not(tmp_path):
    proc, start = _process()
    try:
        with Store(tmp_path / "results.sqlite") as store:
            since, run_id = _begin(store)
            owner = Owner.current()._replace(pid=proc.pid, pid_start=start)
            _hold(store, "a", run_id - 1, owner)
            assert not store.claim("a", run_id, since)
            assert list(store.running()["alive"]) == [True]
            # the same pid, another start time: the claim's process ended, another took its pid
            _hold(store, "a", run_id - 1, owner._replace(pid_start=str(int(start) - 1)))
            assert store.claim("a", run_id, since)
    finally:
        proc.kill()
        proc.wait()


def test_a_claim_from_another_host_holds_until_stale_after_and_a_reboot_ends_one(tmp_path):
    elsewhere = Owner(4242, "another-host.example", "boot", "pid:[1]", "77")
    now = dt.datetime.now(dt.timezone.utc)
    with Store(tmp_path / "results.sqlite") as store:
        since, run_id = _begin(store)
        _hold(store, "a", run_id - 1, elsewhere, (now - dt.timedelta(hours=2)).isoformat())
        assert not store.claim("a", run_id, since)
        assert store.claim("a", run_id, since, stale_after=3600)
        _hold(store, "b", run_id - 1, elsewhere, (now - dt.timedelta(days=2)).isoformat())
        assert store.claim("b", run_id, since)  # the default: a day
        # this host, but before its last boot: whatever the pid is now, the claim's process is gone
        _hold(store, "c", run_id - 1, Owner.current()._replace(boot_id="a boot before this one"))
        assert store.claim("c", run_id, since)
        # this host, another pid namespace (a container): its processes cannot be seen, as on another host
        _hold(store, "d", run_id - 1, Owner.current()._replace(pid_ns="pid:[0]", pid=1))
        assert not store.claim("d", run_id, since)


def test_a_reader_of_a_store_left_in_wal_mode_sees_what_a_later_run_writes(tmp_path):
    """A read-only store opened as immutable (a write-ahead-log file at rest, as an older harness left it)
    reads again when a writer has changed the file, instead of stale or "damaged" data."""
    db = tmp_path / "results.sqlite"
    with Store(db) as store:
        store.start_run({"n": 1})
    with sqlite3.connect(db) as conn:
        conn.execute("PRAGMA journal_mode=WAL")  # at rest in WAL mode, no log beside it
    reader = Store(db, readonly=True)
    try:
        assert sorted(reader.provenance()) == [1]
        with Store(db) as writer:  # a run starts and ends: the file changes under the reader
            writer.start_run({"n": 2})
        assert sorted(reader.provenance()) == [1, 2]
        with Store(db) as writer:
            writer.start_run({"n": 3})
            assert sorted(reader.provenance()) == [1, 2, 3]  # while the writer is open too
    finally:
        reader.close()

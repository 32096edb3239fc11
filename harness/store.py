"""The results store: an embedded SQLite database, one row per cell, committed as each cell ends.

Tables: ``meta`` (the schema version), ``runs`` (one row per invocation, with its provenance),
``results`` (one row per cell key; a rerun replaces the row, so there are never duplicates) and
``claims`` (the cells being run now, with the process running each). A result row is kept as JSON text
beside a few indexed columns; nothing is pickled. The columns ``problem_hash``, ``method_hash`` and
``reference_hash`` hold the row's fingerprints; rows whose fingerprints differ from the current ones are
*stale* (:mod:`gear_harness.fingerprint`): a resumed run runs them again. Text is cleaned
(:func:`gear_harness.text.clean_value`) on the way in and on the way out.

Schema versions: 1 had no ``reference_hash``, 2 no ``claims``. An older database is migrated in place
when opened for writing (1 to 2 to 3): its rows are kept, a version-1 row with ``reference_hash`` set to
``"unrecorded"`` (how such rows are judged is written in :mod:`gear_harness.fingerprint`). Opened read-only,
an older database is read as it is, never migrated.

Opening checks the file before anything is written to it or beside it: a path that is a folder, a file
that is not an SQLite database, is truncated, or is an SQLite database written by something else, is
refused with a :class:`StoreError` and left exactly as it was. Every failure opening or using a store is
a :class:`StoreError` naming the file; its ``exit_code`` is 2 when the user can fix the input (another
``--db``) and 1 when the environment is at fault (read-only, disk full, locked by another process).

While a store is open for writing it is in SQLite's write-ahead-log mode with a commit per row, so a run
killed outright loses only the cells that were in flight. The last writer to close it returns it to a
rollback journal, so that a database at rest is one file and a read-only open (``Store(path,
readonly=True)``, SQLite's ``mode=ro``) creates nothing beside it. A database left in write-ahead-log
mode with no log beside it (closed by an older harness) is read with ``immutable=1`` (it needs no log,
and creates none), reopened with ``mode=ro`` as soon as a writer's log appears.

Concurrent runs on one database share its cells through ``claims`` (:meth:`Store.claim`): a run claims a
cell just before running it, and a cell claimed by another live run, or finished by another run since
this one read the store, is not run again.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import json
import math
import os
import platform
import re
import sqlite3
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import pandas as pd

from .fingerprint import UNRECORDED_REFERENCE, Fingerprints
from .text import clean_text, clean_value

#: bump when the meaning or layout of stored rows changes (and add the migration from the previous one)
SCHEMA_VERSION = 3
DEFAULT_DB = Path("results") / "harness.sqlite"
#: statuses that do not count as finished: a later run tries those cells again
RETRY_STATUSES = frozenset({"unavailable", "interrupted"})
#: seconds after which a claim held by a process on another host (whose life cannot be checked) is abandoned
DEFAULT_STALE_AFTER = 24 * 3600.0
#: seconds an operation waits for another process's lock before it fails
DEFAULT_TIMEOUT = 30.0

_MAGIC = b"SQLite format 3\x00"
# SQLite's primary result codes (the low byte of an extended code)
_ERROR, _PERM, _BUSY, _LOCKED, _READONLY, _CORRUPT, _FULL, _CANTOPEN, _AUTH, _NOTADB = 1, 3, 5, 6, 8, 11, 13, 14, 23, 26
_CODES_BY_TEXT = (("file is not a database", _NOTADB), ("malformed", _CORRUPT), ("disk is full", _FULL),
                  ("locked", _BUSY), ("readonly", _READONLY), ("unable to open", _CANTOPEN),
                  ("no such", _ERROR))


class StoreError(RuntimeError):
    """A results database that cannot be opened or used. The message names the file and what is wrong;
    ``exit_code`` is 2 when the user can fix it (another path, a file that is not a results database) and
    1 when the environment is at fault (read-only, disk full, locked by another process)."""

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code


class SchemaError(StoreError):
    """The database was written by another schema version of the harness (exit code 2)."""

    def __init__(self, message: str):
        super().__init__(message, 2)


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def _clean(value: Any) -> Any:
    """JSON has no NaN/Inf: store them as strings and read them back as floats."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def _unclean(value: Any) -> Any:
    if value in ("nan", "inf", "-inf"):
        return float(value)
    return value


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


def _primary_code(exc: sqlite3.Error) -> int | None:
    code = getattr(exc, "sqlite_errorcode", None)  # Python 3.11+
    if code is None:
        text = str(exc).lower()
        code = next((c for words, c in _CODES_BY_TEXT if words in text), None)
    return None if code is None else code & 0xFF


def _store_error(path: Path, exc: BaseException, doing: str, timeout: float) -> StoreError:
    """The :class:`StoreError` that says what ``exc`` (raised while trying to ``doing``) means for ``path``."""
    if isinstance(exc, sqlite3.Error):
        code, text = _primary_code(exc), str(exc)
        if code == _NOTADB:
            return StoreError(f"{path} is not an SQLite database ({text}); use another --db", 2)
        if code == _CORRUPT:
            return StoreError(f"{path} is damaged ({text}); restore it from a copy or use another --db", 2)
        if code == _FULL:
            return StoreError(f"{path}: cannot {doing}, the disk is full ({text}); free some space and run "
                              "again (the rows stored so far are kept)", 1)
        if code in (_BUSY, _LOCKED):
            return StoreError(f"{path} is locked by another process ({text}) for more than {timeout:g} s; "
                              "cannot " + doing + "; wait for it to finish or use another --db", 1)
        if code in (_READONLY, _PERM, _AUTH):
            return StoreError(f"{path} is read-only: cannot {doing} ({text})", 1)
        if code == _CANTOPEN:
            return StoreError(f"{path} cannot be opened ({text}); check that it and its folder can be read "
                              "and written", 1)
        return StoreError(f"{path}: cannot {doing} ({type(exc).__name__}: {text})", 1)
    if isinstance(exc, OSError):
        reason = exc.strerror or str(exc)
        if exc.errno == errno.ENOSPC:
            return StoreError(f"{path}: cannot {doing}, the disk is full ({reason}); free some space and run "
                              "again", 1)
        if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
            return StoreError(f"{path} is read-only: cannot {doing} ({reason}: {exc.filename or path})", 1)
        if exc.errno in (errno.ENOTDIR, errno.EISDIR):
            return StoreError(f"{path}: cannot {doing} ({reason}: {exc.filename or path}); give --db a file "
                              "path in a folder", 2)
        return StoreError(f"{path}: cannot {doing} ({reason})", 1)
    return StoreError(f"{path}: cannot {doing} ({type(exc).__name__}: {exc})", 1)


# ---------------------------------------------------------------------------------------------
# Who holds a claim, and whether it is still alive
# ---------------------------------------------------------------------------------------------


def _read(path: str) -> str | None:
    try:
        with open(path, encoding="ascii", errors="replace") as file:
            return file.read().strip()
    except OSError:
        return None


def _proc_stat(pid: int) -> tuple[str, str] | None:
    """``(state, start time)`` of process ``pid`` from ``/proc/<pid>/stat`` (fields 3 and 22, the start time
    in clock ticks since boot), or None when there is no such process (or no ``/proc``)."""
    text = _read(f"/proc/{pid}/stat")
    if not text or ")" not in text:
        return None
    fields = text[text.rindex(")") + 1:].split()  # the name, in parentheses, may hold spaces
    return (fields[0], fields[19]) if len(fields) > 19 else None


def process_start(pid: int) -> str | None:
    """The start time of process ``pid`` (clock ticks since boot, as text), None when unknown: with the
    pid, it names one process, even after the pid is reused."""
    found = _proc_stat(pid)
    return None if found is None else found[1]


class Owner(NamedTuple):
    """The process holding a claim: ``pid`` on ``host``, ``boot_id`` (``/proc/sys/kernel/random/boot_id``)
    and ``pid_ns`` (its pid namespace) telling one boot and one container from another, ``pid_start``
    (:func:`process_start`) one process from a later one with the same pid. Each but ``pid`` and ``host``
    may be None (unknown), which counts as matching."""

    pid: int
    host: str
    boot_id: str | None
    pid_ns: str | None
    pid_start: str | None

    @classmethod
    def current(cls) -> Owner:
        """This process."""
        try:
            pid_ns = os.readlink("/proc/self/ns/pid")
        except OSError:
            pid_ns = None
        return cls(os.getpid(), platform.node(), _read("/proc/sys/kernel/random/boot_id"), pid_ns,
                   process_start(os.getpid()))


def _same(a: str | None, b: str | None) -> bool:
    return a is None or b is None or a == b


def _pid_alive(pid: int, start: str | None) -> bool:
    """Process ``pid`` exists, is not a zombie and, when ``start`` is known, started then."""
    if pid is None or pid <= 0:
        return False
    if os.path.exists("/proc/self/stat"):
        found = _proc_stat(pid)
        if found is None or found[0] in ("Z", "X"):
            return False
        return start is None or found[1] == start
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def owner_alive(owner: Owner, started: str | None, stale_after: float = DEFAULT_STALE_AFTER) -> bool:
    """Whether the claim ``owner`` took at ``started`` (ISO time) is still held.

    On this machine (same host name, same boot, same pid namespace) the owner is alive when its pid
    exists with the same start time. On this host after a reboot it is dead. On another host (or in
    another pid namespace), whose processes cannot be seen, it is assumed alive until its claim is
    ``stale_after`` seconds old."""
    here = Owner.current()
    if owner.host == here.host:
        if not _same(owner.boot_id, here.boot_id):
            return False
        if _same(owner.pid_ns, here.pid_ns):
            return _pid_alive(owner.pid, owner.pid_start)
    try:
        taken = _dt.datetime.fromisoformat(started or "")
    except ValueError:
        return False
    if taken.tzinfo is None:
        taken = taken.replace(tzinfo=_dt.timezone.utc)
    return (_dt.datetime.now(_dt.timezone.utc) - taken).total_seconds() < stale_after


# ---------------------------------------------------------------------------------------------
# The store
# ---------------------------------------------------------------------------------------------


def _sibling(path: Path, suffix: str) -> Path:
    return path.with_name(path.name + suffix)


class Store:
    """A results database at ``path``.

    ``Store(path)`` opens it for a run: a missing path (or an empty file) becomes a new store, created
    with its folder. ``Store(path, readonly=True)`` opens it for reading and never creates or changes
    anything; a missing path is a :class:`StoreError`, and the writing methods raise one too. Either
    raises :class:`StoreError` (:class:`SchemaError` for another schema version) when the file cannot be
    used, leaving it as it was. ``timeout``: seconds to wait for another process's lock."""

    def __init__(self, path: str | os.PathLike = DEFAULT_DB, readonly: bool = False,
                 timeout: float = DEFAULT_TIMEOUT):
        self.path = Path(path)
        self.readonly = readonly
        self.timeout = timeout
        self.conn: sqlite3.Connection | None = None
        self.version = SCHEMA_VERSION
        self._immutable = False
        self._wal_header = False
        self._stamp: tuple | None = None
        self._snapshot: dict[str, int] | None = None
        try:
            self._open()
        except BaseException:
            self._drop()
            raise

    # -- opening -----------------------------------------------------------------------------

    def _open(self) -> None:
        kind = self._check_path()
        if self.readonly:
            if kind == "missing":
                raise StoreError(f"no results database at {self.path}; run `gear-harness run` first or give --db", 2)
            if kind == "empty":
                raise StoreError(f"{self.path} is an empty file, not a results database yet; run `gear-harness run` "
                                 "first or give --db", 2)
            self.conn, self._immutable = self._connect_readonly()
            version = self._inspect(self.conn)
            if version is None:
                raise StoreError(f"{self.path} is an SQLite database with no tables, not a results database yet; "
                                 "run `gear-harness run` first or give --db", 2)
            self.version = version
            return
        if kind == "sqlite":
            probe, _ = self._connect_readonly()
            try:
                if self._inspect(probe) is not None:
                    self._check_intact(probe)
            finally:
                probe.close()
        self._check_writable(kind)
        with self._errors("create its folder"):
            self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._errors("open it"):
            self.conn = sqlite3.connect(self.path, timeout=self.timeout, isolation_level=None)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=NORMAL")
        self._create()

    def _check_path(self) -> str:
        """``"missing"``, ``"empty"`` (0 bytes) or ``"sqlite"``; a :class:`StoreError` when the path cannot
        hold a results database: a folder, under a file, not a regular file, not an SQLite file, truncated."""
        path = self.path
        with self._errors("look at it"):
            for parent in path.parents:
                if parent.exists():
                    if not parent.is_dir():
                        raise StoreError(f"{path}: {parent} is a file, not a folder; give --db a path in a folder", 2)
                    break
            if path.is_dir():
                raise StoreError(f"{path} is a folder, not a results database; give --db a file path, "
                                 f"e.g. {path / DEFAULT_DB.name}", 2)
            if not path.exists():
                return "missing"
            info = path.stat()
            if not stat.S_ISREG(info.st_mode):
                raise StoreError(f"{path} is not a regular file; give --db the path of a results database", 2)
            if info.st_size == 0:
                return "empty"
        with self._errors("read it"):
            with open(path, "rb") as file:
                header = file.read(100)
        if len(header) < 100 or not header.startswith(_MAGIC):
            raise StoreError(f"{path} is not an SQLite database (it does not begin with the SQLite header); "
                             "use another --db", 2)
        page_size = int.from_bytes(header[16:18], "big")
        page_size = 65536 if page_size == 1 else page_size
        if page_size < 512 or page_size & (page_size - 1) or header[18] not in (1, 2) or header[19] not in (1, 2):
            raise StoreError(f"{path} is not an SQLite database (its header is not valid); use another --db", 2)
        self._wal_header = header[18] == 2 or header[19] == 2
        pages = int.from_bytes(header[28:32], "big")
        # the page count in the header is valid when its "version valid for" matches the change counter; a
        # writer's log may hold newer pages, so the check is made only when there is none
        if (header[24:28] == header[92:96] and pages * page_size > info.st_size
                and not _sibling(path, "-wal").exists()):
            raise StoreError(f"{path} is truncated: its header counts {pages} pages of {page_size} bytes, the file "
                             f"holds {info.st_size} bytes; restore it from a copy or use another --db", 2)
        return "sqlite"

    def _connect_readonly(self) -> tuple[sqlite3.Connection, bool]:
        """A connection that writes nothing, and whether it is immutable: ``mode=ro``, or ``immutable=1`` for
        a write-ahead-log database with no log beside it (nobody is writing it; ``mode=ro`` would create the
        log and its index)."""
        immutable = self._wal_header and not _sibling(self.path, "-wal").exists()
        uri = self.path.absolute().as_uri() + ("?mode=ro&immutable=1" if immutable else "?mode=ro")
        self._stamp = self._file_stamp()
        with self._errors("open it for reading"):
            return sqlite3.connect(uri, uri=True, timeout=self.timeout, isolation_level=None), immutable

    def _file_stamp(self) -> tuple | None:
        """What changes when a writer changes the file (an immutable reader must then reopen it)."""
        try:
            st = self.path.stat()
        except OSError:
            return None
        return st.st_ino, st.st_size, st.st_mtime_ns

    def _inspect(self, conn: sqlite3.Connection) -> int | None:
        """The schema version of the database behind ``conn`` (None when it has no tables); a
        :class:`StoreError` when it is not a results database, a :class:`SchemaError` for an unknown version."""
        with self._errors("read its tables"):
            tables = sorted(name for (name,) in conn.execute(
                "SELECT name FROM sqlite_master WHERE type='table' AND name NOT LIKE 'sqlite_%'"))
        if not tables:
            return None
        foreign = StoreError(
            f"{self.path} is an SQLite database not written by gear-harness (tables: "
            f"{', '.join(tables[:10])}{', …' if len(tables) > 10 else ''}); use another --db", 2)
        if not {"meta", "runs", "results"} <= set(tables):
            raise foreign
        try:
            row = conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        except sqlite3.Error as exc:
            if _primary_code(exc) == _ERROR:  # "no such column": a meta table of another shape
                raise foreign from None
            raise self._error(exc, "read its schema version") from exc
        if row is None:
            raise foreign
        return self._version(row[0])

    def _check_intact(self, conn: sqlite3.Connection) -> None:
        """A :class:`StoreError` (exit 2) when SQLite's ``quick_check`` finds the file damaged: checked before
        a run writes to it, since a damaged page may only show once the file has been changed."""
        with self._errors("check it"):
            found = [text for (text,) in conn.execute("PRAGMA quick_check(5)")]
        if found != ["ok"]:
            raise StoreError(f"{self.path} is damaged (SQLite's quick_check: {'; '.join(found)[:300]}); restore it "
                             "from a copy or use another --db", 2)

    def _version(self, value: Any) -> int:
        if isinstance(value, int) or (isinstance(value, str) and re.fullmatch(r"\s*\d+\s*", value)):
            version = int(value)
        else:
            raise StoreError(f"{self.path}: its schema version (meta.schema_version) is {value!r}, not an integer; "
                             "the file is damaged or was not written by gear-harness; use another --db", 2)
        if not 1 <= version <= SCHEMA_VERSION:
            raise SchemaError(f"{self.path} has schema version {value}, this harness writes version "
                              f"{SCHEMA_VERSION}; use another --db or delete the file")
        return version

    def _check_writable(self, kind: str) -> None:
        path = self.path
        if kind != "missing" and not os.access(path, os.W_OK):
            raise StoreError(f"{path} is read-only: the file cannot be written; make it writable or use another "
                             "--db (a report only reads it)", 1)
        folder = next((p for p in path.parents if p.exists()), Path("."))
        if not os.access(folder, os.W_OK | os.X_OK):
            what = "its folder" if folder == path.parent else "the folder it would be created in,"
            raise StoreError(f"{path} is read-only: {what} {folder} cannot be written (SQLite keeps its log "
                             f"{path.name}-wal beside it); make it writable or use another --db", 1)

    def _create(self) -> None:
        # one write transaction: two processes opening an old file at once migrate it once
        with self._transaction("create its tables"):
            self.conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            row = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            if row is None:
                self.conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            else:
                version = self._version(row[0])
                while version < SCHEMA_VERSION:
                    _MIGRATIONS[version](self)
                    version += 1
                    self.conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(version),))
            self.conn.execute(
                "CREATE TABLE IF NOT EXISTS runs "
                "(run_id INTEGER PRIMARY KEY AUTOINCREMENT, started TEXT, provenance TEXT)"
            )
            self.conn.execute(
                """CREATE TABLE IF NOT EXISTS results (
                    key TEXT PRIMARY KEY, problem TEXT, method TEXT, setting TEXT, status TEXT,
                    problem_hash TEXT, method_hash TEXT, run_id INTEGER, finished TEXT, row TEXT,
                    reference_hash TEXT)"""
            )
            self.conn.execute("CREATE INDEX IF NOT EXISTS results_problem ON results (problem, method)")
            self._create_claims()
        self.version = SCHEMA_VERSION

    def _create_claims(self) -> None:
        self.conn.execute(
            """CREATE TABLE IF NOT EXISTS claims (
                key TEXT PRIMARY KEY, run_id INTEGER, pid INTEGER, host TEXT, boot_id TEXT, pid_ns TEXT,
                pid_start TEXT, started TEXT)"""
        )
        self.conn.execute("CREATE INDEX IF NOT EXISTS claims_run ON claims (run_id)")

    def _migrate_from_1(self) -> None:
        """Version 1 to 2: the ``reference_hash`` column, ``"unrecorded"`` in the rows stored so far."""
        self.conn.execute("ALTER TABLE results ADD COLUMN reference_hash TEXT")
        self.conn.execute("UPDATE results SET reference_hash = ?", (UNRECORDED_REFERENCE,))

    def _migrate_from_2(self) -> None:
        """Version 2 to 3: the ``claims`` table, empty."""
        self._create_claims()

    # -- plumbing ------------------------------------------------------------------------------

    def _error(self, exc: BaseException, doing: str) -> StoreError:
        return _store_error(self.path, exc, doing, self.timeout)

    @contextlib.contextmanager
    def _errors(self, doing: str) -> Iterator[None]:
        """SQLite's and the system's errors while trying to ``doing``, as a :class:`StoreError`."""
        try:
            yield
        except StoreError:
            raise
        except (sqlite3.Error, OSError) as exc:
            raise self._error(exc, doing) from exc

    @contextlib.contextmanager
    def _transaction(self, doing: str) -> Iterator[None]:
        """One write transaction (``BEGIN IMMEDIATE``), committed at the end, rolled back on any error."""
        if self.readonly:
            raise StoreError(f"{self.path} is open read-only: cannot {doing}", 2)
        with self._errors(doing):
            self.conn.execute("BEGIN IMMEDIATE")
            try:
                yield
                self.conn.execute("COMMIT")
            except BaseException:
                if self.conn.in_transaction:  # SQLite may have rolled back already (disk full, say)
                    with contextlib.suppress(sqlite3.Error):
                        self.conn.execute("ROLLBACK")
                raise

    def _reading(self, doing: str) -> contextlib.AbstractContextManager:
        """Errors while reading; first, a database read as immutable that a writer has opened since (its log
        is there now) is reopened with ``mode=ro``, which reads the log and takes SQLite's locks."""
        if self._immutable and (_sibling(self.path, "-wal").exists() or self._file_stamp() != self._stamp):
            self._reopen()
        return self._errors(doing)

    def _reopen(self) -> None:
        self.conn.close()
        self._wal_header = self._header_says_wal()
        self.conn, self._immutable = self._connect_readonly()

    def _header_says_wal(self) -> bool:
        try:
            with open(self.path, "rb") as file:
                header = file.read(20)
        except OSError:
            return self._wal_header
        return len(header) == 20 and (header[18] == 2 or header[19] == 2)

    def _fetchall(self, doing: str, query: str) -> list:
        """The rows of ``query``. A database read as immutable that a writer changed while it was read (it
        takes no locks) is read again, once, with fresh eyes: never reported as damaged for that."""
        for attempt in (1, 2):
            with self._reading(doing):
                try:
                    return self.conn.execute(query).fetchall()
                except sqlite3.DatabaseError:
                    if not self._immutable or attempt == 2:
                        raise
                    self._reopen()
        raise AssertionError("unreachable")

    def _drop(self) -> None:
        if self.conn is not None:
            with contextlib.suppress(sqlite3.Error):
                self.conn.close()
            self.conn = None

    def close(self) -> None:
        """Close the database; the last writer to close it returns it to a rollback journal (one file at rest)."""
        if self.conn is None:
            return
        if not self.readonly:
            # fails at once (busy) while another connection is open: the last one to close does it
            with contextlib.suppress(sqlite3.Error):
                self.conn.execute("PRAGMA busy_timeout=0")
                self.conn.execute("PRAGMA journal_mode=DELETE")
        try:
            with self._errors("close it"):
                self.conn.close()
        finally:
            self.conn = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- runs and results ------------------------------------------------------------------------

    def start_run(self, provenance: dict[str, Any]) -> int:
        """Record a new run with its provenance; returns its id."""
        text = json.dumps(clean_value(provenance), default=str)
        with self._transaction("record a new run"):
            cur = self.conn.execute("INSERT INTO runs (started, provenance) VALUES (?, ?)", (_now(), text))
        return int(cur.lastrowid)

    def last_run_id(self) -> int:
        """The id of the latest run recorded, 0 when there is none."""
        with self._reading("read its runs"):
            return int(self.conn.execute("SELECT COALESCE(MAX(run_id), 0) FROM runs").fetchone()[0])

    def put(self, row: dict[str, Any], run_id: int) -> None:
        """Store one finished cell (replacing an older row of the same key), committed at once, and release
        the claim this run held on it, in the same transaction. Every text of the row is cleaned first
        (:func:`gear_harness.text.clean_value`). A :class:`StoreError` (disk full, say) leaves the rows stored so
        far as they were."""
        row = clean_value(dict(row))
        text = json.dumps({k: _clean(v) for k, v in row.items()}, default=_json_default)
        with self._transaction(f"store the result of {row['key']}"):
            self.conn.execute(
                "INSERT OR REPLACE INTO results (key, problem, method, setting, status, problem_hash, method_hash, "
                "reference_hash, run_id, finished, row) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (row["key"], row.get("problem"), row.get("method"), row.get("setting"), row.get("status"),
                 row.get("problem_hash"), row.get("method_hash"), row.get("reference_hash"), run_id, _now(), text),
            )
            self.conn.execute("DELETE FROM claims WHERE key = ? AND run_id = ?", (row["key"], run_id))

    def _reference_column(self) -> str:
        return "reference_hash" if self.version >= 2 else f"'{UNRECORDED_REFERENCE}'"

    def finished(self) -> dict[str, tuple[Fingerprints, str]]:
        """``key -> (fingerprints, status)`` of every stored row. What it returns is the snapshot
        :meth:`claim` compares the store with."""
        rows = self._fetchall("read its results", f"SELECT key, problem_hash, method_hash, "
                                                  f"{self._reference_column()}, status, run_id FROM results")
        self._snapshot = {key: run_id for key, *_, run_id in rows}
        return {key: (Fingerprints(ph, mh, rh), status) for key, ph, mh, rh, status, _ in rows}

    def provenance(self) -> dict[int, dict[str, Any]]:
        rows = self._fetchall("read its runs", "SELECT run_id, provenance FROM runs")
        return {rid: clean_value(json.loads(p)) for rid, p in rows}

    def _stored(self, keys: Iterable[str] | None) -> Iterator[tuple[str, int, str, dict[str, Any]]]:
        """``(key, run_id, finished, row)`` of each stored row (of ``keys`` only, when given): the row as
        :meth:`put` stored it, text cleaned (:func:`gear_harness.text.clean_value`), its fingerprints from the
        columns, not the JSON (a migration sets them for old rows)."""
        wanted = None if keys is None else set(keys)
        query = (f"SELECT key, run_id, finished, problem_hash, method_hash, {self._reference_column()}, row "
                 "FROM results")
        for key, run_id, finished, problem_hash, method_hash, reference_hash, text in self._fetchall(
                "read its results", query):
            if wanted is not None and key not in wanted:
                continue
            data = clean_value({k: _unclean(v) for k, v in json.loads(text).items()})
            data.update(problem_hash=problem_hash, method_hash=method_hash, reference_hash=reference_hash)
            yield key, run_id, finished, data

    def rows(self, keys: Iterable[str]) -> dict[str, dict[str, Any]]:
        """The stored rows of ``keys`` (those stored), by key, as the runner made them: what :meth:`put` stored,
        to be extended and put again (a resumed run's later timing rounds)."""
        return {key: data for key, _, _, data in self._stored(keys)}

    def frame(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        """The stored rows as a tidy DataFrame (one row per cell), with run provenance columns; text cleaned
        (:func:`gear_harness.text.clean_value`), rows stored before cleaning included."""
        rows = [{**data, "run_id": run_id, "finished": finished} for _, run_id, finished, data in self._stored(keys)]
        frame = pd.DataFrame(rows)
        if frame.empty:
            return frame
        prov = self.provenance()
        for field in ("harness_version", "git_commit", "python", "numpy", "scipy", "scikits_odes", "sundials", "cpu"):
            frame[field] = [prov.get(rid, {}).get(field) for rid in frame["run_id"]]
        return frame.sort_values(["problem", "method", "rtol", "h"], na_position="last").reset_index(drop=True)

    # -- claims ------------------------------------------------------------------------------------

    def claim(self, key: str, run_id: int, since_run: int, stale_after: float = DEFAULT_STALE_AFTER) -> bool:
        """Claim the cell ``key`` for run ``run_id`` (held by this process) just before running it; False
        when it must not run here. In one write transaction:

        - False when another run has stored a row for ``key`` (status not in :data:`RETRY_STATUSES`) since
          this run read the store: a run after ``since_run`` (:meth:`last_run_id` before :meth:`start_run`),
          or any run other than the one whose row :meth:`finished` last returned for ``key`` on this
          :class:`Store` (a run that began before this one, and is still going, counts too);
        - False when another run's claim on ``key`` is held by a live owner (:func:`owner_alive`: on this
          machine its process still runs, with the same start time; on another host, until ``stale_after``
          seconds after the claim);
        - otherwise the claim is taken (an abandoned one replaced) and True returned.

        :meth:`put` releases the claim with the row; :meth:`release` drops what is left of a run's."""
        key = clean_text(key)
        with self._transaction(f"claim {key}"):
            stored = self.conn.execute("SELECT run_id, status FROM results WHERE key = ?", (key,)).fetchone()
            if stored is not None and stored[0] != run_id and stored[1] not in RETRY_STATUSES:
                seen = None if self._snapshot is None else self._snapshot.get(key)
                if stored[0] > since_run or (self._snapshot is not None and seen != stored[0]):
                    return False
            held = self.conn.execute("SELECT run_id, pid, host, boot_id, pid_ns, pid_start, started FROM claims "
                                     "WHERE key = ?", (key,)).fetchone()
            if held is not None and held[0] != run_id and owner_alive(Owner(*held[1:6]), held[6], stale_after):
                return False
            me = Owner.current()
            self.conn.execute(
                "INSERT OR REPLACE INTO claims (key, run_id, pid, host, boot_id, pid_ns, pid_start, started) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)", (key, run_id, *me, _now()))
        return True

    def release(self, run_id: int) -> int:
        """Drop every claim of run ``run_id`` (at the end of the run, however it ends); returns how many."""
        with self._transaction(f"release the claims of run {run_id}"):
            return self.conn.execute("DELETE FROM claims WHERE run_id = ?", (run_id,)).rowcount

    def running(self, stale_after: float = DEFAULT_STALE_AFTER) -> pd.DataFrame:
        """The claims held now, one row per cell being run: ``key, run_id, pid, host, started`` and ``alive``
        (:func:`owner_alive`; False for a claim abandoned by a process that died, which another run will
        take over). Empty (with those columns) for a database written before claims (schema version 2)."""
        columns = ["key", "run_id", "pid", "host", "started", "alive"]
        if self.version < 3:
            return pd.DataFrame(columns=columns)
        with self._reading("read its claims"):
            held = self.conn.execute("SELECT key, run_id, pid, host, boot_id, pid_ns, pid_start, started "
                                     "FROM claims ORDER BY started, key").fetchall()
        rows = [(key, run_id, pid, host, started, owner_alive(Owner(pid, host, boot, ns, start), started, stale_after))
                for key, run_id, pid, host, boot, ns, start, started in held]
        return pd.DataFrame(rows, columns=columns)


_MIGRATIONS = {1: Store._migrate_from_1, 2: Store._migrate_from_2}

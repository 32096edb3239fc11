"""The SQLite file under each store: opening it safely, its kind and schema version, its errors, its transactions.

A store of the harness (the results database, :class:`gear_harness.store.Store`; the sweep store,
:class:`gear_harness.points.PointStore`) is a subclass of :class:`SQLiteFile` that names its :class:`Kind`
(one of :data:`KINDS`: what it is called, the tables that mark it) and the schema version it writes, and
creates its tables. A file is marked as a store of the harness by a ``meta`` table whose ``schema_version``
row holds an integer and by its kind's tables; nothing else is written to mark it. A store of one kind
given where another is wanted is refused with a message naming what it is (:class:`OtherKindError`);
:func:`open_readonly` opens a file as whichever of the given kinds it is.

Opening checks the file before anything is written to it or beside it: a target that is not a file (SQLite's
``:memory:``, a ``file:`` URI, an empty path: nothing would be kept) is refused, as is a path that is a folder, a file
that is not an SQLite database, is truncated, damaged (SQLite's ``quick_check``, before a write), or is an
SQLite database written by something else (or a store of another kind), is refused with a
:class:`StoreError` and left exactly as it was. Every failure opening or using a store is a
:class:`StoreError` naming the file; its ``exit_code`` is 2 when the user can fix the input (another
``--db``) and 1 when the environment is at fault (read-only, disk full, locked by another process).

While a store is open for writing it is in SQLite's write-ahead-log mode from its first write on (a store opened
for writing and only read, say by a command that then stops at a damaged record, is left byte for byte as it was),
each write one transaction (:meth:`SQLiteFile._transaction`, committed at its end), so a process killed outright
loses only what was in flight. The last writer to close it returns it to a rollback journal, so that a database at
rest is one file and a read-only open (``readonly=True``, SQLite's ``mode=ro``) creates nothing beside it. A
database left in write-ahead-log mode with no log beside it (closed by an older harness) is read with
``immutable=1`` (it needs no log, and creates none), reopened with ``mode=ro`` as soon as a writer's log appears.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import sqlite3
import stat
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

#: seconds an operation waits for another process's lock before it fails
DEFAULT_TIMEOUT = 30.0

_MAGIC = b"SQLite format 3\x00"
# SQLite's primary result codes (the low byte of an extended code)
_ERROR, _PERM, _BUSY, _LOCKED, _READONLY, _IOERR, _CORRUPT, _FULL, _CANTOPEN, _AUTH, _NOTADB = (
    1, 3, 5, 6, 8, 10, 11, 13, 14, 23, 26)
_CODES_BY_TEXT = (("file is not a database", _NOTADB), ("malformed", _CORRUPT), ("disk is full", _FULL),
                  ("locked", _BUSY), ("readonly", _READONLY), ("unable to open", _CANTOPEN), ("i/o error", _IOERR),
                  ("no such", _ERROR))


class StoreError(RuntimeError):
    """A store that cannot be opened or used. The message names the file and what is wrong; ``exit_code``
    is 2 when the user can fix it (another path, a file that is not a store of this kind) and 1 when the
    environment is at fault (read-only, disk full, locked by another process)."""

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code


class SchemaError(StoreError):
    """The database was written by another schema version of the harness (exit code 2)."""

    def __init__(self, message: str):
        super().__init__(message, 2)


@dataclass(frozen=True)
class Kind:
    """What a store is. ``name``: how messages call it (``"results database"``); ``tables``: the tables
    that mark a file as one (with ``meta``); ``made_by``: the command that makes one, for the message about
    a missing one; ``file_name``: its usual file name, for the message about a folder given as its path."""

    name: str
    tables: frozenset[str]
    made_by: str
    file_name: str


#: the results database (:class:`gear_harness.store.Store`) and the sweep store
#: (:class:`gear_harness.points.PointStore`): every kind, so that a file of one given for another is named
RESULTS = Kind("results database", frozenset({"runs", "results"}), "gear-harness run", "harness.sqlite")
SWEEPS = Kind("sweep store", frozenset({"sweeps", "sweep_points"}), "gear-harness sweep", "sweeps.sqlite")
KINDS = (RESULTS, SWEEPS)


class OtherKindError(StoreError):
    """The file is a store of the harness of another kind (``kind``) than the one asked for (exit code 2)."""

    def __init__(self, message: str, kind: Kind):
        super().__init__(message, 2)
        self.kind = kind


def _primary_code(exc: sqlite3.Error) -> int | None:
    code = getattr(exc, "sqlite_errorcode", None)  # Python 3.11+
    if code is None:
        text = str(exc).lower()
        code = next((c for words, c in _CODES_BY_TEXT if words in text), None)
    return None if code is None else code & 0xFF


def store_error(path: Path, exc: BaseException, doing: str, timeout: float) -> StoreError:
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
        if code == _IOERR:  # a write past a file-size limit (EFBIG), a device that fails
            return StoreError(f"{path}: cannot {doing}, the system failed to write or read it ({text}: a full "
                              "disk, a file-size limit or a failing device); free some space and run again (the rows "
                              "stored so far are kept)", 1)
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


def check_target(path: str | os.PathLike, kind: Kind) -> Path:
    """``path`` as a :class:`~pathlib.Path`, when it names a file SQLite keeps; a :class:`StoreError` (exit code 2)
    naming it otherwise: an empty path, SQLite's ``:memory:`` (a database in memory, gone when the command ends)
    or a ``file:`` URI (which SQLite reads as one, in memory with ``mode=memory``; write ``./file:…`` for a file
    of that name), since a store that keeps nothing would lose every row it is given."""
    raw = os.fsdecode(os.fspath(path))
    if not raw.strip():
        raise StoreError(f"db={raw!r} is empty: give the path of a {kind.name} file, e.g. results/{kind.file_name}", 2)
    if raw == ":memory:":
        raise StoreError(f"db={raw!r} is SQLite's in-memory database: nothing would be kept once the command ends; "
                         f"give the path of a {kind.name} file, e.g. results/{kind.file_name}", 2)
    if raw.lower().startswith("file:"):
        raise StoreError(f"db={raw!r} is an SQLite URI, not a file path (SQLite may keep it in memory, and nothing "
                         f"would be kept); give the path of a {kind.name} file (./{raw} for a file of that name)", 2)
    return Path(raw)


def _sibling(path: Path, suffix: str) -> Path:
    return path.with_name(path.name + suffix)


class SQLiteFile:
    """An SQLite file of the harness at ``path``, of the kind the subclass names (:attr:`KIND`, one of
    :data:`KINDS`), in the schema version it writes (:attr:`SCHEMA_VERSION`; a file holds 1 to that).

    ``cls(path)`` opens it for writing: a missing path (or an empty file) becomes a new store, created with
    its folder; an older schema version is migrated in place (:attr:`MIGRATIONS`). ``cls(path,
    readonly=True)`` opens it for reading and never creates or changes anything; a missing path is a
    :class:`StoreError`, and the writing methods raise one too; an older version is read as it is. Either
    raises :class:`StoreError` (:class:`SchemaError` for another schema version, :class:`OtherKindError` for
    a store of another kind) when the file cannot be used, leaving it as it was. ``timeout``: seconds to wait
    for another process's lock. :attr:`version`: the schema version of the file as opened.

    A subclass sets :attr:`KIND`, :attr:`SCHEMA_VERSION`, :attr:`TABLES` (run in the write transaction that
    opens the file, after any migration) and, for a schema with older versions, :attr:`MIGRATIONS`."""

    KIND: ClassVar[Kind]
    SCHEMA_VERSION: ClassVar[int]
    #: the kind's tables and indexes, as ``CREATE … IF NOT EXISTS`` statements (a file missing one gets it)
    TABLES: ClassVar[tuple[str, ...]] = ()
    #: ``version -> function(store)`` taking the tables of that version to the next, in the opening transaction
    MIGRATIONS: ClassVar[dict[int, Callable[[Any], None]]] = {}

    def __init__(self, path: str | os.PathLike, readonly: bool = False, timeout: float = DEFAULT_TIMEOUT):
        self.path = check_target(path, self.KIND)
        self.readonly = readonly
        self.timeout = timeout
        self.conn: sqlite3.Connection | None = None
        self.version = self.SCHEMA_VERSION
        self._immutable = False
        self._wal_header = False
        self._stamp: tuple | None = None
        self._wal = False  # the connection (opened for writing) is in write-ahead-log mode
        try:
            self._open()
        except BaseException:
            self._drop()
            raise

    # -- opening -----------------------------------------------------------------------------

    def _open(self) -> None:
        kind = self._check_path()
        name, made_by = self.KIND.name, self.KIND.made_by
        if self.readonly:
            if kind == "missing":
                raise StoreError(f"no {name} at {self.path}; run `{made_by}` first or give --db", 2)
            if kind == "empty":
                raise StoreError(f"{self.path} is an empty file, not a {name} yet; run `{made_by}` "
                                 "first or give --db", 2)
            self.conn, self._immutable = self._connect_readonly()
            version = self._inspect(self.conn)
            if version is None:
                raise StoreError(f"{self.path} is an SQLite database with no tables, not a {name} yet; "
                                 f"run `{made_by}` first or give --db", 2)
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
            # write-ahead-log mode at the first write (:meth:`_transaction`): a file only read stays as it was
            self._wal = self.conn.execute("PRAGMA journal_mode").fetchone()[0].lower() == "wal"
            self.conn.execute("PRAGMA synchronous=NORMAL")
        self._create()

    def _check_path(self) -> str:
        """``"missing"``, ``"empty"`` (0 bytes) or ``"sqlite"``; a :class:`StoreError` when the path cannot
        hold a store: a folder, under a file, not a regular file, not an SQLite file, truncated."""
        path, name = self.path, self.KIND.name
        with self._errors("look at it"):
            for parent in path.parents:
                if parent.exists():
                    if not parent.is_dir():
                        raise StoreError(f"{path}: {parent} is a file, not a folder; give --db a path in a folder", 2)
                    break
            if path.is_dir():
                raise StoreError(f"{path} is a folder, not a {name}; give --db a file path, "
                                 f"e.g. {path / self.KIND.file_name}", 2)
            if not path.exists():
                return "missing"
            info = path.stat()
            if not stat.S_ISREG(info.st_mode):
                raise StoreError(f"{path} is not a regular file; give --db the path of a {name}", 2)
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
        :class:`StoreError` when it is not a store of this kind (an :class:`OtherKindError` when it is one of
        another kind), a :class:`SchemaError` for an unknown version."""
        with self._errors("read its tables"):
            tables = sorted(name for (name,) in conn.execute(
                "SELECT name FROM sqlite_master WHERE type='table' AND name NOT LIKE 'sqlite_%'"))
        if not tables:
            return None
        foreign = StoreError(
            f"{self.path} is an SQLite database not written by gear-harness (tables: "
            f"{', '.join(tables[:10])}{', …' if len(tables) > 10 else ''}); use another --db", 2)
        if not {"meta", *self.KIND.tables} <= set(tables):
            other = next((kind for kind in KINDS if kind != self.KIND and {"meta", *kind.tables} <= set(tables)),
                         None)
            if other is not None:
                raise OtherKindError(f"{self.path} is a {other.name}, not a {self.KIND.name}; use another --db",
                                     other)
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
        it is written, since a damaged page may only show once the file has been changed."""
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
        if not 1 <= version <= self.SCHEMA_VERSION:
            raise SchemaError(f"{self.path} has schema version {value}, this harness writes version "
                              f"{self.SCHEMA_VERSION}; use another --db or delete the file")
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
        # one write transaction: two processes opening an old file at once migrate it once; a file with every
        # table already there is not changed (the log mode is set at the first write)
        with self._transaction("create its tables", wal=False):
            self.conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            row = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            if row is None:
                self.conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(self.SCHEMA_VERSION),))
            else:
                version = self._version(row[0])
                while version < self.SCHEMA_VERSION:
                    self.MIGRATIONS[version](self)
                    version += 1
                    self.conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(version),))
            self._create_tables()
        self.version = self.SCHEMA_VERSION

    def _create_tables(self) -> None:
        """Create the kind's tables that are missing (:attr:`TABLES`), in the opening transaction."""
        for statement in self.TABLES:
            self.conn.execute(statement)

    # -- plumbing ------------------------------------------------------------------------------

    def _error(self, exc: BaseException, doing: str) -> StoreError:
        return store_error(self.path, exc, doing, self.timeout)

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
    def _transaction(self, doing: str, wal: bool = True) -> Iterator[None]:
        """One write transaction (``BEGIN IMMEDIATE``), committed at the end, rolled back on any error; the
        first one with ``wal`` puts the database in write-ahead-log mode (readers then read while it writes)."""
        if self.readonly:
            raise StoreError(f"{self.path} is open read-only: cannot {doing}", 2)
        with self._errors(doing):
            if wal and not self._wal:
                self._wal = self.conn.execute("PRAGMA journal_mode=WAL").fetchone()[0].lower() == "wal"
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

    def _fetchall(self, doing: str, query: str, parameters: tuple = ()) -> list:
        """The rows of ``query``. A database read as immutable that a writer changed while it was read (it
        takes no locks) is read again, once, with fresh eyes: never reported as damaged for that."""
        for attempt in (1, 2):
            with self._reading(doing):
                try:
                    return self.conn.execute(query, parameters).fetchall()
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
        if not self.readonly and self._wal:
            # fails at once (busy) while another connection is open: the last one to close does it
            with contextlib.suppress(sqlite3.Error):
                self.conn.execute("PRAGMA busy_timeout=0")
                self.conn.execute("PRAGMA journal_mode=DELETE")
        try:
            with self._errors("close it"):
                self.conn.close()
        finally:
            self.conn = None

    def __enter__(self):
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def open_readonly(path: str | os.PathLike, classes: Sequence[type[SQLiteFile]],
                  timeout: float = DEFAULT_TIMEOUT) -> SQLiteFile:
    """The store at ``path`` opened read-only as what it is: the first of ``classes`` (say, the results
    database), or the one of the others whose kind the file turns out to be. Raises :class:`StoreError` as
    ``classes[0](path, readonly=True)`` does when the file is none of them."""
    try:
        return classes[0](path, readonly=True, timeout=timeout)
    except OtherKindError as exc:
        found = next((cls for cls in classes if cls.KIND == exc.kind), None)
        if found is None:
            raise
        return found(path, readonly=True, timeout=timeout)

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

Opening, the checks of damaged, foreign and read-only files, the errors (:class:`StoreError`, with its
exit code), the write-ahead log while open and the read-only mode are those of every store, in
:mod:`gear_harness.sqlite_file`; ``Store(path, readonly=True)`` opens a database for reading only.

Concurrent runs on one database share its cells through ``claims`` (:meth:`Store.claim`): a run claims a
cell just before running it, and a cell claimed by another live run, or finished by another run since
this one read the store, is not run again.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import pandas as pd

from .fingerprint import UNRECORDED_REFERENCE, Fingerprints
from .sqlite_file import DEFAULT_TIMEOUT, RESULTS, SchemaError, SQLiteFile, StoreError
from .text import clean_text, clean_value

#: bump when the meaning or layout of stored rows changes (and add the migration from the previous one)
SCHEMA_VERSION = 3
DEFAULT_DB = Path("results") / "harness.sqlite"
#: statuses that do not count as finished: a later run tries those cells again
RETRY_STATUSES = frozenset({"unavailable", "interrupted"})
#: seconds after which a claim held by a process on another host (whose life cannot be checked) is abandoned
DEFAULT_STALE_AFTER = 24 * 3600.0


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


class Store(SQLiteFile):
    """A results database at ``path`` (an :class:`~gear_harness.sqlite_file.SQLiteFile`).

    ``Store(path)`` opens it for a run: a missing path (or an empty file) becomes a new store, created
    with its folder. ``Store(path, readonly=True)`` opens it for reading and never creates or changes
    anything; a missing path is a :class:`StoreError`, and the writing methods raise one too. Either
    raises :class:`StoreError` (:class:`SchemaError` for another schema version) when the file cannot be
    used, leaving it as it was. ``timeout``: seconds to wait for another process's lock."""

    KIND = RESULTS
    SCHEMA_VERSION = SCHEMA_VERSION

    def __init__(self, path: str | os.PathLike = DEFAULT_DB, readonly: bool = False,
                 timeout: float = DEFAULT_TIMEOUT):
        self._snapshot: dict[str, int] | None = None
        super().__init__(path, readonly, timeout)

    def __enter__(self) -> Store:
        return self

    # -- its tables ------------------------------------------------------------------------------

    #: the claims of cells in flight (schema version 3)
    CLAIMS = ("""CREATE TABLE IF NOT EXISTS claims (
                   key TEXT PRIMARY KEY, run_id INTEGER, pid INTEGER, host TEXT, boot_id TEXT, pid_ns TEXT,
                   pid_start TEXT, started TEXT)""",
              "CREATE INDEX IF NOT EXISTS claims_run ON claims (run_id)")
    TABLES = ("CREATE TABLE IF NOT EXISTS runs "
              "(run_id INTEGER PRIMARY KEY AUTOINCREMENT, started TEXT, provenance TEXT)",
              """CREATE TABLE IF NOT EXISTS results (
                   key TEXT PRIMARY KEY, problem TEXT, method TEXT, setting TEXT, status TEXT,
                   problem_hash TEXT, method_hash TEXT, run_id INTEGER, finished TEXT, row TEXT,
                   reference_hash TEXT)""",
              "CREATE INDEX IF NOT EXISTS results_problem ON results (problem, method)",
              *CLAIMS)

    def _migrate_from_1(self) -> None:
        """Version 1 to 2: the ``reference_hash`` column, ``"unrecorded"`` in the rows stored so far."""
        self.conn.execute("ALTER TABLE results ADD COLUMN reference_hash TEXT")
        self.conn.execute("UPDATE results SET reference_hash = ?", (UNRECORDED_REFERENCE,))

    def _migrate_from_2(self) -> None:
        """Version 2 to 3: the ``claims`` table, empty."""
        for statement in self.CLAIMS:
            self.conn.execute(statement)

    MIGRATIONS = {1: _migrate_from_1, 2: _migrate_from_2}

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
        for field in ("harness_version", "git_commit", "python", "numpy", "scipy", "scikits_odes", "sundials",
                      "gear_kernel", "cpu"):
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


__all__ = [
    "DEFAULT_DB", "DEFAULT_STALE_AFTER", "DEFAULT_TIMEOUT", "RETRY_STATUSES", "SCHEMA_VERSION", "Owner", "SchemaError",
    "Store", "StoreError", "owner_alive", "process_start",
]

"""The results store: an embedded SQLite database, one row per cell, committed as each cell ends.

Tables: ``meta`` (the schema version), ``runs`` (one row per invocation, with its provenance) and
``results`` (one row per cell key; a rerun replaces the row, so there are never duplicates). A result
row is kept as JSON text beside a few indexed columns; nothing is pickled. The columns ``problem_hash``,
``method_hash`` and ``reference_hash`` hold the row's fingerprints; rows whose fingerprints differ from
the current ones are *stale* (:mod:`harness.fingerprint`): a resumed run runs them again.

Schema versions: 1 had no ``reference_hash``. A version-1 database is migrated in place when opened:
its rows are kept, with ``reference_hash`` set to ``"unrecorded"`` (how such rows are judged is written
in :mod:`harness.fingerprint`).

SQLite's write-ahead log and a commit per row mean that a run killed outright loses only the cells
that were in flight.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sqlite3
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd

from .fingerprint import UNRECORDED_REFERENCE, Fingerprints

#: bump when the meaning or layout of stored rows changes (and add the migration from the previous one)
SCHEMA_VERSION = 2
DEFAULT_DB = Path("results") / "harness.sqlite"
#: statuses that do not count as finished: a later run tries those cells again
RETRY_STATUSES = frozenset({"unavailable"})


class SchemaError(RuntimeError):
    """The database was written by another schema version of the harness."""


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


class Store:
    """A results database at ``path`` (created with its folder when missing)."""

    def __init__(self, path: str | os.PathLike = DEFAULT_DB):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")
        self._create()

    def _create(self) -> None:
        # one write transaction: two processes opening a version-1 file at once migrate it once
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            self.conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            row = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            if row is None:
                self.conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            elif int(row[0]) == 1:
                self._migrate_from_1()
            elif int(row[0]) != SCHEMA_VERSION:
                raise SchemaError(
                    f"{self.path} has schema version {row[0]}, this harness writes version {SCHEMA_VERSION}; "
                    "use another --db or delete the file"
                )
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
            self.conn.execute("COMMIT")
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise

    def _migrate_from_1(self) -> None:
        """Version 1 to 2: the ``reference_hash`` column, ``"unrecorded"`` in the rows stored so far."""
        self.conn.execute("ALTER TABLE results ADD COLUMN reference_hash TEXT")
        self.conn.execute("UPDATE results SET reference_hash = ?", (UNRECORDED_REFERENCE,))
        self.conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def start_run(self, provenance: dict[str, Any]) -> int:
        """Record a new run with its provenance; returns its id."""
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        with self.conn:
            cur = self.conn.execute(
                "INSERT INTO runs (started, provenance) VALUES (?, ?)", (now, json.dumps(provenance, default=str))
            )
        return int(cur.lastrowid)

    def put(self, row: dict[str, Any], run_id: int) -> None:
        """Store one finished cell (replacing an older row of the same key), committed at once."""
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        text = json.dumps({k: _clean(v) for k, v in row.items()}, default=_json_default)
        with self.conn:
            self.conn.execute(
                "INSERT OR REPLACE INTO results (key, problem, method, setting, status, problem_hash, method_hash, "
                "reference_hash, run_id, finished, row) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (row["key"], row.get("problem"), row.get("method"), row.get("setting"), row.get("status"),
                 row.get("problem_hash"), row.get("method_hash"), row.get("reference_hash"), run_id, now, text),
            )

    def finished(self) -> dict[str, tuple[Fingerprints, str]]:
        """``key -> (fingerprints, status)`` of every stored row."""
        rows = self.conn.execute("SELECT key, problem_hash, method_hash, reference_hash, status FROM results")
        return {key: (Fingerprints(ph, mh, rh), status) for key, ph, mh, rh, status in rows}

    def provenance(self) -> dict[int, dict[str, Any]]:
        return {rid: json.loads(p) for rid, p in self.conn.execute("SELECT run_id, provenance FROM runs")}

    def frame(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        """The stored rows as a tidy DataFrame (one row per cell), with run provenance columns."""
        rows = []
        wanted = None if keys is None else set(keys)
        query = "SELECT key, run_id, finished, problem_hash, method_hash, reference_hash, row FROM results"
        for key, run_id, finished, problem_hash, method_hash, reference_hash, text in self.conn.execute(query):
            if wanted is not None and key not in wanted:
                continue
            data = {k: _unclean(v) for k, v in json.loads(text).items()}
            # the columns, not the JSON, hold the fingerprints: a migration sets them for old rows
            data.update(run_id=run_id, finished=finished, problem_hash=problem_hash, method_hash=method_hash,
                        reference_hash=reference_hash)
            rows.append(data)
        frame = pd.DataFrame(rows)
        if frame.empty:
            return frame
        prov = self.provenance()
        for field in ("harness_version", "git_commit", "python", "numpy", "scipy", "scikits_odes", "sundials", "cpu"):
            frame[field] = [prov.get(rid, {}).get(field) for rid in frame["run_id"]]
        return frame.sort_values(["problem", "method", "rtol", "h"], na_position="last").reset_index(drop=True)

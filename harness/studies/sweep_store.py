"""Sweep points in an SQLite file of their own, one row per (sweep key, index), committed as each is finished.

The store knows keys and point records, not what a sweep is: :mod:`gear_harness.studies.sweep` gives it the
sweep's key (the spec's canonical JSON) and each point as JSON.
"""

from __future__ import annotations

import os
import sqlite3
import time
from pathlib import Path
from typing import Any

DEFAULT_SWEEP_DB = Path("results") / "sweeps.sqlite"
SWEEP_SCHEMA_VERSION = 1

def sweep_db_beside(results_db: str | os.PathLike) -> Path:
    """The sweep store that goes with a results database: ``sweeps.sqlite`` in its folder."""
    return Path(results_db).parent / DEFAULT_SWEEP_DB.name


class PointStore:
    """Sweep points in an SQLite file of their own, one row per (sweep key, index), committed as each point
    is finished. Tables: ``meta`` (``schema_version`` = :data:`SWEEP_SCHEMA_VERSION`), ``sweeps`` (the
    key, which is the spec's canonical JSON, with the time it was first stored) and ``sweep_points``
    (sweep key, index, the swept value, status, the point as JSON, when it was stored). Storing a point
    again replaces it. ``ValueError`` for a file of another schema version or that is not a sweep store.
    """

    def __init__(self, path: str | os.PathLike = DEFAULT_SWEEP_DB, timeout: float = 30.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
        try:
            self._create()
        except BaseException:
            self.conn.close()
            raise

    def _create(self) -> None:
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            tables = {name for (name,) in self.conn.execute(
                "SELECT name FROM sqlite_master WHERE type='table' AND name NOT LIKE 'sqlite_%'")}
            if tables and not {"meta", "sweep_points"} <= tables:
                raise ValueError(f"{self.path} is an SQLite database but not a sweep store (tables: "
                                 f"{', '.join(sorted(tables))}); give another path")
            self.conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            row = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            if row is None:
                self.conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SWEEP_SCHEMA_VERSION),))
            elif row[0] != str(SWEEP_SCHEMA_VERSION):
                raise ValueError(f"{self.path} has sweep schema version {row[0]!r}, this harness writes "
                                 f"{SWEEP_SCHEMA_VERSION}; give another path or delete the file")
            self.conn.execute("CREATE TABLE IF NOT EXISTS sweeps (sweep_key TEXT PRIMARY KEY, created TEXT)")
            self.conn.execute(
                """CREATE TABLE IF NOT EXISTS sweep_points (
                    sweep_key TEXT, idx INTEGER, value REAL, status TEXT, point TEXT, finished TEXT,
                    PRIMARY KEY (sweep_key, idx))""")
            self.conn.execute("COMMIT")
        except BaseException:
            if self.conn.in_transaction:
                self.conn.execute("ROLLBACK")
            raise

    def put(self, key: str, index: int, value: float, status: str, record: str) -> None:
        """Store the point ``index`` of the sweep ``key`` (its swept ``value``, ``status`` and JSON ``record``),
        replacing a stored point of the same index; committed at once."""
        now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            self.conn.execute("INSERT OR IGNORE INTO sweeps VALUES (?, ?)", (key, now))
            self.conn.execute("INSERT OR REPLACE INTO sweep_points VALUES (?, ?, ?, ?, ?, ?)",
                              (key, index, value, status, record, now))
            self.conn.execute("COMMIT")
        except BaseException:
            if self.conn.in_transaction:
                self.conn.execute("ROLLBACK")
            raise

    def records(self, key: str) -> list[str]:
        """The JSON records of the stored points of the sweep ``key``, by index."""
        rows = self.conn.execute("SELECT point FROM sweep_points WHERE sweep_key = ? ORDER BY idx", (key,))
        return [text for (text,) in rows]

    def keys(self) -> list[str]:
        """The keys of the stored sweeps, oldest first."""
        return [key for (key,) in self.conn.execute("SELECT sweep_key FROM sweeps ORDER BY created, sweep_key")]

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> PointStore:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

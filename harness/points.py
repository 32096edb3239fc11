"""The sweep store: points of sweeps in an SQLite file of their own, one row per (sweep key, index), committed
as each point is finished.

The store knows keys and point records, not what a sweep is: a study (:mod:`gear_harness.studies.sweep`)
gives it each sweep's key (text; there, the spec's canonical JSON) and each point as a JSON object. It is an
:class:`~gear_harness.sqlite_file.SQLiteFile`: the same checks of damaged, foreign and read-only files,
the same errors (:class:`~gear_harness.sqlite_file.StoreError`, with its exit code), the same read-only
opening and a transaction per point as the results store (:mod:`gear_harness.store`).

Tables (schema version :data:`POINT_SCHEMA_VERSION`, in ``meta``): ``sweeps`` (the key, with the time it
was first stored) and ``sweep_points`` (sweep key, index, the swept value, status, the point as JSON, when
it was stored). The files written before this module (by ``gear_harness.studies.sweep_store``) hold the same tables
and version, and open as they are. :meth:`PointStore.frame` reads the points as one table, for
``gear-harness export`` and :func:`gear_harness.load`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, TypeVar

from .sqlite_file import SWEEPS, SQLiteFile, StoreError
from .text import clean_value

if TYPE_CHECKING:
    import pandas as pd

POINT_SCHEMA_VERSION = 1
T = TypeVar("T")
#: the columns of :meth:`PointStore.frame` that come from the table, before the point's own fields
POINT_COLUMNS = ("sweep_key", "index", "value", "status", "finished")


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _flat(value: Any) -> Any:
    """A key's field as a table cell: a list or an object as its JSON text, anything else as it is."""
    return json.dumps(value, sort_keys=True) if isinstance(value, (list, dict)) else value


class PointStore(SQLiteFile):
    """Sweep points at ``path``, one row per (sweep key, index), committed as each point is finished.

    ``PointStore(path)`` opens it for writing (a missing path becomes a new store, with its folder);
    ``PointStore(path, readonly=True)`` for reading only, creating nothing (a missing path is a
    :class:`StoreError`). Storing a point again replaces it. A file that is not a sweep store (not an SQLite
    database, damaged, truncated, another program's, a results database), of another schema version, or a
    stored point that is not a JSON object, is a :class:`StoreError` naming the file (exit code 2)."""

    KIND = SWEEPS
    SCHEMA_VERSION = POINT_SCHEMA_VERSION

    def __enter__(self) -> PointStore:
        return self

    TABLES = ("CREATE TABLE IF NOT EXISTS sweeps (sweep_key TEXT PRIMARY KEY, created TEXT)",
              """CREATE TABLE IF NOT EXISTS sweep_points (
                  sweep_key TEXT, idx INTEGER, value REAL, status TEXT, point TEXT, finished TEXT,
                  PRIMARY KEY (sweep_key, idx))""")

    def put(self, key: str, index: int, value: float, status: str, record: str) -> None:
        """Store the point ``index`` of the sweep ``key`` (its swept ``value``, ``status`` and JSON ``record``),
        replacing a stored point of the same index; committed at once (a :class:`StoreError`, the disk full
        say, leaves the points stored so far as they were)."""
        now = _now()
        with self._transaction(f"store point {index} of a sweep"):
            self.conn.execute("INSERT OR IGNORE INTO sweeps VALUES (?, ?)", (key, now))
            self.conn.execute("INSERT OR REPLACE INTO sweep_points VALUES (?, ?, ?, ?, ?, ?)",
                              (key, index, value, status, record, now))

    def indexed_records(self, key: str) -> list[tuple[int, str]]:
        """``(index, JSON record)`` of the stored points of the sweep ``key``, by index."""
        return [(index, text) for index, text in self._fetchall(
            "read its points", "SELECT idx, point FROM sweep_points WHERE sweep_key = ? ORDER BY idx", (key,))]

    def records(self, key: str) -> list[str]:
        """The JSON records of the stored points of the sweep ``key``, by index."""
        return [text for _, text in self.indexed_records(key)]

    def keys(self) -> list[str]:
        """The keys of the stored sweeps, oldest first."""
        return [key for (key,) in self._fetchall("read its sweeps",
                                                 "SELECT sweep_key FROM sweeps ORDER BY created, sweep_key")]

    def bad_record(self, key: str, index: int | None, problem: str) -> StoreError:
        """The :class:`StoreError` (exit code 2) for a stored record that cannot be read: the point ``index``
        of the sweep ``key`` (the key itself when ``index`` is None) and what is wrong with it."""
        where = "the key of a sweep" if index is None else f"point {index} of a sweep"
        shown = key if len(key) <= 80 else key[:77] + "..."
        return StoreError(f"{self.path}: {where} cannot be read ({problem}; sweep key {shown!r}); the file is "
                          "damaged or was changed by hand; restore it from a copy or use another --db", 2)

    def point(self, key: str, index: int, text: str) -> dict[str, Any]:
        """The stored record ``text`` (point ``index`` of the sweep ``key``) as a dict; :meth:`bad_record`
        when it is not the JSON text of an object."""
        try:
            data = json.loads(text) if isinstance(text, (str, bytes)) else None
        except ValueError as exc:
            raise self.bad_record(key, index, f"not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise self.bad_record(key, index, f"not a JSON object: {str(text)[:60]!r}")
        return data

    def decoded(self, key: str, index: int | None, decode: Callable[[str], T], text: str) -> T:
        """``decode(text)``, ``text`` being the record of point ``index`` of the sweep ``key`` (checked to be a
        JSON object, :meth:`point`), or the key itself when ``index`` is None; :meth:`bad_record` when
        ``decode`` raises ``KeyError`` (a missing field), ``TypeError`` or ``ValueError``."""
        if index is not None:
            self.point(key, index, text)
        try:
            return decode(text)
        except KeyError as exc:
            raise self.bad_record(key, index, f"no field {exc}") from None
        except (TypeError, ValueError) as exc:
            raise self.bad_record(key, index, f"{type(exc).__name__}: {exc}") from None

    def frame(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        """The stored points (of the sweeps ``keys`` only, when given) as one table, a row per point, sweeps
        oldest first, points by index: :data:`POINT_COLUMNS` (the sweep's key, the point's index, swept
        value and status from the table, when it was stored), then the fields of the point's JSON record,
        then, for a key that is the JSON text of an object, its fields not already there (lists and objects
        as JSON text). Text cleaned (:func:`gear_harness.text.clean_value`). Empty (no columns) when nothing
        is stored."""
        import pandas as pd

        wanted = None if keys is None else set(keys)
        stored = self._fetchall(
            "read its points", "SELECT p.sweep_key, p.idx, p.value, p.status, p.finished, p.point FROM sweep_points p "
                               "LEFT JOIN sweeps s ON s.sweep_key = p.sweep_key ORDER BY s.created, p.sweep_key, p.idx")
        parsed_keys: dict[str, dict[str, Any]] = {}
        rows = []
        for key, index, value, status, finished, text in stored:
            if wanted is not None and key not in wanted:
                continue
            row = dict(zip(POINT_COLUMNS, (key, index, value, status, finished)))
            for name, field in self.point(key, index, text).items():
                row.setdefault(name, field)
            if key not in parsed_keys:
                try:
                    spec = json.loads(key)
                except ValueError:
                    spec = None
                parsed_keys[key] = spec if isinstance(spec, dict) else {}
            for name, field in parsed_keys[key].items():
                row.setdefault(name, _flat(field))
            rows.append(clean_value(row))
        return pd.DataFrame(rows)


__all__ = ["POINT_COLUMNS", "POINT_SCHEMA_VERSION", "PointStore"]

"""The stored rows for analysis elsewhere: :func:`load` them as a DataFrame, or :func:`export` them to a
CSV, JSON or Parquet file (``gear-harness export``). The file is a results database (one row per cell,
:meth:`gear_harness.store.Store.frame`) or a sweep store (one row per point,
:meth:`gear_harness.points.PointStore.frame`), whichever it is; a sweep store's points with the columns of their
sweeps' specs first are :func:`gear_harness.studies.sweep_store.load_sweep_points`' (the studies' layer). The store is
opened read-only: nothing is created or changed beside it, and a missing, damaged or foreign database is a
:class:`gear_harness.sqlite_file.StoreError`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from .registry import parse_spec

if TYPE_CHECKING:
    import pandas as pd

#: the formats :func:`export` writes
FORMATS = ("csv", "json", "parquet")


class ExportUnavailable(RuntimeError):
    """A format this environment cannot write (Parquet without pyarrow or fastparquet)."""


def load(db: str | os.PathLike | None = None, problems: Sequence[str] | None = None,
         methods: Sequence[str] | None = None) -> pd.DataFrame:
    """The rows stored in ``db`` (default ``results/harness.sqlite``) as a tidy DataFrame, read-only: one row
    per cell of a results database, one row per point of a sweep store (its sweep key, index, swept value,
    status, the point's fields and the fields of its sweep's spec, among them ``problem`` and ``method``).
    ``problems``: only these problem families (names, or specs whose parameters are ignored, as in the
    report); ``methods``: only these methods. Stale rows are included (their fingerprint columns tell)."""
    from .points import PointStore
    from .sqlite_file import open_readonly
    from .store import DEFAULT_DB, Store

    with open_readonly(DEFAULT_DB if db is None else db, (Store, PointStore)) as store:
        frame = store.frame()
    return select(frame, problems, methods).reset_index(drop=True)


def select(frame: pd.DataFrame, problems: Sequence[str] | None = None,
           methods: Sequence[str] | None = None) -> pd.DataFrame:
    """The rows of ``frame`` of ``problems`` (names, or specs whose parameters are ignored) and ``methods``;
    all of them for a selection that is not given. The selection of :func:`load` and of the report."""
    if frame.empty:
        return frame
    for name, wanted in (("problem", problems), ("method", methods)):
        if wanted and name not in frame.columns:  # points whose sweep key names no problem or method
            return frame.iloc[0:0]
    if problems:
        frame = frame[frame["problem"].isin([parse_spec(spec)[0] for spec in problems])]
    if methods:
        frame = frame[frame["method"].isin(list(methods))]
    return frame


def parquet_engine() -> str:
    """The Parquet engine pandas can use here (``pyarrow`` or ``fastparquet``); :class:`ExportUnavailable`
    when there is none."""
    for name in ("pyarrow", "fastparquet"):
        try:
            __import__(name)
        except ImportError:
            continue
        return name
    raise ExportUnavailable("writing Parquet needs pyarrow (or fastparquet): `pip install pyarrow`, "
                            "or export as csv or json")


def export(frame: pd.DataFrame, path: str | os.PathLike, fmt: str = "csv") -> Path:
    """Write ``frame`` to ``path`` as ``fmt`` (csv, json or parquet), atomically: a temporary file beside
    it, then renamed over it, so that a reader never sees half a file. Returns the path.
    :class:`gear_harness.atomic.TargetError` (a ``ValueError``) when no file can be put at ``path``."""
    if fmt not in FORMATS:
        raise ValueError(f"format={fmt!r} is not one of {', '.join(FORMATS)}")
    from .atomic import check_file_target, write_atomic

    engine = parquet_engine() if fmt == "parquet" else None
    path = check_file_target(path, "the output")  # a folder, a FIFO or an empty name: TargetError, nothing made
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(target: Path) -> None:
        if fmt == "csv":
            frame.to_csv(target, index=False)
        elif fmt == "json":
            frame.to_json(target, orient="records", lines=False, double_precision=15)  # the most pandas writes
        else:
            frame.to_parquet(target, engine=engine, index=False)

    write_atomic(path, write)
    return path

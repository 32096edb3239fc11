"""Where the sweeps of the gear pair keep their points: ``results/sweeps.sqlite``, beside the results database.

The store itself is the engine's sweep store (:class:`gear_harness.points.PointStore`: the same checks,
errors and read-only opening as the results store); :class:`SweepStore` reads and writes it by sweep spec.
This module holds that, where the file is, and :func:`load_sweep_points` (the points as a DataFrame).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..points import POINT_SCHEMA_VERSION, PointStore
from .sweep_spec import SweepPoint, SweepSpec, canonical

if TYPE_CHECKING:
    import pandas as pd

DEFAULT_SWEEP_DB = Path("results") / "sweeps.sqlite"
#: the schema version of the sweep store (:data:`gear_harness.points.POINT_SCHEMA_VERSION`)
SWEEP_SCHEMA_VERSION = POINT_SCHEMA_VERSION


def sweep_db_beside(results_db: str | os.PathLike) -> Path:
    """The sweep store that goes with a results database: ``sweeps.sqlite`` in its folder."""
    return Path(results_db).parent / DEFAULT_SWEEP_DB.name


#: the columns of :meth:`SweepStore.points_frame` that say which sweep a point is of (the spec's fields, after
#: ``sweep_id``), in this order
SPEC_COLUMNS = ("sweep_id", "problem", "method", "rtol", "atol", "h", "direction", "parameter", "start", "stop",
                "step", "fixed", "settle_periods", "measured_periods", "points_per_period", "period_tol",
                "max_period", "restart_at_switches", "continuation")
#: the columns of the point itself, in this order, after :data:`SPEC_COLUMNS`; the rest (the sweep's key) last
POINT_FIELDS = ("index", "value", "status", "message", "amplitude", "rms", "mean", "min", "max", "regime", "period",
                "nfev", "nsteps", "wall_s", "continued", "start_state", "end_state", "poincare_x", "poincare_v",
                "fingerprint", "commit", "host", "finished")
#: the characters of a sweep's ``sweep_id`` (the start of the SHA-256 of its key)
SWEEP_ID_CHARS = 12


def sweep_id(key: str) -> str:
    """A short name of the sweep whose key is ``key``: the first :data:`SWEEP_ID_CHARS` hex digits of its SHA-256
    (one per sweep, for grouping the rows of :meth:`SweepStore.points_frame`)."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()[:SWEEP_ID_CHARS]


class SweepStore(PointStore):
    """The points of sweeps in the sweep store (:class:`gear_harness.points.PointStore`, by default
    ``results/sweeps.sqlite``), stored and read by spec: a sweep's key is that of :func:`canonical` ``(spec)``,
    so that one sweep has one key however its values were written (the spec's own key when its problem cannot
    be judged here). Opening and reading raise :class:`~gear_harness.sqlite_file.StoreError` naming the file,
    as the results store does; so does a stored point or key that is not a point or a spec (bad JSON, a
    missing field)."""

    def __init__(self, path: str | os.PathLike = DEFAULT_SWEEP_DB, readonly: bool = False, timeout: float = 30.0):
        super().__init__(path, readonly, timeout)

    @staticmethod
    def key_of(spec: SweepSpec) -> str:
        try:
            return canonical(spec).key
        except (ValueError, KeyError, RuntimeError):
            return spec.key

    def put(self, spec: SweepSpec, point: SweepPoint) -> None:  # type: ignore[override]
        """Store ``point`` of ``spec`` (replacing a stored point of the same index), committed at once."""
        super().put(self.key_of(spec), point.index, point.value, point.status, point.to_json())

    def points(self, spec: SweepSpec) -> list[SweepPoint]:
        """The stored points of ``spec``, by index."""
        key = self.key_of(spec)
        return [self.decoded(key, index, SweepPoint.from_json, text) for index, text in self.indexed_records(key)]

    def points_frame(self) -> pd.DataFrame:
        """The stored points as one table, a row per point, sweeps oldest first, points by index (what
        ``gear-harness export`` writes for a sweep store and :func:`gear_harness.load_sweep_points` gives):
        :data:`SPEC_COLUMNS` (``sweep_id``, :func:`sweep_id` of the key, then the fields of the sweep's spec, those a
        key leaves out at their defaults: ``h`` None, ``restart_at_switches`` False, ``continuation`` True; ``fixed``
        as JSON text), then :data:`POINT_FIELDS` (the swept ``value`` of the ``parameter``, ``status`` and
        ``message``, the response's numbers, ``regime``, ``period`` (NaN when not periodic or not solved), the cost,
        the states and Poincaré samples as lists, where and when it was computed), then ``sweep_key`` (the spec's
        canonical JSON) and any other field. Stale points are included (``fingerprint`` tells). Empty (no columns)
        when nothing is stored."""
        frame = self.frame()
        if frame.empty:
            return frame
        defaults = {f.name: f.default for f in dataclasses.fields(SweepSpec)
                    if f.default is not dataclasses.MISSING}
        for name in SPEC_COLUMNS[1:]:  # the fields a key leaves out at their defaults, filled in
            default = defaults.get(name)
            if name not in frame.columns:
                frame[name] = default
            elif default is not None:
                frame[name] = frame[name].where(frame[name].notna(), default)
        frame.insert(0, "sweep_id", [sweep_id(key) for key in frame["sweep_key"]])
        first = [c for c in (*SPEC_COLUMNS, *POINT_FIELDS) if c in frame.columns]
        return frame[first + [c for c in frame.columns if c not in first]]

    def specs(self) -> list[SweepSpec]:
        """The specs of the stored sweeps."""
        return [self.decoded(key, None, self._spec, key) for key in self.keys()]

    @staticmethod
    def _spec(key: str) -> SweepSpec:
        data = json.loads(key)
        data["fixed"] = tuple(tuple(item) for item in data["fixed"])
        return SweepSpec(**data)


def load_sweep_points(db: str | os.PathLike | None = None, problems: Sequence[str] | None = None,
                      methods: Sequence[str] | None = None) -> pd.DataFrame:
    """The points stored in the sweep store ``db`` (default ``results/sweeps.sqlite``), read-only, as a
    DataFrame with one row per point: which sweep (``sweep_id`` and the fields of its spec: ``problem``,
    ``method``, ``rtol``, ``atol``, ``h``, ``direction``, ``parameter``, ``start``, ``stop``, ``step``, ``fixed``,
    the periods, …), then the point (``index``, ``value`` of the swept parameter, ``status``, ``message``,
    ``amplitude``, ``rms``, ``mean``, ``min``, ``max``, ``regime``, ``period``, ``nfev``, ``nsteps``, ``wall_s``,
    the start and end states and Poincaré samples as lists, ``fingerprint``, ``commit``, ``host``, ``finished``),
    then ``sweep_key`` (:meth:`SweepStore.points_frame`). ``problems``/``methods``:
    only the sweeps of these (as :func:`load`). Stale points are included (``fingerprint`` tells). A results
    database, a missing or a damaged file: :class:`gear_harness.sqlite_file.StoreError` naming it. Example::

        points = gear_harness.load_sweep_points("results/sweeps.sqlite", methods=["cvode-bdf"])
        points[points.status == "ok"].groupby("sweep_id").plot(x="value", y="amplitude")
    """
    from ..export import select
    from ..sqlite_file import open_readonly

    with open_readonly(DEFAULT_SWEEP_DB if db is None else db, (SweepStore,)) as store:
        frame = store.points_frame()
    return select(frame, problems, methods).reset_index(drop=True)


__all__ = ["DEFAULT_SWEEP_DB", "POINT_FIELDS", "SPEC_COLUMNS", "SWEEP_ID_CHARS", "SWEEP_SCHEMA_VERSION", "PointStore",
           "SweepStore", "load_sweep_points", "sweep_db_beside", "sweep_id"]

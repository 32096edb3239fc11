"""Where the sweeps of the gear pair keep their points: ``results/sweeps.sqlite``, beside the results database.

The store itself is the engine's sweep store (:class:`gear_harness.points.PointStore`: the same checks,
errors and read-only opening as the results store); :class:`SweepStore` reads and writes it by sweep spec.
This module holds that and where the file is.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..points import POINT_SCHEMA_VERSION, PointStore
from .sweep_spec import SweepPoint, SweepSpec, canonical

DEFAULT_SWEEP_DB = Path("results") / "sweeps.sqlite"
#: the schema version of the sweep store (:data:`gear_harness.points.POINT_SCHEMA_VERSION`)
SWEEP_SCHEMA_VERSION = POINT_SCHEMA_VERSION


def sweep_db_beside(results_db: str | os.PathLike) -> Path:
    """The sweep store that goes with a results database: ``sweeps.sqlite`` in its folder."""
    return Path(results_db).parent / DEFAULT_SWEEP_DB.name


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

    def specs(self) -> list[SweepSpec]:
        """The specs of the stored sweeps."""
        return [self.decoded(key, None, self._spec, key) for key in self.keys()]

    @staticmethod
    def _spec(key: str) -> SweepSpec:
        data = json.loads(key)
        data["fixed"] = tuple(tuple(item) for item in data["fixed"])
        return SweepSpec(**data)


__all__ = ["DEFAULT_SWEEP_DB", "SWEEP_SCHEMA_VERSION", "PointStore", "SweepStore", "sweep_db_beside"]

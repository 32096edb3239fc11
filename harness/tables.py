"""The analysis tables of a report, computed from stored rows only: cost to accuracy and observed order.

Everything here is a pure function of a DataFrame of rows (the store's columns); nothing reads the store,
the registry or runs a solver. :mod:`gear_harness.report` formats the results as markdown.

Cost to accuracy (:func:`cost_to_accuracy`): for an error target, the least cost at which a method's
work-precision curve reaches the target. The curve of a method is its ok rows with a finite positive error
and cost, ordered along its setting axis (rtol, then h, from the loosest to the tightest). Between two
neighbouring points on that axis whose errors lie on both sides of the target, the cost is interpolated
linearly in log10(cost) against log10(error); a measured point whose error is already at or below the
target counts as it is; the least of these is the answer. A curve that never reaches the target gives
"not reached": the curve is never extrapolated beyond its measured points. Each cost is read on the points
that record it: a curve that reaches the target only at points without that cost (a setting whose timing
runs did not finish has no wall time) has no value of it there, said as such ("reached at …, not timed
there"), never as "not reached".

Observed order (:func:`observed_order`): the least-squares slope of log10(error) against log10(h) over the
ok rows of a fixed-step method with a finite positive error, from the largest step down; the fit stops at
the first step whose error is not smaller than the error of the previous (larger) step: that point and
every smaller step are on the round-off floor (or past it) and are left out.

Spread of a time ratio (:func:`ratio_spread`): every timed wall second of a row (its ``wall_samples``, taken
over interleaved rounds) is resampled with replacement :data:`BOOTSTRAP_DRAWS` times with a fixed seed
(:func:`bootstrap_medians`); the ratio of the two rows' resampled medians gives a bootstrap distribution, and
its central :data:`INTERVAL` share is the interval printed beside the ratio. The two rows are resampled
independently (a round's samples of two cells are not paired one to one), which makes the interval wider, not
narrower, than a paired one. A row without stored samples (made before they were recorded) counts as its
wall_median alone: one sample cannot be resampled, and a ratio with such a row on both sides has no interval.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .figures import DEFAULT_COSTS, ERROR_LABELS, numeric  # noqa: F401 (DEFAULT_COSTS: the report and CLI read it here)
from .figures import QOI_ERROR_SUFFIXES as QOI_ERROR_LABELS

#: the error columns every row may have (besides a quantity of interest's ``<qoi>_abs_err``/``<qoi>_pct_err``)
BASE_ERROR_COLUMNS = tuple(ERROR_LABELS)
#: the suffixes of a quantity of interest's error columns
QOI_ERROR_SUFFIXES = tuple(QOI_ERROR_LABELS)
#: the cost columns a work-precision diagram and the cost-to-accuracy table may use (the figures can draw
#: more, :data:`gear_harness.figures.COST_LABELS`; the command line offers these)
COST_COLUMNS = ("wall_median", "nfev", "nsteps", "njev", "nlu")
#: the default error targets, kept where they lie inside the errors measured
DEFAULT_TARGETS = (1e-3, 1e-6, 1e-9)


def error_columns(frame: pd.DataFrame) -> list[str]:
    """The error columns of ``frame`` that hold at least one number: err_final, err_traj, then the quantities
    of interest's ``<qoi>_abs_err``/``<qoi>_pct_err``, sorted."""
    qoi = sorted(c for c in frame.columns if c.endswith(QOI_ERROR_SUFFIXES))
    return [c for c in (*BASE_ERROR_COLUMNS, *qoi) if c in frame and numeric(frame, c).notna().any()]


def cost_columns(frame: pd.DataFrame) -> list[str]:
    """The cost columns (:data:`COST_COLUMNS`, in that order) of ``frame`` that hold at least one number."""
    return [c for c in COST_COLUMNS if c in frame and numeric(frame, c).notna().any()]


def _curve_points(frame: pd.DataFrame, error: str) -> pd.DataFrame:
    """The ok rows of ``frame`` with a finite positive ``error`` (as ``_err``), ordered along the setting
    axis from the loosest setting to the tightest (rtol, then h, each decreasing)."""
    ok = frame[frame["status"] == "ok"].assign(_err=numeric(frame, error), _rtol=numeric(frame, "rtol"),
                                               _h=numeric(frame, "h"))
    ok = ok[np.isfinite(ok["_err"]) & (ok["_err"] > 0)]
    return ok.sort_values(["_rtol", "_h"], ascending=False, na_position="last")


def default_targets(frame: pd.DataFrame, error: str) -> tuple[float, ...]:
    """The error targets of ``frame`` when none are given: those of :data:`DEFAULT_TARGETS` inside the range of
    the errors measured (ok rows, finite and positive); when none is, the decade nearest the geometric middle
    of that range; ``()`` when there is no error at all."""
    errors = _curve_points(frame, error)["_err"]
    if errors.empty:
        return ()
    low, high = float(errors.min()), float(errors.max())
    inside = tuple(t for t in DEFAULT_TARGETS if low <= t <= high)
    if inside:
        return inside
    middle = 10.0 ** round((math.log10(low) + math.log10(high)) / 2)
    return (min(max(middle, low), high),)


@dataclass(frozen=True)
class Reach:
    """How one method reaches one error target at one cost: ``cost`` (NaN: not reached, or not known) and
    ``how`` (the measured setting, or the two settings interpolated between; ``"not reached"``);
    ``unrecorded``: the curve reaches the target, but only at settings that do not record this cost (``cost``
    NaN, ``how`` names them). ``points``: the curve's rows (positions) the cost is made of, with their weights in
    log space, ``cost = Π cost_i ** weight_i``: ``((i, 1.0),)`` for a measured setting, ``((i - 1, 1 - f), (i,
    f))`` for an interpolation; ``()`` when not reached (the summary's bootstrap follows them)."""

    cost: float
    how: str
    unrecorded: bool = False
    points: tuple[tuple[int, float], ...] = ()


def least_cost(points: pd.DataFrame, cost: str, target: float) -> Reach:
    """The least ``cost`` at which the curve ``points`` (rows ordered along the setting axis, error in
    ``_err``) reaches ``target``: interpolated log-log between two neighbours on both sides of the target, or
    a measured point at or below it; never extrapolated (see the module docstring)."""
    return _reach(points["_err"].to_numpy(float), numeric(points, cost).to_numpy(float),
                  [str(s) for s in points["setting"]], cost, target)


def _reach(err: np.ndarray, work: np.ndarray, settings: list[str], cost: str, target: float) -> Reach:
    """:func:`least_cost` on a curve's errors, costs and settings along its axis."""
    usable = np.isfinite(work) & (work >= 0)  # a count of 0 (no Jacobian at all) is a cost too
    if not usable.any():
        return Reach(math.nan, f"n/a (no {cost} recorded)")
    # reached by the error only where this cost is not recorded (no usable point at or below the target, so
    # none to interpolate to either): not known, which is not "not reached"
    unrecorded = [s for s, e, u in zip(settings, err, usable) if e <= target and not u]
    rows = np.flatnonzero(usable)  # the positions in the curve of the points kept
    err, work, settings = err[usable], work[usable], [s for s, u in zip(settings, usable) if u]
    best = Reach(math.nan, "not reached")

    def better(candidate: float, how: str, points: tuple[tuple[int, float], ...]) -> None:
        nonlocal best
        if math.isnan(best.cost) or candidate < best.cost:
            best = Reach(candidate, how, points=points)

    for i, (e, w) in enumerate(zip(err, work)):
        if e <= target:
            better(float(w), f"measured at {settings[i]}", ((int(rows[i]), 1.0),))
        if i and (err[i - 1] > target) != (e > target) and err[i - 1] != e and work[i - 1] > 0 and w > 0:
            x0, x1 = math.log10(err[i - 1]), math.log10(e)
            y0, y1 = math.log10(work[i - 1]), math.log10(w)
            y = y0 + (math.log10(target) - x0) * (y1 - y0) / (x1 - x0)
            f = (math.log10(target) - x0) / (x1 - x0)  # the weight of the second point: y = y0 + f (y1 - y0)
            better(10.0**y, f"between {settings[i - 1]} and {settings[i]}",
                   ((int(rows[i - 1]), 1.0 - f), (int(rows[i]), f)))
    if math.isnan(best.cost) and unrecorded:
        there = "not timed there" if cost == "wall_median" else f"no {cost} there"
        return Reach(math.nan, f"reached at {', '.join(unrecorded)}, {there}", unrecorded=True)
    return best


def cost_to_accuracy(frame: pd.DataFrame, error: str, costs: Sequence[str],
                     targets: Sequence[float]) -> pd.DataFrame:
    """For each target and method of ``frame`` (one problem, one parameter set), the least of each of
    ``costs`` at which the method's work-precision curve on ``error`` reaches the target (see
    :func:`least_cost`). Columns: ``target``, ``rank`` (1 the cheapest by the first cost; empty when not
    reached), ``method``, each cost, ``how`` (for the first cost), ``unknown`` (the costs the method
    has no value of at all: "n/a", not "not reached") and ``unrecorded`` (the costs it has no value of at
    the settings that reach the target: :attr:`Reach.unrecorded`; neither "not reached"). Within a target,
    rows are ordered by the first cost, the methods without a value of it last (by name)."""
    points = _curve_points(frame, error)  # one pass over the rows, then each method's in their order
    err = points["_err"].to_numpy(float)
    work = {c: numeric(points, c).to_numpy(float) for c in costs}
    settings = [str(s) for s in points["setting"]]
    where: dict[str, list[int]] = {method: [] for method in sorted(set(frame["method"]))}
    for i, method in enumerate(points["method"]):
        where[method].append(i)
    curves = {method: (err[at], {c: w[at] for c, w in work.items()}, [settings[i] for i in at])
              for method, at in where.items()}
    rows = []
    for target in targets:
        block = []
        for method, (err, work, settings) in curves.items():
            reaches = [_reach(err, work[cost], settings, cost, target) for cost in costs]
            block.append({"target": target, "method": method, **{c: r.cost for c, r in zip(costs, reaches)},
                          "how": reaches[0].how, "unknown": [c for c, r in zip(costs, reaches)
                                                             if r.how.startswith("n/a")],
                          "unrecorded": [c for c, r in zip(costs, reaches) if r.unrecorded]})
        block.sort(key=lambda r: (math.isnan(r[costs[0]]), 0.0 if math.isnan(r[costs[0]]) else r[costs[0]],
                                  r["method"]))
        for rank, row in enumerate(block, start=1):
            row["rank"] = rank if not math.isnan(row[costs[0]]) else None
        rows += block
    return pd.DataFrame(rows, columns=["target", "rank", "method", *costs, "how", "unknown", "unrecorded"])


@dataclass(frozen=True)
class Order:
    """The observed order of one fixed-step method: the slope ``order`` (NaN with fewer than two points),
    the steps fitted (``h_from`` the largest, ``h_to`` the smallest), the number of ``points`` fitted and of
    the points ``left_out`` (on the round-off floor, or not ok, or without a positive error)."""

    order: float
    h_from: float
    h_to: float
    points: int
    left_out: int


def observed_order(rows: pd.DataFrame, error: str) -> Order:
    """The observed order of one fixed-step method's ``rows`` (those with ``h`` set) on ``error``: the
    least-squares slope of log10(error) against log10(h) over the steps before the error stops decreasing
    (see the module docstring)."""
    rows = rows[numeric(rows, "h").notna()]
    points = _curve_points(rows, error)
    h = numeric(points, "h").to_numpy(float)
    err = points["_err"].to_numpy(float)
    keep = len(h)
    for i in range(1, len(h)):
        if not (h[i] < h[i - 1] and err[i] < err[i - 1]):
            keep = i
            break
    h, err = h[:keep], err[:keep]
    left_out = len(rows) - keep
    if keep < 2:
        return Order(math.nan, float(h[0]) if keep else math.nan, float(h[-1]) if keep else math.nan, keep,
                     left_out)
    slope = float(np.polyfit(np.log10(h), np.log10(err), 1)[0])
    return Order(slope, float(h[0]), float(h[-1]), keep, left_out)


def observed_orders(frame: pd.DataFrame, error: str) -> dict[str, Order]:
    """:func:`observed_order` of each method of ``frame`` that has rows with ``h`` set, by method name."""
    fixed = frame[numeric(frame, "h").notna()]
    return {method: observed_order(group, error) for method, group in fixed.groupby("method", sort=True)}


#: the time units a report may use: (name, seconds per unit), from the smallest
TIME_UNITS = (("µs", 1e-6), ("ms", 1e-3), ("s", 1.0))


def time_unit(frame: pd.DataFrame) -> tuple[str, float]:
    """The one time unit of a report of ``frame``: µs when the median of its wall_median values is below
    1 ms, ms when below 1 s, else s (ms when there is no time at all). Returns ``(name, seconds per unit)``."""
    walls = numeric(frame, "wall_median")
    walls = walls[np.isfinite(walls) & (walls > 0)]
    if walls.empty:
        return TIME_UNITS[1]
    median = float(walls.median())
    return TIME_UNITS[0] if median < 1e-3 else TIME_UNITS[1] if median < 1.0 else TIME_UNITS[2]


def fmt(value: float, spec: str = ".3g") -> str:
    """A number for a table cell in ``spec``; ``–`` when it is not a finite number."""
    return format(value, spec) if isinstance(value, (int, float)) and math.isfinite(value) else "–"


def has_repeats(frame: pd.DataFrame) -> bool:
    """Whether any row of ``frame`` was timed more than once (only then does an IQR say anything)."""
    return bool((numeric(frame, "repeats") > 1).any())


#: resamples of a row's timing samples drawn for a bootstrap, and their seed (fixed: a report written twice from
#: the same rows reads the same)
BOOTSTRAP_DRAWS = 200
BOOTSTRAP_SEED = 2006
#: the central share of the bootstrap distribution of a time ratio that its printed interval covers
INTERVAL = 0.95


def timing_samples(row: pd.Series) -> np.ndarray:
    """Every timed wall second of ``row``: its ``wall_samples`` (a JSON list) when it holds any, else its
    ``wall_median`` alone (a row made before samples were stored: one sample); empty when it was not timed.
    ``ValueError`` naming the row's method when ``wall_samples`` is not a JSON list of numbers."""
    stored = row.get("wall_samples")
    if isinstance(stored, str) and stored.strip():
        try:
            samples = np.asarray(json.loads(stored), dtype=float).reshape(-1)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"wall_samples={stored[:40]!r} of method {row.get('method')!r} is not a JSON list of "
                             "seconds") from exc
        samples = samples[np.isfinite(samples)]
        if samples.size:
            return samples
    median = pd.to_numeric(pd.Series([row.get("wall_median")]), errors="coerce").iloc[0]
    return np.array([float(median)]) if pd.notna(median) and math.isfinite(median) else np.array([])


def bootstrap_medians(samples: np.ndarray, rng: np.random.Generator, draws: int = BOOTSTRAP_DRAWS) -> np.ndarray:
    """The medians of ``draws`` resamples (with replacement, of the same size) of ``samples``: shape
    ``(draws,)``; every entry the one sample when there is one, NaN when there is none."""
    samples = np.asarray(samples, dtype=float)
    if samples.size < 2:
        return np.full(draws, samples[0] if samples.size else math.nan)
    return np.median(rng.choice(samples, size=(draws, samples.size), replace=True), axis=1)


@dataclass(frozen=True)
class Spread:
    """A time ratio ``value`` (of the rows' medians) with the bounds ``low`` … ``high`` of its bootstrap
    interval (NaN when no side of it could be resampled: no spread measured)."""

    value: float
    low: float = math.nan
    high: float = math.nan

    @property
    def measured(self) -> bool:
        return math.isfinite(self.low) and math.isfinite(self.high)

    def text(self, spec: str = ".3g") -> str:
        """``1.12 [0.95–1.31]``; ``1.12`` alone when no spread was measured; ``–`` when there is no ratio."""
        if not math.isfinite(self.value):
            return "–"
        return format(self.value, spec) + (f" [{self.low:{spec}}–{self.high:{spec}}]" if self.measured else "")


def interval(values: np.ndarray, value: float) -> Spread:
    """``value`` with the central :data:`INTERVAL` share of the bootstrap ``values`` (NaN bounds when they are
    all alike, which a resample of single samples gives, or when fewer than two are finite)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size < 2 or np.all(values == values[0]):
        return Spread(value)
    tail = 50.0 * (1.0 - INTERVAL)
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return Spread(value, float(low), float(high))


def ratio_spread(numerator: pd.Series | None, denominator: pd.Series | None, draws: int = BOOTSTRAP_DRAWS,
                 seed: int = BOOTSTRAP_SEED) -> Spread:
    """The ratio of two rows' wall_median with its bootstrap interval (see the module docstring); NaN when a row
    is missing or was not timed."""
    if numerator is None or denominator is None:
        return Spread(math.nan)
    top, bottom = timing_samples(numerator), timing_samples(denominator)
    if not top.size or not bottom.size:
        return Spread(math.nan)
    value = float(np.median(top) / np.median(bottom))
    if top.size < 2 and bottom.size < 2:
        return Spread(value)
    rng = np.random.default_rng(seed)
    return interval(bootstrap_medians(top, rng, draws) / bootstrap_medians(bottom, rng, draws), value)

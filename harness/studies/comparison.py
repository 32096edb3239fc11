"""What the claims of Wang & Wen (2006) compare, and how rows are compared: the terms the verdicts are judged in.

- **What is compared**: Table 1's step (:data:`TABLE_STEP`), the k-step Gear formula for each k
  (:data:`GEAR_K`), the two readings of Table 1's rows (:data:`READINGS`: the paper names its methods but not
  their orders), the family of each method (:data:`FAMILIES`) and the implicit methods compared on their work.
- **Reading a row**: :func:`ok_rows`, :func:`at_step`, :func:`row_of`, :func:`number`, :func:`param`,
  :func:`records`, :func:`solves`, and the pendulum's constants (:func:`pendulum_constants`).
- **The tie band**: two times, errors or counts within :data:`TIE_FACTOR` of each other are a tie
  (:func:`contest`, one method against another on time beside work; :func:`tie_ranks`), and the floor of the
  peak-angle measurement, below which errors are the measurement's (:func:`peak_floor`).

Symbols: h a fixed step, rtol a relative tolerance, θmax the pendulum's peak angle, ω0 = √(g/l), T its
period, eps the unit round-off. Nothing here runs a solver, reads the store or writes a file; the rules that
decide each claim are :mod:`gear_harness.studies.verdicts`'.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pandas as pd

from ..figures import numeric

# ---------------------------------------------------------------------------------------------
# What the claims compare
# ---------------------------------------------------------------------------------------------

#: the step of Table 1 (s)
TABLE_STEP = 0.001
#: the k-step Gear formula (eq. 18) for k = 1 … 6, by k (``gear-k`` is Table 1's, k = 4)
GEAR_K = MappingProxyType({1: "gear-k1", 2: "gear-k2", 3: "gear-k3", 4: "gear-k", 5: "gear-k5", 6: "gear-k6"})
#: the two Gear methods of the harness: the paper's fixed-step eq. 18 and the variable-step, variable-order code
GEAR_METHODS = ("gear-k", "gear")
#: the registry's Gear methods on the Python step loop, each with the method it is the twin of (that method on the
#: compiled loop): the same steps, counters and states (tests/test_gear_kernel.py), only the time differs. A twin is
#: never a rival of its method: the verdicts are computed without twins (:func:`without_twins`), and those that rest
#: on times once more with each twin in its method's place (:func:`on_python_kernel`)
PYTHON_KERNEL_TWINS = MappingProxyType({"gear-python": "gear", "gear-adams-python": "gear-adams"})
#: peak-angle error targets of the cost-to-accuracy table (%)
PEAK_TARGETS = (1e-4, 1e-7, 1e-10)


@dataclass(frozen=True)
class Reading:
    """One reading of Table 1: the registered method that stands for each of the paper's rows (the paper
    names its methods but not their orders), by the paper's row name."""

    name: str
    methods: Mapping[str, str]

    @property
    def rivals(self) -> tuple[str, ...]:
        """The methods of the paper's rows other than its GEAR row."""
        return tuple(m for m in self.methods.values() if m != "gear-k")


#: Table 1's rows at order 4 (Taylor of order 4, ETDRK4) and at order 2 (Taylor of order 2, ETD2RK with the same
#: A = J(0, y0)); the instantaneous linear algorithm and eq. 18 are the same in both
READINGS = (
    Reading("order 4", MappingProxyType({"Instantaneous linear algorithm": "instantaneous-linear",
                                         "Taylor method": "taylor", "State space method": "state-space",
                                         "GEAR method": "gear-k"})),
    Reading("order 2", MappingProxyType({"Instantaneous linear algorithm": "instantaneous-linear",
                                         "Taylor method": "taylor-2", "State space method": "state-space-etd2",
                                         "GEAR method": "gear-k"})),
)
#: Table 1's rows at the order-4 reading
TABLE_1_METHODS = READINGS[0].methods
#: the family of each method "suits large systems" may compare (a method not listed is no competitor of
#: another family): the claim is about Gear's kind of method, BDF, so it is tested against other kinds
FAMILIES = MappingProxyType({
    "gear": "BDF", "scipy-bdf": "BDF", "cvode-bdf": "BDF", "cvode-bdf-spgmr": "BDF", "cvode-bdf-spgmr-lu": "BDF",
    "scipy-lsoda": "Adams/BDF switching", "scipy-radau": "implicit Runge-Kutta", "scipy-rk45": "explicit Runge-Kutta",
    "scipy-dop853": "explicit Runge-Kutta", "cvode-adams": "Adams", "gear-adams": "Adams", "heyoka": "Taylor",
    "gear-python": "BDF", "gear-adams-python": "Adams",
})
GEAR_FAMILY = FAMILIES["gear"]
#: the implicit methods compared on the calculations they take
IMPLICIT_COMPARED = ("gear", "gear-k", "scipy-bdf", "scipy-radau", "scipy-lsoda", "cvode-bdf")
#: the counts of work a row may hold (None where the backend does not report one)
WORK_COUNTS = ("nfev", "njev", "nlu")

# ---------------------------------------------------------------------------------------------
# The tie band and what solves
# ---------------------------------------------------------------------------------------------

#: two errors, times or counts within this factor of each other are a tie (measurement and round-off noise)
TIE_FACTOR = 2.0
#: a method solves a problem when an ok row reaches this err_final (two correct digits)
SOLVED_ERROR = 1e-2
#: statuses of rows that never ran (the method is not installed here, or does not take the problem)
NOT_RUN = ("unavailable", "unsupported")
#: the unit round-off of double precision
EPS = float(np.finfo(float).eps)

WIN, TIE, LOSS = "win", "tie", "loss"


# ---------------------------------------------------------------------------------------------
# Rows
# ---------------------------------------------------------------------------------------------


def ok_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``frame`` whose status is ok."""
    return frame[frame["status"] == "ok"]


def at_step(frame: pd.DataFrame, h: float) -> pd.DataFrame:
    """The rows of ``frame`` at the fixed step ``h``."""
    return frame[(numeric(frame, "h") - h).abs() < 1e-12 * max(1.0, h)]


def records(frame: pd.DataFrame) -> list[dict]:
    """The rows of ``frame`` as dicts (column → value), in order: what a rule that looks at many rows one by
    one reads (faster than Series)."""
    columns = list(frame.columns)
    return [dict(zip(columns, row)) for row in frame.to_numpy(dtype=object).tolist()]


def row_of(frame: pd.DataFrame, method: str, h: float | None = None, rtol: float | None = None) -> pd.Series | None:
    """The first row of ``method`` in ``frame`` (at step ``h`` or tolerance ``rtol`` when given), or None."""
    rows = frame[frame["method"] == method]
    if h is not None:
        rows = at_step(rows, h)
    if rtol is not None:
        rows = rows[(numeric(rows, "rtol") - rtol).abs() < 1e-6 * rtol]
    return None if rows.empty else rows.iloc[0]


def number(row: Mapping | None, column: str) -> float:
    """``row[column]`` (a row as a Series or a dict) as a float; NaN when there is no row, no such column or no
    number in it."""
    try:
        value = float(row.get(column))
    except (AttributeError, TypeError, ValueError):  # no row, None, or text that is no number
        return math.nan
    return value if math.isfinite(value) or math.isinf(value) else math.nan


def param(frame: pd.DataFrame, name: str) -> float:
    """A numeric problem parameter of the first row of ``frame`` (NaN when absent)."""
    try:
        return float(json.loads(frame.iloc[0]["params"])[name])
    except (KeyError, ValueError, TypeError, IndexError):
        return math.nan


def pendulum_constants(frame: pd.DataFrame) -> dict[str, float]:
    """g, l, θ'(0), t_end of the rows' pendulum, its ω0, k = θ'(0) / (2 ω0), period 4 K(k²) / ω0 (s) and
    exact peak angle 2 arcsin k (rad), from the rows' parameters."""
    from scipy.special import ellipk

    g, length, rate, t_end = (param(frame, n) for n in ("g", "length", "rate", "t_end"))
    w0 = math.sqrt(g / length)
    k = rate / (2.0 * w0)
    return {"g": g, "length": length, "rate": rate, "t_end": t_end, "w0": w0, "k": k,
            "period": 4.0 * float(ellipk(k * k)) / w0, "exact": 2.0 * math.asin(k)}


def solves(row: Mapping | None) -> bool:
    """Whether ``row`` is ok with err_final ≤ :data:`SOLVED_ERROR`."""
    return row is not None and row["status"] == "ok" and number(row, "err_final") <= SOLVED_ERROR



# ---------------------------------------------------------------------------------------------
# Ties
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Contest:
    """The outcome of one method against another (:data:`WIN`, :data:`TIE`, :data:`LOSS`) and why."""

    outcome: str
    why: str


def contest(a: Mapping, b: Mapping, time: str = "wall_median") -> Contest:
    """``a`` against ``b`` on ``time`` and rhs calls: a win when ``a`` is faster by more than
    :data:`TIE_FACTOR` and its nfev is at most :data:`TIE_FACTOR` × ``b``'s (not compared when either has
    none), a loss when ``b`` wins so against ``a``, otherwise a tie (a time ratio inside the band, a time
    lead the rhs calls contradict, or no time)."""
    ta, tb = number(a, time), number(b, time)
    if not (math.isfinite(ta) and math.isfinite(tb) and ta > 0 and tb > 0):
        return Contest(TIE, "not timed")
    fa, fb = number(a, "nfev"), number(b, "nfev")
    compared = math.isfinite(fa) and math.isfinite(fb)
    if tb > TIE_FACTOR * ta:
        if compared and fa > TIE_FACTOR * fb:
            return Contest(TIE, f"faster by more than {TIE_FACTOR:g}× but more than {TIE_FACTOR:g}× the rhs calls")
        return Contest(WIN, f"faster by more than {TIE_FACTOR:g}×")
    if ta > TIE_FACTOR * tb:
        if compared and fb > TIE_FACTOR * fa:
            return Contest(TIE, f"slower by more than {TIE_FACTOR:g}× but less than 1/{TIE_FACTOR:g} of the rhs calls")
        return Contest(LOSS, f"slower by more than {TIE_FACTOR:g}×")
    return Contest(TIE, f"time within {TIE_FACTOR:g}×")


def tie_ranks(values: Sequence[float]) -> list[int]:
    """Competition ranks of ``values`` (1 the smallest) with ties: sorted, each value within
    :data:`TIE_FACTOR` of the smallest value of its group joins the group, and a group's members share the
    rank of its first; NaN ranks last (``len(values)``)."""
    order = sorted(range(len(values)), key=lambda i: (not math.isfinite(values[i]), values[i]))
    ranks = [len(values)] * len(values)
    leader = math.nan
    rank = 0
    for place, i in enumerate(order, start=1):
        v = values[i]
        if not math.isfinite(v):
            break
        if not (math.isfinite(leader) and v <= TIE_FACTOR * leader):
            leader, rank = v, place
        ranks[i] = rank
    return ranks


def peak_floor(row: pd.Series, constants: Mapping[str, float]) -> float:
    """The smallest peak-angle error [%] the measurement of θmax resolves in ``row``: the larger of

    - the error of the cubic Hermite interpolant on which a fixed-step method's events are located, at the first
      peak t* = T/4: |θ''''(t*)| / 24 · (s (1 − s) h²)², s the fraction of its step at which t* falls and
      θ''''(t*) = ω0⁴ sin θmax cos θmax (θ' = 0 there); an adaptive row's own steps are not known, so it has none;
    - round-off: √N · eps · θmax, one rounding of θ per step over the N steps to the peak (t*/h for a fixed step,
      nsteps · t*/t_end for an adaptive one), adding up as a random walk.

    Errors below it are the measurement's, not the method's: they are tied with each other. 0 when
    ``constants`` (:func:`pendulum_constants`) are not known: rows without the pendulum's parameters."""
    theta, w0, peak_time = constants["exact"], constants["w0"], constants["period"] / 4.0
    if not all(math.isfinite(x) and x > 0 for x in (theta, w0, peak_time, constants["t_end"])):
        return 0.0
    h = number(row, "h")
    if math.isfinite(h) and h > 0:
        s = peak_time / h - math.floor(peak_time / h)
        fourth = w0**4 * math.sin(theta) * math.cos(theta)
        interpolation = abs(fourth) / 24.0 * (s * (1.0 - s) * h * h) ** 2
        steps = peak_time / h
    else:
        interpolation = 0.0
        steps = number(row, "nsteps") * peak_time / constants["t_end"]
    round_off = math.sqrt(steps) * EPS * theta if math.isfinite(steps) and steps > 0 else EPS * theta
    return 100.0 * max(interpolation, round_off) / theta



def without_twins(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` without the rows of :data:`PYTHON_KERNEL_TWINS` (the Gear methods on their Python step loop)."""
    if frame.empty or "method" not in frame:
        return frame
    return frame[~frame["method"].isin(PYTHON_KERNEL_TWINS)]


def on_python_kernel(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with each twin's rows in its method's place (renamed to it; the method's own rows dropped): the
    rows as the reference implementation, the Python step loop, makes them. ``frame`` itself when it holds no
    twin."""
    if frame.empty or "method" not in frame or not frame["method"].isin(PYTHON_KERNEL_TWINS).any():
        return frame
    twins = frame[frame["method"].isin(PYTHON_KERNEL_TWINS)]
    replaced = {PYTHON_KERNEL_TWINS[m] for m in twins["method"].unique()}
    rest = frame[~frame["method"].isin(set(PYTHON_KERNEL_TWINS) | replaced)]
    return pd.concat([rest, twins.assign(method=twins["method"].map(PYTHON_KERNEL_TWINS))], ignore_index=True)

"""Issue 21's targets: the handwritten Gear method, both kernels, against CVODE, LSODA and SciPy's BDF -> gear.md.

Usage::

    python benchmarks/gear_bench.py            # everything (about 10 minutes on 2 cores, more the first time)
    python benchmarks/gear_bench.py --quick    # a smoke run: fewer rounds, repeats and tolerances (1-2 minutes)
    python benchmarks/gear_bench.py --resume   # go on with an interrupted run: keep the cells the store has
    python benchmarks/gear_bench.py --quick --out /tmp/gear.md --db /tmp/gear.sqlite   # a run elsewhere

The two kernels of :class:`~gear_harness.methods.gear.GearBDF` are registered as ``gear`` (the compiled kernel
when it is built, else the Python one: :func:`gear_harness.methods.gear.compiled_kernel_status` says which, and
the report says it) and ``gear-python`` (always the Python kernel, the reference). A method that is not
registered or not available here (``get_method`` raises, or gives an unavailable entry) is left out of every
table, with a line in the report saying so. What is measured (reported, not asserted):

1. **The stiff set** (vdpol, rober, hires, orego, e5, pollu) at rtol 1e-4, 1e-6, 1e-8, each problem's suggested
   atol: the median wall time of ``gear``, ``gear-python``, ``cvode-bdf``, ``scipy-lsoda`` and ``scipy-bdf``, and
   for each kernel the ratios gear / cvode-bdf and gear / scipy-lsoda against the target
   :data:`TARGET` (moonshot :data:`MOONSHOT`). Each cell's verdict is
   :func:`gear_harness.studies.verdicts.robust` applied to the rule "ratio ≤ target": the rule is run again on
   bootstrap resamples of the two rows' timing samples, and a verdict that another outcome replaces in more
   than :data:`~gear_harness.studies.verdicts.UNSTABLE_SHARE` of them (the verdicts' "unstable") is printed
   **tie**: the target lies within the noise of the measurement. The ratio is printed with the 95 % interval of
   its resampled values. The paper study's tie band (:data:`~gear_harness.studies.comparison.TIE_FACTOR`,
   :func:`~gear_harness.studies.comparison.contest`: time within 2× is a tie) is shown beside it; it is a band
   between two methods, wider than the gap between target and moonshot, so it does not decide a 1.5 target.
   Beside that: whether the two kernels took the same steps (nsteps, nreject, nlu, njev, nfev equal, in a
   solve of each in this process with the harness's counting wrapper, and in the rows of the run) and the
   largest relative difference of their final states; the work ratios nsteps and nfev gear / cvode-bdf at the
   same rtol (issue 19's target ≤ 1.5); and the time at matched accuracy: gear's wall time over the wall time
   scipy-bdf, cvode-bdf and scipy-lsoda need for gear's error, interpolated log-log on their Pareto fronts over
   the tolerances 1e-3 … 1e-9, a bound where gear's error lies outside a front (issue 19's target ≤ 0.5 against
   scipy-bdf).
2. **brusselator-2d at N = 64** (8 192 unknowns, sparse Jacobian, the problem's computed reference) at rtol
   1e-6: both kernels against ``cvode-bdf-spgmr-lu`` (target gear ≤ cvode-bdf-spgmr-lu), verdict as in 1.
3. **Per-step overhead** on ``vdpol`` (the IVP Test Set's scaled van der Pol, ε = 1e-6, n = 2, on [0, 2]) at
   the three rtols, for both kernels, cvode-bdf and scipy-lsoda: plain wall / nsteps, and
   (wall − nfev · t_rhs) / nsteps with nfev the harness's count of right-hand side calls of the cell and t_rhs
   the median time of one call of vdpol's right-hand side, measured in this run (before the cells and after
   them, in this process, BLAS at one thread, GC off, on the states an LSODA solve visits).

How the cells are timed: through ``gear_harness.run`` (each cell in a sandboxed child process: an accuracy run
with the output grid, then timing runs without it after a warm-up, GC off, BLAS and OpenMP pools at one thread),
the repeats shared over interleaved rounds (``rounds``: every cell has its round 1 before any has its round 2,
each later round in a fresh process), so that a change of the machine's load falls on every cell alike; the
wall time of a cell is the median of all its samples, and all ratios come from one run: every cell runs again
at each invocation (``--resume`` keeps the cells the store has finished, to go on with an interrupted run; the
report then says how many it kept). The target cells run in one matrix (:data:`FULL`: 11 rounds sharing 33
runs; :data:`QUICK` for ``--quick``), the other tolerances of the Pareto fronts in a second one with fewer
rounds, the Brusselator in a third. The store is ``results/benchmarks/gear.sqlite`` (``--db``); the report
``results/benchmarks/gear.md`` (``--out``), with the work-precision diagrams beside it. Its section
:data:`CHOICES_HEADING` is not measured here: it is carried over verbatim from the report already at ``--out``
(else from ``results/benchmarks/gear.md``), and a run stops before it starts when neither holds it.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gear_harness  # noqa: E402
from gear_harness.core import Request  # noqa: E402
from gear_harness.figures import numeric  # noqa: E402
from gear_harness.instrument import CallCounter, instrument  # noqa: E402
from gear_harness.options import resolve_atol  # noqa: E402
from gear_harness.provenance import commit_sentence, provenance  # noqa: E402
from gear_harness.registry import Unavailable, get_method, get_problem  # noqa: E402
from gear_harness.report import work_precision_figure  # noqa: E402
from gear_harness.studies.comparison import TIE_FACTOR, contest  # noqa: E402
from gear_harness.studies.verdicts import FAILS, HOLDS, UNSTABLE, UNSTABLE_SHARE, TimeRatio, Verdict, robust  # noqa: E402
from gear_harness.tables import INTERVAL, Spread  # noqa: E402
from gear_harness.timing import limited_threads  # noqa: E402

OUT_DIR = ROOT / "results" / "benchmarks"
REPORT = OUT_DIR / "gear.md"
DB = OUT_DIR / "gear.sqlite"
#: the heading of the section of gear.md that a run carries over as it is (the figures quoted by methods/gear.py)
CHOICES_HEADING = "## Measurements behind the choices in methods/gear.py"

PROBLEMS = ("vdpol", "rober", "hires", "orego", "e5", "pollu")
#: the two kernels: ``gear`` (compiled when built) and the Python reference
GEAR, GEAR_PYTHON = "gear", "gear-python"
KERNELS = (GEAR, GEAR_PYTHON)
CVODE, LSODA, SCIPY_BDF = "cvode-bdf", "scipy-lsoda", "scipy-bdf"
#: the methods of the target cells, and the rivals of the target ratios
TARGET_METHODS = (GEAR, GEAR_PYTHON, CVODE, LSODA, SCIPY_BDF)
RIVALS = (CVODE, LSODA)
TARGET_RTOLS = (1e-4, 1e-6, 1e-8)
#: the other tolerances of the work-precision curves (wider than the targets, so that the other methods' curves
#: bracket gear's errors), run for these methods only
CURVE_RTOLS = (1e-3, 1e-5, 1e-7, 1e-9)
CURVE_METHODS = (GEAR, CVODE, LSODA, SCIPY_BDF)
#: the rivals of the time at matched accuracy
MATCHED_RIVALS = (SCIPY_BDF, CVODE, LSODA)

TARGET = 1.5
MOONSHOT = 1.0
#: issue 19's targets, kept: work (nsteps, nfev) ≤ 1.5× cvode-bdf's, time ≤ 0.5× scipy-bdf's at matched accuracy
WORK_TARGET = 1.5
MATCHED_TARGET = 0.5

BRUSSELATOR = "brusselator-2d"
BRUSSELATOR_N = 64
BRUSSELATOR_SPEC = f"{BRUSSELATOR}:N={BRUSSELATOR_N}"
BRUSSELATOR_RTOL = 1e-6
BRUSSELATOR_RIVAL = "cvode-bdf-spgmr-lu"
BRUSSELATOR_METHODS = (GEAR, GEAR_PYTHON, BRUSSELATOR_RIVAL)

#: the 2-D problem of the per-step overhead, and the methods it is reported for
OVERHEAD_PROBLEM = "vdpol"
OVERHEAD_METHODS = (GEAR, GEAR_PYTHON, CVODE, LSODA)
#: the counters that must be equal for the two kernels to have taken the same steps
SAME_STEP_COUNTERS = ("nsteps", "nreject", "nlu", "njev", "nfev")
MAX_STEPS = 1_000_000


@dataclass(frozen=True)
class Plan:
    """How much a run measures: the target cells' ``rounds`` of interleaved timing sharing ``repeats`` runs and
    ``time_budget`` seconds (per cell, over all its rounds); the same for the curve cells (``curve_*``; no curve
    cells when ``curve_rtols`` is empty) and for the Brusselator (``bruss_*``); ``rhs_blocks`` timed blocks of
    right-hand side calls before the cells and as many after."""

    name: str
    rounds: int
    repeats: int
    time_budget: float
    curve_rtols: tuple[float, ...]
    curve_rounds: int
    curve_repeats: int
    curve_budget: float
    bruss_rounds: int
    bruss_repeats: int
    bruss_budget: float
    rhs_blocks: int


FULL = Plan("full", rounds=11, repeats=33, time_budget=5.5, curve_rtols=CURVE_RTOLS, curve_rounds=2, curve_repeats=6,
            curve_budget=1.0, bruss_rounds=3, bruss_repeats=3, bruss_budget=3.0, rhs_blocks=7)
QUICK = Plan("quick", rounds=2, repeats=4, time_budget=0.3, curve_rtols=(), curve_rounds=1, curve_repeats=1,
             curve_budget=0.2, bruss_rounds=1, bruss_repeats=1, bruss_budget=0.5, rhs_blocks=3)


# ---------------------------------------------------------------------------------------------
# What can run here
# ---------------------------------------------------------------------------------------------


def gear_kernel() -> tuple[str, str]:
    """Which kernel ``gear`` runs here, ``"compiled"`` or ``"python"``, and a sentence saying so (with why, for
    the Python one: :func:`gear_harness.methods.gear.compiled_kernel_status`)."""
    try:
        from gear_harness.methods.gear import compiled_kernel_status
    except ImportError:
        return "python", ("`gear` runs the Python kernel: this checkout has no compiled kernel "
                          "(`gear_harness.methods.gear.compiled_kernel_status` does not exist).")
    reason = compiled_kernel_status()
    if reason is None:
        try:
            from gear_harness.methods.gear import kernel_identity
            identity = f"; `kernel_identity()`: {kernel_identity()}"
        except ImportError:
            identity = ""
        return "compiled", f"`gear` runs the compiled kernel (`compiled_kernel_status()` is None{identity})."
    return "python", f"`gear` runs the **Python** kernel here, not the compiled one: {reason}"


def usable(names: Sequence[str]) -> tuple[list[str], list[str]]:
    """The methods of ``names`` that can run here, and a line for each one left out (not registered, or
    registered but unavailable here), naming it and why."""
    kept, left = [], []
    for name in dict.fromkeys(names):
        try:
            method = get_method(name)
            reason = method.reason if isinstance(method, Unavailable) else method.availability()
        except Exception as exc:  # noqa: BLE001 - a method missing from the registry is skipped, not fatal
            why = str(exc).splitlines()[0].split(";")[0][:200] if str(exc) else ""
            left.append(f"`{name}` is left out: {type(exc).__name__}: {why}")
            continue
        if reason:
            left.append(f"`{name}` is left out: unavailable here: {str(reason).splitlines()[0][:200]}")
        else:
            kept.append(name)
    return kept, left


# ---------------------------------------------------------------------------------------------
# The cells, through gear_harness.run
# ---------------------------------------------------------------------------------------------


def run_cells(problems: Sequence[str], methods: Sequence[str], rtols: Sequence[float], rounds: int, repeats: int,
              budget: float, db: Path, force: bool) -> pd.DataFrame:
    """The rows of ``problems`` × ``methods`` × ``rtols`` (nothing run when either is empty), run through
    ``gear_harness.run`` into the store ``db`` with ``rounds`` interleaved timing rounds."""
    if not problems or not methods or not rtols:
        return pd.DataFrame()
    return gear_harness.run(problems=list(problems), methods=list(methods), rtol=list(rtols), repeats=repeats,
                            time_budget=budget, rounds=rounds, db=str(db), force=force, progress=True)


def at(frame: pd.DataFrame, problem: str, method: str, rtol: float) -> pd.Series | None:
    """The row of (``problem``, ``method``, ``rtol``) in ``frame``, or None."""
    if frame.empty:
        return None
    same = (frame["problem"] == problem) & (frame["method"] == method) & np.isclose(
        numeric(frame, "rtol"), rtol, rtol=1e-9, atol=0.0)
    rows = frame[same]
    return rows.iloc[0] if len(rows) else None


def timed_ok(row: pd.Series | None) -> bool:
    """Whether ``row`` is an ok row with a wall time."""
    if row is None or row.get("status") != "ok":
        return False
    wall = pd.to_numeric(pd.Series([row.get("wall_median")]), errors="coerce").iloc[0]
    return bool(pd.notna(wall) and wall > 0)


def value(row: pd.Series | None, column: str) -> float:
    """``row[column]`` as a float (NaN when missing or not a number)."""
    if row is None:
        return math.nan
    number = pd.to_numeric(pd.Series([row.get(column)]), errors="coerce").iloc[0]
    return float(number) if pd.notna(number) else math.nan


# ---------------------------------------------------------------------------------------------
# Verdicts: the ratio against a target, judged with the measurement's noise (verdicts.robust)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Judged:
    """A time ratio (numerator / denominator of two rows' wall_median) with its bootstrap interval, and its
    verdict against each target: "met", "not met", "tie" (within the noise) or "–" (not measured)."""

    ratio: Spread
    verdicts: dict[float, str]
    notes: dict[float, str]


def ratio_rule(label: str, target: float) -> Callable[[pd.DataFrame], Verdict]:
    """The rule "the wall_median of the first row over that of the second ≤ ``target``" as a
    :func:`gear_harness.studies.verdicts.robust` rule."""
    def rule(rows: pd.DataFrame) -> Verdict:
        top, bottom = numeric(rows, "wall_median").to_numpy(float)
        ratio = top / bottom if bottom > 0 else math.nan
        return Verdict(f"{label} ≤ {target:g}", "issue 21, Targets", f"{label} {ratio:.3g}",
                       HOLDS if ratio <= target else FAILS, f"the median wall times' ratio ≤ {target:g}",
                       ratios=(TimeRatio(label, Spread(ratio)),))
    return rule


def judge(numerator: pd.Series | None, denominator: pd.Series | None, targets: Sequence[float],
          label: str) -> Judged:
    """``numerator`` / ``denominator`` judged against each of ``targets`` by :func:`robust` (the same
    resamples for every target: the same seed)."""
    if not (timed_ok(numerator) and timed_ok(denominator)):
        return Judged(Spread(math.nan), {t: "–" for t in targets}, {t: "not timed" for t in targets})
    rows = pd.DataFrame([numerator, denominator]).reset_index(drop=True)
    verdicts, notes, spread = {}, {}, Spread(math.nan)
    for target in targets:
        verdict = robust(ratio_rule(label, target), rows)
        spread = verdict.ratios[0].spread if verdict.ratios else spread
        if verdict.verdict == UNSTABLE:
            verdicts[target] = "tie"
            notes[target] = ", ".join(f"{'met' if w == HOLDS else 'not met'} {s:.0%}" for w, s in verdict.outcomes)
        else:
            verdicts[target] = "met" if verdict.verdict == HOLDS else "not met"
            notes[target] = "" if verdict.robustness.startswith("stable") else "noise not measured"
    return Judged(spread, verdicts, notes)


def word(judged: Judged, target: float) -> str:
    """The verdict of ``judged`` at ``target`` as printed: "**not met**" in bold, a tie with its shares."""
    verdict, note = judged.verdicts[target], judged.notes[target]
    text = "**not met**" if verdict == "not met" else verdict
    return f"{text} ({note})" if note else text


# ---------------------------------------------------------------------------------------------
# 1: the stiff set
# ---------------------------------------------------------------------------------------------


def target_table(frame: pd.DataFrame, kernels: Sequence[str], rivals: Sequence[str]) -> list[dict]:
    """One record per (problem, rtol, kernel, rival): the judged ratio and the paper study's contest."""
    records = []
    for problem in PROBLEMS:
        for rtol in TARGET_RTOLS:
            for kernel in kernels:
                g = at(frame, problem, kernel, rtol)
                for rival in rivals:
                    r = at(frame, problem, rival, rtol)
                    judged = judge(g, r, (TARGET, MOONSHOT), f"{kernel} / {rival}")
                    band = contest(g.to_dict(), r.to_dict()).outcome if timed_ok(g) and timed_ok(r) else "–"
                    records.append({"problem": problem, "rtol": rtol, "kernel": kernel, "rival": rival,
                                    "judged": judged, "contest": band, "gear_timed": timed_ok(g),
                                    "min_ratio": value(g, "wall_min") / value(r, "wall_min")
                                    if timed_ok(g) and timed_ok(r) else math.nan})
    return records


@dataclass(frozen=True)
class SameSteps:
    """The two kernels on one cell, solved in this process: each one's counters (the harness's count of rhs
    and Jacobian calls, the solver's of the rest), whether they are equal, the largest relative difference of
    the final states, and whether the run's rows (accuracy runs) have equal counters too."""

    problem: str
    rtol: float
    counters: dict[str, tuple[int | None, int | None]]
    status: tuple[str, str]
    y_difference: float
    rows_equal: bool | None

    @property
    def equal(self) -> bool:
        return all(a == b for a, b in self.counters.values()) and self.status[0] == self.status[1] == "ok"


def solve_counted(method_name: str, problem_name: str, rtol: float, **params) -> tuple[dict, str, np.ndarray | None]:
    """One solve of ``problem_name`` by ``method_name`` at ``rtol`` (the problem's atol, no output grid, as a timing
    run) on the harness's counting wrapper: its counters, status and final state."""
    problem = get_problem(problem_name, **params)
    counter = CallCounter()
    counted = instrument(problem, counter)
    request = Request(rtol=rtol, atol=resolve_atol(problem, rtol), max_steps=MAX_STEPS)
    solution = get_method(method_name).solve(counted, request)
    counters = solution.counters.as_dict()
    counters["nfev"], counters["njev"] = counter.nfev, counter.njev
    y = None if solution.y_final is None else np.asarray(solution.y_final, dtype=float)
    return counters, str(solution.status), y


def relative_difference(a: np.ndarray | None, b: np.ndarray | None) -> float:
    """max_i |a_i − b_i| / max(|a_i|, |b_i|) (0 where both are 0); NaN when either is missing."""
    if a is None or b is None or a.shape != b.shape:
        return math.nan
    scale = np.maximum(np.abs(a), np.abs(b))
    diff = np.abs(a - b)
    return float(np.max(np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0), 0.0))) if a.size else 0.0


def same_steps(frame: pd.DataFrame, cells: Sequence[tuple[str, float]]) -> list[SameSteps]:
    """:class:`SameSteps` of ``gear`` against ``gear-python`` on each (problem, rtol) of ``cells``."""
    out = []
    for problem, rtol in cells:
        ca, sa, ya = solve_counted(GEAR, problem, rtol)
        cb, sb, yb = solve_counted(GEAR_PYTHON, problem, rtol)
        ra, rb = at(frame, problem, GEAR, rtol), at(frame, problem, GEAR_PYTHON, rtol)
        rows_equal = None if ra is None or rb is None else all(
            (math.isnan(value(ra, c)) and math.isnan(value(rb, c))) or value(ra, c) == value(rb, c)
            for c in SAME_STEP_COUNTERS)
        out.append(SameSteps(problem, rtol, {c: (ca.get(c), cb.get(c)) for c in SAME_STEP_COUNTERS}, (sa, sb),
                             relative_difference(ya, yb), rows_equal))
    return out


def work_ratios(frame: pd.DataFrame) -> list[dict]:
    """Issue 19's work ratios: ``gear``'s nsteps and nfev over cvode-bdf's at each target rtol."""
    records = []
    for problem in PROBLEMS:
        for rtol in TARGET_RTOLS:
            g, c = at(frame, problem, GEAR, rtol), at(frame, problem, CVODE, rtol)
            ok = g is not None and c is not None and g.get("status") == c.get("status") == "ok"
            records.append({"problem": problem, "rtol": rtol,
                            "status": f"{'missing' if g is None else g['status']} / "
                                      f"{'missing' if c is None else c['status']}",
                            "nsteps": value(g, "nsteps") / value(c, "nsteps") if ok else math.nan,
                            "nfev": value(g, "nfev") / value(c, "nfev") if ok else math.nan})
    return records


def pareto_front(curve: pd.DataFrame, err_col: str) -> tuple[np.ndarray, np.ndarray]:
    """log(error), log(wall) of the runs no other run beats in both (sorted by error): a curve that is
    not monotone (err_final of an oscillator at loose tolerances) is judged by its best runs."""
    errs, walls_all = numeric(curve, err_col), numeric(curve, "wall_median")
    points = curve.assign(_e=errs, _w=walls_all)
    points = points[(points["_e"] > 0) & np.isfinite(points["_e"]) & (points["_w"] > 0)]
    points = points.sort_values(["_e", "_w"])
    errors, walls = [], []
    for err, wall in zip(points["_e"].to_numpy(float), points["_w"].to_numpy(float)):
        if not walls or wall < walls[-1]:
            errors.append(err)
            walls.append(wall)
    return np.log(errors[::-1]), np.log(walls[::-1])


#: where an error lies on a Pareto front: inside its range, below its smallest error, above its largest
INSIDE, BELOW, ABOVE = "inside", "below", "above"


def interpolate_wall(curve: pd.DataFrame, error: float, err_col: str) -> tuple[float, str]:
    """The wall time a method needs for ``error``, and where ``error`` lies on its Pareto front: :data:`INSIDE`
    (log-log interpolation between the front's two neighbouring runs), :data:`BELOW` (more accurate than its
    most accurate run: the method needs *more* than that run's wall, which is returned) or :data:`ABOVE` (less
    accurate than its least accurate run: it needs *at most* that run's wall, returned). The front is never
    extended: a segment's slope between two runs of nearly equal error would be extrapolated to any value."""
    le, lw = pareto_front(curve, err_col)
    if not len(le) or not (error > 0 and math.isfinite(error)):
        return math.nan, INSIDE
    order = np.argsort(le)
    le, lw = le[order], lw[order]
    x = math.log(error)
    if x < le[0]:
        return float(np.exp(lw[0])), BELOW
    if x > le[-1]:
        return float(np.exp(lw[-1])), ABOVE
    if len(le) == 1:
        return float(np.exp(lw[0])), INSIDE
    i = int(np.clip(np.searchsorted(le, x) - 1, 0, len(le) - 2))
    return float(np.exp(lw[i] + (lw[i + 1] - lw[i]) * (x - le[i]) / (le[i + 1] - le[i]))), INSIDE


def bounded(ratio: float, where: str) -> str:
    """A matched-accuracy ratio as printed: ``0.42``, ``< 0.42`` (the rival needs more than the wall it was
    divided by: :data:`BELOW`) or ``≥ 0.42`` (:data:`ABOVE`)."""
    if not math.isfinite(ratio):
        return "–"
    return {INSIDE: "", BELOW: "< ", ABOVE: "≥ "}[where] + f"{ratio:.2f}"


def matched_verdict(values: Sequence[tuple[float, str]], target: float) -> str:
    """Issue 19's target (every ratio ≤ ``target``) over matched-accuracy ratios, bounds included: not met when a
    ratio, or a lower bound (≥), exceeds it; met when every ratio and every upper bound (<) is within it;
    else undecided."""
    if any(r > target for r, w in values if w in (INSIDE, ABOVE)):
        return "**not met**"
    if all(r <= target for r, w in values if w in (INSIDE, BELOW)):
        return "met"
    return "undecided (a bound straddles the target)"


def matched_accuracy(frame: pd.DataFrame, kernels: Sequence[str], rivals: Sequence[str]) -> list[dict]:
    """For each problem, target rtol and kernel: the kernel's wall time over the wall time each rival needs for
    the kernel's error (err_final), on the rival's Pareto front over every tolerance run; and whether that
    error lies inside the front (:func:`interpolate_wall`)."""
    records = []
    for problem in PROBLEMS:
        group = frame[(frame["problem"] == problem) & (frame["status"] == "ok")]
        for rtol in TARGET_RTOLS:
            for kernel in kernels:
                g = at(frame, problem, kernel, rtol)
                record = {"problem": problem, "rtol": rtol, "kernel": kernel, "error": value(g, "err_final"),
                          "wall": value(g, "wall_median") if timed_ok(g) else math.nan}
                for rival in rivals:
                    other, where = interpolate_wall(group[group["method"] == rival], record["error"], "err_final")
                    record[rival] = (record["wall"] / other if other > 0 else math.nan, where)
                records.append(record)
    return records


# ---------------------------------------------------------------------------------------------
# 3: the cost of one right-hand side call, for the per-step overhead
# ---------------------------------------------------------------------------------------------


def rhs_seconds(problem_name: str, blocks: int, calls: int = 20_000) -> list[float]:
    """Seconds per call of ``problem_name``'s right-hand side, one value per timed block of ``calls`` calls
    (``blocks`` blocks), on the states an LSODA solve at rtol 1e-6 visits, in this process with the BLAS and
    OpenMP pools at one thread and the garbage collector off."""
    problem = get_problem(problem_name)
    sol = solve_ivp(problem.rhs, problem.t_span, np.array(problem.y0, dtype=float), method="LSODA",
                    jac=problem.jac, rtol=1e-6, atol=problem.suggested_atol(1e-6))
    states = [(float(t), np.ascontiguousarray(sol.y[:, i])) for i, t in enumerate(sol.t)]
    cycle = (states * (calls // len(states) + 1))[:calls]
    rhs = problem.rhs
    out = []
    with limited_threads(1):
        for _ in range(blocks):
            gc.collect()
            gc.disable()
            try:
                start = time.perf_counter()
                for t, y in cycle:
                    rhs(t, y)
                out.append((time.perf_counter() - start) / calls)
            finally:
                gc.enable()
    return out


def overhead_table(frame: pd.DataFrame, methods: Sequence[str], t_rhs: float) -> list[dict]:
    """Per rtol and method on :data:`OVERHEAD_PROBLEM`: wall / nsteps and (wall − nfev · t_rhs) / nsteps, in µs."""
    records = []
    for rtol in TARGET_RTOLS:
        for method in methods:
            row = at(frame, OVERHEAD_PROBLEM, method, rtol)
            wall, nsteps, nfev = value(row, "wall_median"), value(row, "nsteps"), value(row, "nfev")
            ok = timed_ok(row) and nsteps > 0
            records.append({"rtol": rtol, "method": method, "status": "missing" if row is None else row["status"],
                            "wall": wall, "nsteps": nsteps, "nfev": nfev,
                            "per_step": 1e6 * wall / nsteps if ok else math.nan,
                            "rhs_share": nfev * t_rhs / wall if ok else math.nan,
                            "overhead": 1e6 * (wall - nfev * t_rhs) / nsteps if ok else math.nan})
    return records


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def fmt(x, spec: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def kept_section(out: Path) -> str:
    """The section :data:`CHOICES_HEADING` to the end, from the report at ``out`` when it holds it, else from
    :data:`REPORT`; ``RuntimeError`` naming both when neither does (the section is quoted, never measured)."""
    for path in dict.fromkeys((out, REPORT)):
        if path.exists():
            _, heading, rest = path.read_text().partition(CHOICES_HEADING)
            if heading:
                return heading + rest
    raise RuntimeError(f"neither {out} nor {REPORT} holds the section {CHOICES_HEADING!r}, which this run must carry "
                       "over verbatim: restore it (git show HEAD:results/benchmarks/gear.md) before running")


def tally(records: Sequence[dict], kernel: str, rival: str, target: float) -> str:
    """"met m, tie t, not met n of c; largest ratio r (cell)" over the records of ``kernel`` against ``rival``."""
    rows = [r for r in records if r["kernel"] == kernel and r["rival"] == rival]
    words = [r["judged"].verdicts[target] for r in rows]
    timed = [r for r in rows if math.isfinite(r["judged"].ratio.value)]
    # a cell gear did not solve (or time) counts against it; one where only the rival has no time is not judged
    own = [r for r in rows if r["judged"].verdicts[target] == "–" and not r["gear_timed"]]
    theirs = [r for r in rows if r["judged"].verdicts[target] == "–" and r["gear_timed"]]
    text = f"met {words.count('met')}, tie {words.count('tie')}, not met {words.count('not met')} of {len(rows)}"
    if own:
        text += f"; gear not timed in {len(own)} (" + ", ".join(f"{r['problem']} {r['rtol']:g}" for r in own) + ")"
    if theirs:
        text += (f"; not judged: {len(theirs)} where `{rival}` has no time ("
                 + ", ".join(f"{r['problem']} {r['rtol']:g}" for r in theirs) + ")")
    if timed:
        worst = max(timed, key=lambda r: r["judged"].ratio.value)
        text += f"; largest ratio {worst['judged'].ratio.value:.2f} ({worst['problem']}, rtol {worst['rtol']:g})"
    judged = [w for w in words if w != "–"]
    overall = ("**not met**" if "not met" in judged or own or not judged else
               "met" if all(w == "met" for w in judged) else "met within the noise")
    return f"{overall}: {text}"


def why_not(frame: pd.DataFrame, methods: Sequence[str]) -> list[str]:
    """A line per row of ``methods`` at a target rtol that has no wall time: its status and message, or why its
    timing runs gave none (``timing_message``)."""
    lines = []
    for problem in PROBLEMS:
        for rtol in TARGET_RTOLS:
            for m in methods:
                row = at(frame, problem, m, rtol)
                if row is None or timed_ok(row):
                    continue
                why = row.get("timing_message") if row["status"] == "ok" else row.get("message")
                lines.append(f"* {problem}, `{m}`, rtol {rtol:g}: {row['status']}"
                             + (", untimed" if row["status"] == "ok" else "")
                             + (f": {why}" if isinstance(why, str) and why else ""))
    return lines + [""] if lines else []


def plural(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("" if count == 1 else "s")


def kernel_label(method: str, kernel: str) -> str:
    """``gear`` with the kernel it runs here; ``gear-python`` as the Python kernel."""
    if method == GEAR:
        return f"`gear` ({kernel})"
    return "`gear-python` (python)" if method == GEAR_PYTHON else f"`{method}`"


@dataclass
class Measured:
    """Everything a run measured, as the report shows it: which kernel ``gear`` ran (``kernel``: kind and
    sentence), the methods run and the lines of those left out, the stiff-set rows (``frame``) and the
    Brusselator's (``bruss``), the analyses of each section, the right-hand side timings (``rhs``: seconds per
    call, blocks ``before`` and ``after`` the cells), the load averages at the start and the end, and how many
    cells were taken from the store rather than run (``reused``, with ``--resume``)."""

    kernel: tuple[str, str]
    methods: list[str]
    left: list[str]
    frame: pd.DataFrame
    targets: list[dict]
    steps: list[SameSteps]
    work: list[dict]
    matched: list[dict]
    bruss: pd.DataFrame
    bruss_judged: dict[str, Judged]
    rhs: dict[str, list[float]]
    overhead: list[dict]
    loads: tuple[float, float]
    reused: int

    @property
    def kernels(self) -> list[str]:
        return [k for k in KERNELS if k in self.methods]


def write_report(out: Path, command: str, seconds: float, plan: Plan, m: Measured, kept: str) -> None:
    """The report at ``out`` (and its figures beside it): the sections of the module docstring, then ``kept``."""
    prov = provenance()
    kind, kernel_text = m.kernel
    kernels, methods, left, frame, targets, steps = m.kernels, m.methods, m.left, m.frame, m.targets, m.steps
    work, matched, bruss, bruss_judged, rhs, overhead, loads = (m.work, m.matched, m.bruss, m.bruss_judged, m.rhs,
                                                                m.overhead, m.loads)
    t_rhs = statistics.median(rhs["before"] + rhs["after"])
    lines = [
        "# The handwritten Gear method, both kernels, against CVODE, LSODA and SciPy's BDF (issue 21)",
        "",
        f"Written by `{command}` on {time.strftime('%Y-%m-%d %H:%M %Z')} in {seconds / 60:.1f} min. "
        f"{commit_sentence(prov.get('git_commit'))}",
        "",
        f"Machine: {prov.get('cpu')}, {prov.get('cores')} CPUs, possibly shared with other work; load average (1 min) "
        f"{loads[0]:.2f} at the start and {loads[1]:.2f} at the end. Python {prov.get('python')}, NumPy "
        f"{prov.get('numpy')}, SciPy {prov.get('scipy')}, scikits.odes {prov.get('scikits_odes')}, SUNDIALS "
        f"{prov.get('sundials')}; BLAS and OpenMP pools at one thread.",
        "",
        f"**Kernel.** {kernel_text}",
        "",
    ]
    if left:
        lines += ["**Left out.** " + "; ".join(left) + ".", ""]
    lines += [
        f"**How.** Every cell through `gear_harness.run`: an isolated child process, an accuracy run with the output "
        f"grid, then timing runs without it (warm-up, GC off). The stiff-set cells at rtol "
        f"{', '.join(f'{r:g}' for r in TARGET_RTOLS)} share up to {plan.repeats} timing runs and "
        f"{plan.time_budget:g} s "
        f"over {plan.rounds} interleaved rounds (each later round in a fresh process, every cell's round k before any "
        f"cell's round k + 1); wall = the median of all a cell's samples; every ratio is of two cells of this run. "
        + (f"The other tolerances of the work-precision curves ({', '.join(f'{r:g}' for r in plan.curve_rtols)}) "
           f"ran for {', '.join(f'`{m}`' for m in CURVE_METHODS if m in methods)} with {plan.curve_rounds} rounds "
           "and up "
           f"to {plan.curve_repeats} runs. " if plan.curve_rtols else "No other tolerances (quick run). ")
        + "atol: each problem's suggestion. Errors: `err_final`, the largest relative error at t_end against the "
        "IVP Test Set's reference."
        + (f" **{m.reused} cells were taken from the store** (`--resume`: finished by an earlier run), not run now: "
           "their ratios are not all of one run." if m.reused else ""),
        "",
        f"**Verdicts.** A cell's verdict on \"ratio ≤ target\" is `gear_harness.studies.verdicts.robust` on that rule: "
        f"the rule is run again on bootstrap resamples of the two cells' timing samples; when another outcome "
        f"replaces it in more than {UNSTABLE_SHARE:.0%} of them (the verdicts' *unstable*), the cell is a **tie**: "
        f"the target lies within the noise of the measurement (the shares of each outcome in brackets). Ratios are "
        f"printed with the {INTERVAL:.0%} interval of their resampled values. *2× band*: the paper study's "
        f"`comparison.contest` of gear against the rival (win, tie or loss: time within {TIE_FACTOR:g}× is a tie, a "
        "time lead the rhs calls contradict too); it is shown, not used: a band of 2× on each side is wider than the "
        "gap between the target and the moonshot. A row of the targets' table is *met* when every cell is met, "
        "*met within the noise* when the others are ties, *not met* when a cell is not met or gear has no time "
        "there; a cell where only the rival has no time is not judged (and named).",
        "",
        "## Targets",
        "",
        "| target | kernel | result |",
        "|---|---|---|",
    ]
    for rival in RIVALS:
        if rival not in methods:
            continue
        for target, name in ((TARGET, "target"), (MOONSHOT, "moonshot")):
            for k in kernels:
                lines.append(f"| (1) gear wall ≤ {target:g}× `{rival}` on every stiff-set cell ({name}) | "
                             f"{kernel_label(k, kind)} | {tally(targets, k, rival, target)} |")
    if bruss_judged:
        for k, judged in bruss_judged.items():
            lines.append(f"| (2) {BRUSSELATOR} N = {BRUSSELATOR_N}, rtol {BRUSSELATOR_RTOL:g}: gear wall ≤ "
                         f"`{BRUSSELATOR_RIVAL}` | {kernel_label(k, kind)} | {word(judged, MOONSHOT)}: ratio "
                         f"{judged.ratio.text('.3g')} |")
    per_step = {(r["method"], r["rtol"]): r for r in overhead}
    mid = TARGET_RTOLS[len(TARGET_RTOLS) // 2]
    reported = [m for m in OVERHEAD_METHODS if m in methods]
    lines.append(f"| (3) per-step overhead on {OVERHEAD_PROBLEM}, rtol {mid:g}: (wall − nfev · t_rhs) / nsteps | all | "
                 "reported: " + ", ".join(f"{kernel_label(m, kind)} {fmt(per_step[(m, mid)]['overhead'], '.1f')} µs"
                                          for m in reported) + " |")
    if len(steps):
        equal = sum(s.equal for s in steps)
        worst = max((s.y_difference for s in steps if math.isfinite(s.y_difference)), default=math.nan)
        lines.append("| the two kernels take the same steps | both | "
                     f"{'met' if equal == len(steps) else '**not met**'}: "
                     f"{equal} of {len(steps)} cells with equal counters; largest relative difference of y_final "
                     f"{fmt(worst, '.1e')} (issue: 1e-13) |")
    ratios = [max(r["nsteps"], r["nfev"]) for r in work if math.isfinite(r["nsteps"])]
    if ratios:
        lines.append(f"| issue 19: nsteps and nfev ≤ {WORK_TARGET:g}× `{CVODE}` at each target rtol | "
                     "steps of `gear` | "
                     f"{'met' if max(ratios) <= WORK_TARGET else '**not met**'}: largest ratio {max(ratios):.2f} |")
    for k in kernels:
        vs = [r[SCIPY_BDF] for r in matched
              if r["kernel"] == k and SCIPY_BDF in r and math.isfinite(r[SCIPY_BDF][0])]
        inside = [r for r, w in vs if w == INSIDE]
        if vs:
            lines.append(f"| issue 19: time ≤ {MATCHED_TARGET:g}× `{SCIPY_BDF}`'s at matched accuracy | "
                         f"{kernel_label(k, kind)} | {matched_verdict(vs, MATCHED_TARGET)}: "
                         + (f"largest interpolated ratio {max(inside):.2f}, median {statistics.median(inside):.2f}"
                            if inside else "no interpolated ratio")
                         + (f"; {len(vs) - len(inside)} of {len(vs)} are bounds" if len(inside) < len(vs) else "")
                         + " |")
    lines += ["", "## 1. The stiff set: wall times", "",
              "Median wall time [ms] of each cell; `gear-python / gear`: how much faster the kernel of `gear` is.", ""]
    shown = [m for m in TARGET_METHODS if m in methods]
    header = "| problem | rtol | " + " | ".join(kernel_label(m, kind) for m in shown) + " |"
    both = GEAR in methods and GEAR_PYTHON in methods
    lines += [header + (" gear-python / gear |" if both else ""),
              "|---|---|" + "---:|" * (len(shown) + both)]
    for problem in PROBLEMS:
        for rtol in TARGET_RTOLS:
            cells = []
            for m in shown:
                row = at(frame, problem, m, rtol)
                cells.append(fmt(1e3 * value(row, "wall_median"), ".2f") if timed_ok(row)
                             else "missing" if row is None else "untimed" if row["status"] == "ok"
                             else str(row["status"]))
            if both:
                cells.append(fmt(value(at(frame, problem, GEAR_PYTHON, rtol), "wall_median")
                                 / value(at(frame, problem, GEAR, rtol), "wall_median"), ".2f"))
            lines.append(f"| {problem} | {rtol:g} | " + " | ".join(cells) + " |")
    lines += ["", *why_not(frame, shown)]
    for rival in RIVALS:
        if rival not in methods:
            continue
        lines += ["", f"## 1. The stiff set: gear / `{rival}`", "",
                  f"Per kernel: the wall-time ratio [{INTERVAL:.0%} interval], the verdict against the target "
                  f"{TARGET:g} and the moonshot {MOONSHOT:g}, the 2× band's outcome, and the ratio of the two cells' "
                  "fastest samples (*min*: shown, not judged; on a shared machine a solve of a few milliseconds can "
                  "lose whole time slices to other processes, and the fastest sample is the least disturbed).", ""]
        head = "| problem | rtol | " + " | ".join(
            f"{kernel_label(k, kind)} ratio | ≤ {TARGET:g} | ≤ {MOONSHOT:g} | 2× band | min" for k in kernels) + " |"
        lines += [head, "|---|---|" + "---:|:--|:--|:--|---:|" * len(kernels)]
        for problem in PROBLEMS:
            for rtol in TARGET_RTOLS:
                cells = []
                for k in kernels:
                    rec = next(r for r in targets if r["problem"] == problem and r["rtol"] == rtol
                               and r["kernel"] == k and r["rival"] == rival)
                    j = rec["judged"]
                    cells += [j.ratio.text(".2f"), word(j, TARGET), word(j, MOONSHOT), rec["contest"],
                              fmt(rec["min_ratio"], ".2f")]
                lines.append(f"| {problem} | {rtol:g} | " + " | ".join(cells) + " |")
    if steps:
        lines += ["", "## 1. Do the two kernels take the same steps?", "",
                  "Each cell solved once by each kernel in this process, without output grid, on the harness's "
                  "counting wrapper (nfev and njev: the wrapper's counts; the rest the solver's). A counter is shown "
                  "once when the two agree, as `compiled / python` when not. *rows*: whether the run's rows (the "
                  "accuracy runs, with the output grid and the events) have equal counters too. y_final: the largest "
                  "relative "
                  "difference of the final states, max |a − b| / max(|a|, |b|).", "",
                  "| problem | rtol | " + " | ".join(SAME_STEP_COUNTERS) + " | same steps | rows | y_final rel. diff |",
                  "|---|---|" + "---:|" * len(SAME_STEP_COUNTERS) + ":--|:--|---:|"]
        for s in steps:
            cells = [str(a) if a == b else f"**{a} / {b}**" for a, b in s.counters.values()]
            same = ("yes" if s.equal else "**no**" if s.status == ("ok", "ok")
                    else f"**{s.status[0]} / {s.status[1]}**")
            rows = "–" if s.rows_equal is None else "yes" if s.rows_equal else "**no**"
            lines.append(f"| {s.problem} | {s.rtol:g} | " + " | ".join(cells) + f" | {same} | {rows} | "
                         f"{fmt(s.y_difference, '.1e')} |")
    lines += ["", "## 1. Work: gear / cvode-bdf at the same rtol (issue 19)", "",
              "| problem | rtol | nsteps gear/cvode | nfev gear/cvode | status gear / cvode |",
              "|---|---|---:|---:|:--|"]
    for r in work:
        lines.append(f"| {r['problem']} | {r['rtol']:g} | {fmt(r['nsteps'], '.2f')} | {fmt(r['nfev'], '.2f')} | "
                     f"{r['status']} |")
    rivals = [m for m in MATCHED_RIVALS if m in methods]
    lines += ["", "## 1. Time at matched accuracy", "",
              "Gear's wall time over the wall time the rival needs for gear's error (err_final), interpolated log-log "
              "on the rival's Pareto front over every tolerance run (its runs that no other of its runs beats in both "
              "error and time). Where gear's error lies outside the front the ratio is a bound, never an "
              "extrapolation: "
              "`< r` when gear is more accurate than the rival's most accurate run (the rival would need more than "
              "that run's time), `≥ r` when less accurate than its least accurate run. Both "
              "kernels have the same error where they take the same steps.", "",
              "| problem | rtol | gear err_final | " + " | ".join(
                  f"{kernel_label(k, kind)} / `{m}`" for k in kernels for m in rivals) + " |",
              "|---|---|---:|" + "---:|" * (len(kernels) * len(rivals))]
    for problem in PROBLEMS:
        for rtol in TARGET_RTOLS:
            recs = {r["kernel"]: r for r in matched if r["problem"] == problem and r["rtol"] == rtol}
            if not recs:
                continue
            cells = []
            for k in kernels:
                for m in rivals:
                    cells.append(bounded(*recs[k][m]))
            error = next(iter(recs.values()))["error"]
            lines.append(f"| {problem} | {rtol:g} | {fmt(error, '.2e')} | " + " | ".join(cells) + " |")
    lines += ["", f"## 2. Scale: {BRUSSELATOR}, N = {BRUSSELATOR_N} (n = {2 * BRUSSELATOR_N ** 2}), rtol "
              f"{BRUSSELATOR_RTOL:g}", "",
              f"Through `gear_harness.run` as above ({plural(plan.bruss_rounds, 'round')}, up to "
              f"{plural(plan.bruss_repeats, 'timing run')}), "
              "against the problem's computed reference; gear with the sparse Jacobian and SuperLU, "
              f"`{BRUSSELATOR_RIVAL}` CVODE's SPGMR preconditioned by the SuperLU factors of I − γJ. Ratio: gear over "
              f"`{BRUSSELATOR_RIVAL}` [{INTERVAL:.0%} interval]; verdict on gear ≤ it.", ""]
    if bruss.empty:
        lines.append("Not run.")
    else:
        lines += ["| method | status | wall [s] | samples | nsteps | nreject | nfev | njev | nlu | err_final | ratio | "
                  "verdict |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|:--|"]
        for m in BRUSSELATOR_METHODS:
            row = at(bruss, BRUSSELATOR, m, BRUSSELATOR_RTOL)
            if row is None:
                continue
            judged = bruss_judged.get(m)
            lines.append(
                f"| {kernel_label(m, kind)} | {row['status']} | {fmt(value(row, 'wall_median'), '.2f')} | "
                f"{fmt(value(row, 'repeats'), '.0f')} | "
                + " | ".join(fmt(value(row, c), '.0f') for c in ("nsteps", "nreject", "nfev", "njev", "nlu"))
                + f" | {fmt(value(row, 'err_final'), '.2e')} | {judged.ratio.text('.3g') if judged else '–'} | "
                f"{word(judged, MOONSHOT) if judged else '–'} |")
        a, b = at(bruss, BRUSSELATOR, GEAR, BRUSSELATOR_RTOL), at(bruss, BRUSSELATOR, GEAR_PYTHON, BRUSSELATOR_RTOL)
        if a is not None and b is not None:
            differ = [c for c in SAME_STEP_COUNTERS if value(a, c) != value(b, c)]
            lines += ["", "The two kernels' rows (accuracy runs): "
                      + (f"the counters {', '.join(differ)} differ." if differ else
                         f"the same {', '.join(SAME_STEP_COUNTERS)}.")]
    lines += ["", f"## 3. Per-step overhead on {OVERHEAD_PROBLEM}", "",
              f"`{OVERHEAD_PROBLEM}`: the IVP Test Set's van der Pol in scaled form (ε = 1e-6, n = 2, on [0, 2]), the "
              f"cells of section 1. t_rhs = {1e6 * t_rhs:.2f} µs per call of its right-hand side (the median of "
              f"{len(rhs['before'])} blocks of calls before the cells, median "
              f"{1e6 * statistics.median(rhs['before']):.2f} "
              f"µs, and {len(rhs['after'])} after them, median {1e6 * statistics.median(rhs['after']):.2f} µs; on the "
              "states an LSODA solve visits, BLAS at one thread, GC off). *wall / nsteps*: the cell's median wall time "
              "over its accepted steps; *overhead*: (wall − nfev · t_rhs) / nsteps, nfev the harness's count of the "
              "cell's rhs calls (the Jacobian's calls, a 2 × 2 matrix, stay in the overhead); *rhs share*: "
              "nfev · t_rhs / wall.", "",
              "| rtol | method | status | wall [ms] | nsteps | nfev | wall / nsteps [µs] | overhead [µs/step] | "
              "rhs share |", "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in overhead:
        lines.append(f"| {r['rtol']:g} | {kernel_label(r['method'], kind)} | {r['status']} | "
                     f"{fmt(1e3 * r['wall'], '.2f')} | {fmt(r['nsteps'], '.0f')} | {fmt(r['nfev'], '.0f')} | "
                     f"{fmt(r['per_step'], '.1f')} | {fmt(r['overhead'], '.1f')} | {fmt(r['rhs_share'], '.0%')} |")
    lines += ["", "## Work-precision diagrams", ""]
    for problem in PROBLEMS:
        name = f"{out.stem}_{problem}.png"
        path = work_precision_figure(frame[frame["problem"] == problem], problem, out.parent / name)
        if path is not None:
            lines += [f"![{problem}]({name})", ""]
    lines += ["## All cells", ""]
    cols = ["problem", "method", "rtol", "status", "err_final", "nsteps", "nreject", "nfev", "njev", "nlu",
            "wall_median", "repeats", "rounds"]
    table = frame[[c for c in cols if c in frame]].sort_values(["problem", "method", "rtol"],
                                                              ascending=[True, True, False])
    counts = [c for c in ("nsteps", "nreject", "nfev", "njev", "nlu", "repeats", "rounds") if c in table]
    table = table.assign(**{c: numeric(table, c).map(lambda v: "–" if math.isnan(v) else f"{v:.0f}") for c in counts})
    lines += [table.to_markdown(index=False, floatfmt=".3g"), "", ""]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + kept)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: fewer rounds, repeats and tolerances")
    parser.add_argument("--resume", action="store_true",
                        help="keep the cells the store has finished (default: every cell runs now, so that every "
                             "ratio is of one run)")
    parser.add_argument("--out", type=Path, default=REPORT, help=f"the report to write ({REPORT.relative_to(ROOT)})")
    parser.add_argument("--db", type=Path, default=DB, help=f"the store ({DB.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    plan = QUICK if args.quick else FULL
    out, db = args.out.resolve(), args.db.resolve()
    kept = kept_section(out)  # before anything runs: a run that could not write its report is not started
    command = ("python benchmarks/gear_bench.py" + (" --quick" if args.quick else "")
               + (" --resume" if args.resume else ""))
    if out != REPORT:
        command += f" --out {args.out}"
    if db != DB:
        command += f" --db {args.db}"
    db.parent.mkdir(parents=True, exist_ok=True)
    loads = [os.getloadavg()[0]]
    started = time.perf_counter()
    kernel = gear_kernel()
    methods, left = usable(TARGET_METHODS + (BRUSSELATOR_RIVAL,))
    kernels = [k for k in KERNELS if k in methods]
    print(kernel[1], *left, sep="\n", flush=True)
    rhs = {"before": rhs_seconds(OVERHEAD_PROBLEM, plan.rhs_blocks)}
    frame = run_cells(PROBLEMS, [m for m in TARGET_METHODS if m in methods], TARGET_RTOLS, plan.rounds, plan.repeats,
                      plan.time_budget, db, not args.resume)
    curve = run_cells(PROBLEMS, [m for m in CURVE_METHODS if m in methods], plan.curve_rtols, plan.curve_rounds,
                      plan.curve_repeats, plan.curve_budget, db, not args.resume)
    bruss = run_cells([BRUSSELATOR_SPEC], [m for m in BRUSSELATOR_METHODS if m in methods], [BRUSSELATOR_RTOL],
                      plan.bruss_rounds, plan.bruss_repeats, plan.bruss_budget, db, not args.resume)
    reused = sum(len(f.attrs.get("skipped", ())) for f in (frame, curve, bruss) if not f.empty)
    rhs["after"] = rhs_seconds(OVERHEAD_PROBLEM, plan.rhs_blocks)
    frame = pd.concat([f for f in (frame, curve) if not f.empty], ignore_index=True)
    frame = frame[frame["problem"].isin(PROBLEMS)]
    targets = target_table(frame, kernels, [r for r in RIVALS if r in methods])
    cells = [(p, r) for p in PROBLEMS for r in TARGET_RTOLS]
    steps = same_steps(frame, cells) if GEAR in kernels and GEAR_PYTHON in kernels else []
    work = work_ratios(frame)
    matched = matched_accuracy(frame, kernels, [m for m in MATCHED_RIVALS if m in methods])
    rival_row = at(bruss, BRUSSELATOR, BRUSSELATOR_RIVAL, BRUSSELATOR_RTOL)
    bruss_judged = {} if bruss.empty else {
        k: judge(at(bruss, BRUSSELATOR, k, BRUSSELATOR_RTOL), rival_row, (MOONSHOT,), f"{k} / {BRUSSELATOR_RIVAL}")
        for k in kernels}
    overhead = overhead_table(frame, [m for m in OVERHEAD_METHODS if m in methods],
                              statistics.median(rhs["before"] + rhs["after"]))
    loads.append(os.getloadavg()[0])
    measured = Measured(kernel, methods, left, frame, targets, steps, work, matched, bruss, bruss_judged, rhs, overhead,
                        (loads[0], loads[1]), reused)
    write_report(out, command, time.perf_counter() - started, plan, measured, kept)
    for rival in RIVALS:
        for k in kernels:
            print(f"{k} / {rival} ≤ {TARGET:g}: {tally(targets, k, rival, TARGET)}")
    for k, judged in bruss_judged.items():
        print(f"{BRUSSELATOR} N={BRUSSELATOR_N}: {k} / {BRUSSELATOR_RIVAL} {judged.ratio.text('.3g')}: "
              f"{word(judged, MOONSHOT)}")
    if steps:
        print(f"same steps: {sum(s.equal for s in steps)} of {len(steps)} cells")
    print(f"wrote {out} in {(time.perf_counter() - started) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

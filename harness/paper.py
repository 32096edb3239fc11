"""The study ``wang-wen-2006``: Wang & Wen (2006) reproduced whole, and each of its claims put to the test.

Y. X. Wang, J. M. Wen, "Gear method for solving differential equations of gear systems", J. Phys.: Conf.
Ser. 48 (2006) 143–148. The paper compares four methods on a nonlinear pendulum (its Table 1, sec. 4.1),
shows the steady state of a spur gear pair (its eq. 9, Figure 3, sec. 4.2) and claims that Gear's method
(BDF) is more precise and more efficient than the others, solves stiff equations they cannot, changes step
and order automatically and suits large systems.

:data:`WANG_WEN_2006` runs five stages (:data:`STAGES`): the pendulum with every built-in method (the
paper's four rows among them, every k of the k-step Gear formula); the gear pair with both backlash
models; two stiff problems of the IVP Test Set; and a large sparse problem. :func:`write` turns their
stored rows into ``results/wang-wen-2006/report.md``: Table 1 beside ours, the work-precision diagrams
and cost-to-accuracy tables, Figure 3, the step and order of Gear along two solutions, the large
problem's time and memory, and the verdict table. Every verdict is computed here from the rows by the
rules stated beside it (:func:`verdicts`); nothing in the report is written by hand, so another machine
changes its times, not its reasoning.

Symbols: θ the pendulum's angle (rad), θmax its peak, h a fixed step (s of the problem's time), rtol a
relative tolerance, k the step number of eq. 18 (its order), q the current order of the variable-order
Gear method; "% error" is |value − exact| / exact × 100.
"""

from __future__ import annotations

import json
import math
import platform
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .figures import closing, numeric, save_png, work_precision_plot
from .report import (
    PAPER_TABLE_1,
    ReportOptions,
    _cost_part,
    _glossary,
    _provenance_footer,
    _Staged,
    escape,
    plain,
    summary_table,
)
from .reproduce import Stage, Study, stage_summary
from .tables import observed_order, time_unit
from .text import clean_text

# ---------------------------------------------------------------------------------------------
# What the paper prints
# ---------------------------------------------------------------------------------------------

#: the paper's exact peak angle of the pendulum (sec. 4.1), printed to 14 digits
PAPER_EXACT_ANGLE = 0.09586819289916
#: Table 1's rows: the paper's name and the registered method that stands for it
TABLE_1_METHODS = {
    "Instantaneous linear algorithm": "instantaneous-linear",
    "Taylor method": "taylor",
    "State space method": "state-space",
    "GEAR method": "gear-k",
}
#: the step of Table 1 (s)
TABLE_STEP = 0.001
#: the k-step Gear formula (eq. 18) for k = 1 … 6, by k (``gear-k`` is Table 1's, k = 4)
GEAR_K = {1: "gear-k1", 2: "gear-k2", 3: "gear-k3", 4: "gear-k", 5: "gear-k5", 6: "gear-k6"}
#: the methods the paper names besides its Table 1 (sec. 1: "Euler method, fourth order Runge-Kutta method,
#: ADAMS method, state-space method"): with Table 1's other rows, the "other methods" of its claims
PAPER_OTHERS = ("euler", "rk4", "adams", "instantaneous-linear", "state-space", "taylor")
#: the two Gear methods of the harness: the paper's fixed-step eq. 18 and the variable-step, variable-order code
GEAR_METHODS = ("gear-k", "gear")
#: peak-angle error targets of the cost-to-accuracy table (%)
PEAK_TARGETS = (1e-4, 1e-7, 1e-10)
#: "comparable accuracy" for an adaptive method's row in Table 1: the paper's GEAR row as printed (%)
COMPARABLE_PCT = 1e-8

# ---------------------------------------------------------------------------------------------
# The stages
# ---------------------------------------------------------------------------------------------

_OTHER_K = tuple(name for k, name in GEAR_K.items() if k != 4)
#: mesh periods of settling in the gear-pair stage (the problem's default is 40)
GEAR_PAIR_SETTLE = 10
#: the stiff stages' limits per solve: an explicit method stuck on the stability limit fails at the step limit
#: (or the time limit) instead of running for minutes; either is a row with its status
STIFF_MAX_STEPS = 20_000
STIFF_TIME_LIMIT = 10.0

STAGES = (
    Stage("pendulum", ("pendulum",), rtols=(1e-4, 1e-6, 1e-8, 1e-10, 1e-12), steps=(0.02, 0.01, 0.005, 0.002, 0.001),
          why="Table 1 (sec. 4.1): every built-in method, fixed-step ones over h, adaptive ones over rtol; every k "
              "of eq. 18", time_limit=60.0),
    Stage("gear-pair", (f"gear-pair:settle_periods={GEAR_PAIR_SETTLE}",
                        f"gear-pair:backlash=exact,settle_periods={GEAR_PAIR_SETTLE}"),
          rtols=(1e-4, 1e-6, 1e-8, 1e-10), steps=(0.2, 0.1, 0.05), exclude=_OTHER_K, repeats=3, time_budget=0.5,
          time_limit=60.0,
          why=f"eq. 9 with the paper's poly7 backlash and with the exact dead zone (sec. 2, 4.2), the paper's example "
              f"gear from rest over {GEAR_PAIR_SETTLE} + 4 mesh periods (fewer than Figure 3's settling, to keep the "
              "study within minutes: the comparison needs the transient as much as the steady state)"),
    Stage("rober", ("rober",), rtols=(1e-4, 1e-7, 1e-10), steps=(1e8, 1e7), exclude=_OTHER_K, repeats=3,
          time_budget=0.5, time_limit=STIFF_TIME_LIMIT, max_steps=STIFF_MAX_STEPS,
          why="stiff (sec. 1 and 5: \"can solve stiff differential equations\"): Robertson's reaction on [0, 1e11]"),
    Stage("vdpol", ("vdpol",), rtols=(1e-4, 1e-7, 1e-10), steps=(1e-3, 2e-4), exclude=_OTHER_K, repeats=3,
          time_budget=0.5, time_limit=STIFF_TIME_LIMIT, max_steps=STIFF_MAX_STEPS,
          why="stiff: van der Pol's oscillator with ε = 1e-6 on [0, 2]"),
    Stage("large", ("brusselator-2d:N=32",), rtols=(1e-6,), steps=(),
          methods=("gear", "scipy-bdf", "cvode-bdf", "cvode-bdf-spgmr", "cvode-bdf-spgmr-lu"), repeats=3,
          time_budget=2.0, time_limit=30.0,
          why="large (sec. 5: \"especially for large differential equations\"): the 2-D Brusselator, n = 2048, sparse"),
)


# ---------------------------------------------------------------------------------------------
# Table 1
# ---------------------------------------------------------------------------------------------


def angle_error_pct(angle: float, exact: float = PAPER_EXACT_ANGLE) -> float:
    """|angle − exact| / exact × 100: the Error(%) of Table 1 recomputed from a printed angle."""
    return abs(angle - exact) / exact * 100.0


def _ok(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[frame["status"] == "ok"]


def _at_step(frame: pd.DataFrame, h: float) -> pd.DataFrame:
    return frame[(numeric(frame, "h") - h).abs() < 1e-12 * max(1.0, h)]


def _row_of(frame: pd.DataFrame, method: str, h: float | None = None, rtol: float | None = None) -> pd.Series | None:
    rows = frame[frame["method"] == method]
    if h is not None:
        rows = _at_step(rows, h)
    if rtol is not None:
        rows = rows[(numeric(rows, "rtol") - rtol).abs() < 1e-6 * rtol]
    return None if rows.empty else rows.iloc[0]


def _num(row: pd.Series | None, column: str) -> float:
    if row is None:
        return math.nan
    value = pd.to_numeric(pd.Series([row.get(column)]), errors="coerce").iloc[0]
    return float(value) if pd.notna(value) else math.nan


def comparable_row(rows: pd.DataFrame, target: float = COMPARABLE_PCT) -> tuple[pd.Series | None, bool]:
    """The row of one adaptive method for Table 1: the loosest rtol whose peak-angle error is at most
    ``target`` %, and True; else its most accurate ok row, and False (``None`` when none is ok)."""
    ok = _ok(rows).assign(_rtol=numeric(rows, "rtol"), _err=numeric(rows, "peak_angle_pct_err"))
    ok = ok[np.isfinite(ok["_err"])]
    if ok.empty:
        return None, False
    reached = ok[ok["_err"] <= target].sort_values("_rtol", ascending=False)
    if not reached.empty:
        return reached.iloc[0], True
    return ok.sort_values("_err").iloc[0], False


def table_1(pendulum: pd.DataFrame, unit: tuple[str, float]) -> list[str]:
    """The paper's four rows beside ours, then every other method (fixed-step at h = 0.001, adaptive at
    the tolerance that reaches comparable accuracy); times as ratios to the Gear row too."""
    name, seconds = unit
    gear_row = _row_of(pendulum, "gear-k", h=TABLE_STEP)
    gear_wall = _num(gear_row, "wall_median")
    paper_gear = PAPER_TABLE_1[-1][2]
    lines = [f"| paper's row | our method | step | paper time [s] | paper time / GEAR | our time [{name}] | "
             "our time / gear-k | paper θmax [rad] | our θmax [rad] | paper error [%] as printed | paper error "
             "[%] from its θmax | our error [%] |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for paper_name, step, paper_s, paper_angle, paper_pct in PAPER_TABLE_1:
        method = TABLE_1_METHODS[paper_name]
        row = _row_of(pendulum, method, h=step)
        wall = _num(row, "wall_median")
        status = "" if row is None or row["status"] == "ok" else f" ({row['status']})"
        lines.append(
            f"| {paper_name} | `{method}`{status} | {step:g} | {paper_s:g} | {paper_s / paper_gear:.3g} | "
            f"{_fmt(wall / seconds)} | {_fmt(wall / gear_wall)} | {paper_angle:.10f} | "
            f"{_fmt(_num(row, 'peak_angle_value'), '.13f')} | {paper_pct:.2g} | {angle_error_pct(paper_angle):.3g} | "
            f"{_fmt(_num(row, 'peak_angle_pct_err'), '.3g')} |")
    lines += ["", f"Every other method of the registry: fixed-step ones at h = {TABLE_STEP:g}; adaptive ones at the "
              f"loosest tolerance whose peak-angle error is at most {COMPARABLE_PCT:g} % (the paper's GEAR row as "
              "printed), or, when none reaches it, at their most accurate tolerance (marked \"not reached\").", "",
              f"| method | kind | setting | status | time [{name}] | time / gear-k | nfev | θmax [rad] | error [%] |",
              "|---|---|---|---|---|---|---|---|---|"]
    shown = set(TABLE_1_METHODS.values())
    for method, rows in pendulum.groupby("method", sort=True):
        if method in shown:
            continue
        if numeric(rows, "h").notna().any():
            row, kind = _row_of(rows, method, h=TABLE_STEP), "fixed step"
        else:
            row, reached = comparable_row(rows)
            kind = "adaptive" + ("" if reached else ", not reached")
        if row is None:
            continue
        wall = _num(row, "wall_median")
        lines.append(f"| `{method}` | {kind} | {escape(row['setting'])} | {escape(row['status'])} | "
                     f"{_fmt(wall / seconds)} | {_fmt(wall / gear_wall)} | {_fmt(_num(row, 'nfev'), '.0f')} | "
                     f"{_fmt(_num(row, 'peak_angle_value'), '.13f')} | "
                     f"{_fmt(_num(row, 'peak_angle_pct_err'), '.3g')} |")
    return lines


#: errors (relative) below which a fixed-step error is left out of the order fit: the Newton corrector of eq. 18
#: stops at 1e-12 relative corrections, and round-off sits not far below, so the slope flattens there
ORDER_FLOOR = 1e-10


def gear_k_table(pendulum: pd.DataFrame, unit: tuple[str, float]) -> tuple[list[str], dict[int, float]]:
    """Every k of eq. 18 at Table 1's step, with its observed global order over the stage's steps (on
    err_traj and on the peak angle); returns the lines and the observed orders (err_traj) by k."""
    name, seconds = unit
    lines = [f"| k | method | error [%] at h = {TABLE_STEP:g} | err_traj at h = {TABLE_STEP:g} | time [{name}] | "
             "observed order (err_traj) | fitted h | observed order (peak angle) | nominal order |",
             "|---|---|---|---|---|---|---|---|---|"]
    orders = {}
    for k, method in GEAR_K.items():
        rows = pendulum[pendulum["method"] == method]
        if rows.empty:
            continue
        row = _row_of(rows, method, h=TABLE_STEP)
        traj = observed_order(rows[numeric(rows, "err_traj") >= ORDER_FLOOR], "err_traj")
        peak = observed_order(rows[numeric(rows, "peak_angle_pct_err") >= 100 * ORDER_FLOOR], "peak_angle_pct_err")
        orders[k] = traj.order
        lines.append(f"| {k} | `{method}` | {_fmt(_num(row, 'peak_angle_pct_err'), '.3g')} | "
                     f"{_fmt(_num(row, 'err_traj'), '.3g')} | {_fmt(_num(row, 'wall_median') / seconds)} | "
                     f"{_fmt(traj.order, '.2f')} | {traj.h_from:g} … {traj.h_to:g} ({traj.points} points) | "
                     f"{_fmt(peak.order, '.2f')} | {k} |")
    return lines, orders


def pendulum_constants(frame: pd.DataFrame) -> dict[str, float]:
    """g, l, θ'(0), t_end of the rows' pendulum, its ω0, k = θ'(0) / (2 ω0), period 4 K(k²) / ω0 (s) and
    exact peak angle 2 arcsin k (rad), from the rows' parameters."""
    from scipy.special import ellipk

    g, length, rate, t_end = (_param(frame, n) for n in ("g", "length", "rate", "t_end"))
    w0 = math.sqrt(g / length)
    k = rate / (2.0 * w0)
    return {"g": g, "length": length, "rate": rate, "t_end": t_end, "w0": w0, "k": k,
            "period": 4.0 * float(ellipk(k * k)) / w0, "exact": 2.0 * math.asin(k)}


def _pendulum_text(pendulum: pd.DataFrame) -> list[str]:
    c = pendulum_constants(pendulum)
    return [f"The pendulum θ'' + (g/l) sin θ = 0, θ(0) = 0, θ'(0) = {c['rate']:g} rad/s, g = {c['g']:g}, "
            f"l = {c['length']:g} (sec. 4.1), over t ∈ [0, {c['t_end']:g}] s: the paper gives no span; ours holds "
            f"{c['t_end'] / c['period']:.2f} periods of 4 K(k²)/ω0 = {c['period']:.7g} s. θmax is located from the "
            "solution, at the zeros of θ' (the peak-angle quantity of `problems/pendulum.py`), and its error is "
            f"against the exact 2 arcsin(θ'(0)/(2ω0)) = {c['exact']:.14f} rad (the paper prints "
            f"{PAPER_EXACT_ANGLE!r}). `gear-k` is eq. 18 with k = 4 (BDF4)."]


def _paper_table_note() -> str:
    """What the paper's Table 1 shows when its Error(%) column is recomputed from its printed angles."""
    recomputed = [angle_error_pct(angle) for _, _, _, angle, _ in PAPER_TABLE_1]
    printed = [pct for *_, pct in PAPER_TABLE_1]
    agree = [i for i, (r, p) in enumerate(zip(recomputed, printed)) if abs(r - p) <= 0.05 * p]
    differ = [i for i in range(len(PAPER_TABLE_1)) if i not in agree]
    text = ("What the paper's table itself shows, its Error(%) column recomputed from its printed angles: "
            + "; ".join(f"{PAPER_TABLE_1[i][0]}: {recomputed[i]:.2g} % (printed {printed[i]:.2g} %)"
                        for i in range(len(PAPER_TABLE_1))) + ".")
    if differ:
        text += (" The rows that do not agree: " + ", ".join(
            f"{PAPER_TABLE_1[i][0]} ({recomputed[i] / printed[i]:.3g} times its printed error)" for i in differ)
            + ". The GEAR row's angle is the exact value cut to 10 decimals, so its printed error is below what "
              "its printed angle can show.")
    return text


def _param(frame: pd.DataFrame, name: str) -> float:
    """A numeric problem parameter of the first row of ``frame`` (NaN when absent)."""
    try:
        return float(json.loads(frame.iloc[0]["params"])[name])
    except (KeyError, ValueError, TypeError, IndexError):
        return math.nan


def _fmt(value: float, spec: str = ".3g") -> str:
    return format(value, spec) if isinstance(value, (int, float)) and math.isfinite(value) else "–"


# ---------------------------------------------------------------------------------------------
# Verdicts
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Verdict:
    """One claim of the paper (``claim``, quoted short, and ``where`` in the paper), the ``evidence``
    measured (which table or figure of the report, with the numbers) and the ``verdict`` (holds, does not
    hold, partly, cannot be tested) with ``why`` (the rule that decided it)."""

    claim: str
    where: str
    evidence: str
    verdict: str
    why: str


HOLDS, FAILS, PARTLY, UNTESTABLE = "holds", "does not hold", "partly", "cannot be tested"
#: a fixed-step or explicit method "cannot" solve a stiff problem when it never reaches two correct digits
#: (err_final ≤ SOLVED_ERROR) or only at this many times Gear's rhs calls
SOLVED_ERROR = 1e-2
HOPELESS_FACTOR = 10.0
#: the observed order of eq. 18 "is" k when within this of k
ORDER_SLACK = 0.3
#: poly7 is an adequate backlash model when its steady response lies within this fraction of the exact
#: dead zone's peak-to-peak (and a poor one beyond four times it)
POLY7_ADEQUATE = 0.05
#: Gear "handles" the large problem when it solves it within this factor of the fastest method's time
LARGE_FACTOR = 3.0
#: two errors or costs within this factor of each other are a tie (measurement and round-off noise)
TIE_FACTOR = 2.0
#: statuses of rows that never ran (the method is not installed here, or does not take the problem)
NOT_RUN = ("unavailable", "unsupported")


def _best_solve(rows: pd.DataFrame) -> pd.Series | None:
    """The cheapest (by nfev) ok row with err_final ≤ :data:`SOLVED_ERROR`, or None."""
    ok = _ok(rows).assign(_e=numeric(rows, "err_final"), _n=numeric(rows, "nfev"))
    ok = ok[ok["_e"] <= SOLVED_ERROR]
    return None if ok.empty else ok.sort_values("_n").iloc[0]


def verdict_precision(pendulum: pd.DataFrame) -> Verdict:
    rows = _ok(_at_step(pendulum, TABLE_STEP)).assign(_e=lambda f: numeric(f, "peak_angle_pct_err"))
    rivals = set(GEAR_K.values()) - {"gear-k"}  # eq. 18 with another k is Gear's method too, not a rival
    rows = rows[np.isfinite(rows["_e"]) & ~rows["method"].isin(rivals)].sort_values("_e")
    paper_rows = rows[rows["method"].isin(TABLE_1_METHODS.values())]
    gear = _row_of(rows, "gear-k")
    if gear is None or len(paper_rows) < 2:
        return Verdict(*_PRECISION, "gear-k or the paper's other rows have no ok row at h = 0.001", UNTESTABLE,
                       "no measurement")
    better_all = [(m, e) for m, e in zip(rows["method"], rows["_e"]) if e * TIE_FACTOR < gear["_e"]]
    better_paper = [(m, e) for m, e in better_all if m in TABLE_1_METHODS.values()]
    better = ", ".join(f"`{m}` {e:.2g} %" for m, e in better_all)
    evidence = (f"Table 1 reproduced, h = {TABLE_STEP:g}: gear-k's peak-angle error is {gear['_e']:.2g} %; "
                f"more precise by more than {TIE_FACTOR:g}×: "
                + (better if better else f"none of the {len(rows) - 1} other fixed-step methods"))
    verdict = HOLDS if not better_all else PARTLY if not better_paper else FAILS
    why = (f"holds if no other fixed-step method at the paper's step is more precise than gear-k by more than "
           f"{TIE_FACTOR:g}× (closer is a tie), partly if only methods outside the paper's Table 1 are; the other k "
           "of eq. 18 are Gear's method too and not counted; the paper does not define its other rows: ours are the "
           "classic methods the names stand for (see \"The methods\")"
           + (f"; the more precise paper rows and their nominal orders (gear-k: {_order_of('gear-k')}): "
              + ", ".join(f"`{m}` {_order_of(m)}" for m, _ in better_paper) if better_paper else ""))
    return Verdict(*_PRECISION, evidence, verdict, why)


_PRECISION = ("Gear is more precise than the other methods at the same step", "Table 1, sec. 4.1; abstract; sec. 5")
_EFFICIENCY = ("Gear is more efficient (less time)", "Table 1, sec. 4.1; abstract; sec. 5")


def verdict_efficiency(pendulum: pd.DataFrame, costs: pd.DataFrame) -> Verdict:
    at_step = _ok(_at_step(pendulum, TABLE_STEP))
    paper_rows = at_step[at_step["method"].isin(TABLE_1_METHODS.values())].assign(
        _t=lambda f: numeric(f, "wall_median")).sort_values("_t")
    gear = _row_of(paper_rows, "gear-k")
    if gear is None:
        return Verdict(*_EFFICIENCY, "gear-k has no ok row at h = 0.001", UNTESTABLE, "no measurement")
    fastest_paper = paper_rows.iloc[0]["method"] == "gear-k" and len(paper_rows) > 1
    ratios = ", ".join(f"`{m}` {t / gear['_t']:.2g}×" for m, t in zip(paper_rows["method"], paper_rows["_t"])
                       if m != "gear-k")
    firsts = costs[costs["rank"] == 1]
    gear_first = [f"{t:g} %" for t, m in zip(firsts["target"], firsts["method"]) if m in GEAR_METHODS]
    winners = ", ".join(f"{t:g} %: `{m}`" for t, m in zip(firsts["target"], firsts["method"]))
    evidence = (f"time at h = {TABLE_STEP:g} relative to gear-k: {ratios}; least time to reach a peak-angle error "
                f"(cost-to-accuracy table, every method): {winners or 'no method reached a target'}")
    every_target = bool(len(firsts)) and len(gear_first) == len(firsts)
    verdict = HOLDS if fastest_paper and every_target else PARTLY if fastest_paper or every_target else FAILS
    why = ("holds if gear-k is the fastest of the paper's rows at its step and a Gear method (gear-k or gear) "
           "reaches every error target at the least time; partly if only one of the two; the question the table "
           "is meant to answer is the second: the cost of a given precision, not of a given step")
    return Verdict(*_EFFICIENCY, evidence, verdict, why)


def verdict_stiff(stiff: dict[str, pd.DataFrame]) -> Verdict:
    claim = ("Gear solves stiff equations the other methods cannot",
             "sec. 1 (\"All these methods are not validated for stiff differential equations\"); abstract; sec. 5")
    if not stiff:
        return Verdict(*claim, "no stiff problem was run", UNTESTABLE, "no measurement")
    parts, solved_all, beaten, tried = [], True, [], 0
    for problem, frame in stiff.items():
        gear = _best_solve(frame[frame["method"].isin(GEAR_METHODS)])
        if gear is None:
            solved_all = False
            parts.append(f"{problem}: no Gear method solved it")
            continue
        gear_nfev = _num(gear, "nfev")
        others = []
        for method in PAPER_OTHERS:
            rows = frame[(frame["method"] == method) & ~frame["status"].isin(NOT_RUN)]
            if rows.empty:
                continue
            tried += 1
            best = _best_solve(rows)
            if best is None:
                statuses = ", ".join(sorted(set(rows["status"])))
                others.append(f"`{method}` never ({statuses})")
            else:
                factor = _num(best, "nfev") / gear_nfev
                others.append(f"`{method}` at {factor:.2g}× the rhs calls")
                if factor < HOPELESS_FACTOR:
                    beaten.append(f"`{method}` on {problem}")
        parts.append(f"{problem}: `{gear['method']}` solves it ({escape(gear['setting'])}, err_final "
                     f"{_num(gear, 'err_final'):.2g}, {gear_nfev:.0f} rhs calls); the paper's others: "
                     + "; ".join(others))
    implicit = sorted({m for f in stiff.values() for m in f["method"].unique()
                       if m not in GEAR_METHODS and m not in PAPER_OTHERS and _is_implicit(m)
                       and _best_solve(f[f["method"] == m]) is not None})
    evidence = "stiff problems section: " + " — ".join(parts)
    if implicit:
        evidence += f". Other implicit codes solve them too: {', '.join(f'`{m}`' for m in implicit)}"
    if not solved_all:
        verdict = FAILS
    elif not tried:
        return Verdict(*claim, evidence + "; none of the paper's other methods ran here", UNTESTABLE,
                       "nothing to compare with")
    elif beaten:
        verdict = PARTLY
        evidence += f". Solved at less than {HOPELESS_FACTOR:g}× Gear's cost: {', '.join(beaten)}"
    else:
        verdict = HOLDS
    why = (f"a method solves a problem when some row reaches err_final ≤ {SOLVED_ERROR:g}; the claim holds if a "
           f"Gear method solves both problems and each of the paper's other methods ({', '.join(PAPER_OTHERS)}) "
           f"never does, or only at ≥ {HOPELESS_FACTOR:g}× the rhs calls (rows that never ran, unavailable or "
           "unsupported, are not counted)"
           + ("; the other implicit codes that solve them pass the same test: it is a property of implicit methods, "
              "not of Gear's" if implicit else ""))
    return Verdict(*claim, evidence, verdict, why)


def verdict_order(orders: dict[int, float]) -> Verdict:
    claim = ("the k-step formula's truncation error is O(h^{k+1})", "sec. 3, eq. 19")
    if not orders:
        return Verdict(*claim, "no gear-k rows", UNTESTABLE, "no measurement")
    text = ", ".join(f"k={k}: {o:.2f}" for k, o in orders.items())
    off = [k for k in GEAR_K if not (math.isfinite(orders.get(k, math.nan)) and abs(orders[k] - k) <= ORDER_SLACK)]
    verdict = HOLDS if not off else PARTLY if len(off) < len(orders) else FAILS
    evidence = f"every k section: observed global order on the pendulum (err_traj) {text}"
    if off:
        evidence += f"; off by more than {ORDER_SLACK:g} or not measured: k = {', '.join(map(str, off))}"
    why = ("a local error O(h^{k+1}) gives a global error O(h^k): the claim holds when the observed global order "
           f"is within {ORDER_SLACK:g} of k for every k = 1…6 (fit above the Newton floor, see \"Every k of eq. 18\")")
    return Verdict(*claim, evidence, verdict, why)


def verdict_poly7(distance: float | None, evidence: str) -> Verdict:
    claim = ("the degree-7 polynomial is an adequate model of the backlash", "sec. 2, eq. 9; abstract")
    if distance is None or not math.isfinite(distance):
        return Verdict(*claim, evidence or "Figure 3 was not computed", UNTESTABLE, "no measurement")
    verdict = HOLDS if distance <= POLY7_ADEQUATE else PARTLY if distance <= 4 * POLY7_ADEQUATE else FAILS
    why = (f"holds when the poly7 steady response lies within {POLY7_ADEQUATE:.0%} of the exact dead zone's "
           f"peak-to-peak DTE, partly up to {4 * POLY7_ADEQUATE:.0%}; the paper gives no coefficients: the fit is ours "
           "(least squares on x = −3 … 3), so the verdict is on the polynomial the paper describes, not on its numbers")
    return Verdict(*claim, evidence, verdict, why)


def verdict_large(large: pd.DataFrame, memory: dict[str, dict]) -> Verdict:
    claim = ("Gear suits large systems", "abstract (\"especially for large differential equations\"); sec. 5")
    if large.empty:
        return Verdict(*claim, "no large problem was run", UNTESTABLE, "no measurement")
    ok = _ok(large).assign(_t=lambda f: numeric(f, "wall_median"))
    gear = _row_of(ok, "gear")
    if gear is None:
        status = _row_of(large, "gear")
        return Verdict(*claim, f"gear did not solve it ({status['status'] if status is not None else 'no row'})",
                       FAILS, "Gear must solve the large problem")
    if len(ok) < 2 or not math.isfinite(gear["_t"]):
        return Verdict(*claim, "gear solved it but no other method did, or it was not timed", UNTESTABLE,
                       "nothing to compare with")
    fastest = ok.sort_values("_t").iloc[0]
    factor = gear["_t"] / fastest["_t"]
    mem = memory.get("gear", {})
    evidence = (f"large problem section: gear solves n = {_n_of(large)} in {gear['_t']:.3g} s (err_final "
                f"{_num(gear, 'err_final'):.2g}), {factor:.2g}× the fastest (`{fastest['method']}`, "
                f"{fastest['_t']:.3g} s)"
                + (f"; its solve adds {mem['added_mb']:.0f} MB to the process" if "added_mb" in mem else ""))
    verdict = HOLDS if factor <= LARGE_FACTOR else PARTLY
    why = (f"holds when gear solves it within {LARGE_FACTOR:g}× the fastest method's time (gear is given the "
           "problem's sparse Jacobian and factors it with sparse LU, which the paper does not mention)")
    return Verdict(*claim, evidence, verdict, why)


def _order_of(method: str) -> str:
    """The nominal order the registered ``method`` states, as text ("?" when not known here)."""
    from .registry import get_method

    try:
        order = get_method(method).capabilities.order
    except Exception:  # noqa: BLE001 - not loadable here
        return "?"
    return str(order) if order else "?"


def _is_implicit(method: str) -> bool:
    """Whether the registered ``method`` states the implicit trait (False when it is not loadable here)."""
    from .registry import get_method

    try:
        return bool(get_method(method).capabilities.implicit)
    except Exception:  # noqa: BLE001 - unregistered or unavailable: not counted as implicit
        return False


def _n_of(frame: pd.DataFrame) -> str:
    try:
        return str(int(json.loads(frame.iloc[0]["params"])["N"]) ** 2 * 2)
    except (KeyError, ValueError, TypeError):
        return "?"


def verdict_adaptivity(summaries: Sequence) -> Verdict:
    claim = ("Gear changes step size and order automatically", "sec. 1; sec. 5 (\"auto-adaptive algorithm\")")
    if not summaries:
        return Verdict(*claim, "no trace was computed", UNTESTABLE, "no measurement")
    parts, good = [], True
    for s in summaries:
        h = np.asarray(s.h[:-1] if len(s.h) > 1 else s.h, dtype=float)  # the last step is cut to end at t_end
        h_min, h_max = (float(h.min()), float(h.max())) if h.size else (math.nan, math.nan)
        ratio = h_max / h_min if h_min > 0 else math.nan
        parts.append(f"{s.problem} ({s.status}): h from {h_min:.2g} to {h_max:.2g} ({ratio:.2g}×), orders "
                     f"{', '.join(map(str, s.orders))}, {s.order_changes} order changes in {s.nsteps} steps")
        good &= s.status == "ok" and ratio >= 10 and len(s.orders) >= 2
    verdict = HOLDS if good else PARTLY
    why = ("holds when each traced solution of the variable-step, variable-order code (`gear`) ends ok and its h "
           "varies by at least 10× (the last step, cut to end at t_end, left out) with more than one order used; "
           "the paper's eq. 18 (`gear-k`) keeps its k and h fixed by construction")
    return Verdict(*claim, "step and order figure: " + "; ".join(parts), verdict, why)


def verdict_work_per_step(stiff: dict[str, pd.DataFrame]) -> Verdict:
    claim = ("Gear takes fewer calculations per step for the implicit equations than most other methods",
             "sec. 5")
    per_step: dict[str, list[float]] = {}
    for frame in stiff.values():
        ok = _ok(frame)
        implicit = ok[ok["method"].isin(IMPLICIT_COMPARED)]
        for method, rows in implicit.groupby("method"):
            ratio = numeric(rows, "nfev") / numeric(rows, "nsteps")
            per_step.setdefault(method, []).extend(float(r) for r in ratio if math.isfinite(r))
    medians = {m: float(np.median(v)) for m, v in per_step.items() if v}
    if "gear" not in medians or len(medians) < 3:
        return Verdict(*claim, "too few implicit methods solved the stiff problems", UNTESTABLE, "no measurement")
    ranked = sorted(medians, key=medians.get)
    position = ranked.index("gear") + 1
    text = ", ".join(f"`{m}` {medians[m]:.3g}" for m in ranked)
    verdict = HOLDS if position <= len(ranked) / 2 else FAILS
    why = ("rhs calls per accepted step (Newton iterations and finite-difference Jacobians included), median over "
           "the stiff problems' ok rows; holds when gear is in the cheaper half of the implicit methods")
    return Verdict(*claim, f"stiff problems section: median rhs calls per step {text}", verdict, why)


#: the implicit methods compared on work per step
IMPLICIT_COMPARED = ("gear", "gear-k", "scipy-bdf", "scipy-radau", "scipy-lsoda", "cvode-bdf")


def verdict_experiment() -> Verdict:
    return Verdict("the computed response agrees with experimental measurements", "sec. 4.2 (ref. [5])",
                   "none: the paper shows no measured curve and gives too few of the gear's parameters to compare "
                   "with Blankenship & Kahraman (1996), whose data we do not have", UNTESTABLE,
                   "no experimental data; Figure 3 rests on our assumptions for what the paper omits")


def verdict_universal(frames: dict[str, pd.DataFrame]) -> Verdict:
    solved, total = [], 0
    for frame in frames.values():
        for spec, rows in frame.groupby(["problem", "params"]):
            total += 1
            gear = rows[rows["method"] == "gear"]
            if not gear.empty and (gear["status"] == "ok").all():
                solved.append(spec[0])
    return Verdict("Gear is valid for all kinds of differential equations", "abstract; sec. 5",
                   f"`gear` solved {len(solved)} of the {total} problem settings of this study at every tolerance",
                   UNTESTABLE, "a universal claim; the study's problems are a sample, which it passes or not as shown")


def verdict_table(verdicts: Sequence[Verdict]) -> list[str]:
    lines = ["| claim | where | evidence (this report) | verdict | rule |", "|---|---|---|---|---|"]
    for v in verdicts:
        cells = [escape(text.replace("`", ""), None) for text in (v.claim, v.where, v.evidence, v.why)]
        lines.append(f"| {cells[0]} | {cells[1]} | {cells[2]} | **{v.verdict}** | {cells[3]} |")
    return lines


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def _figure(staged: _Staged, frame: pd.DataFrame, problem: str, name: str, *, error: str, title: str,
            costs: tuple[str, ...] = ("wall_median", "nfev")) -> list[str]:
    fig = work_precision_plot(frame, problem, error=error, costs=costs, title=title)
    if fig is None:
        return [f"(no {error} measured: no diagram)", ""]
    with closing(fig):
        staged.write(name, lambda target: save_png(fig, target))
    return [f"![{escape(title)}]({name})", ""]


def _methods_section(frames: dict[str, pd.DataFrame]) -> list[str]:
    from .registry import get_method

    names = sorted({m for f in frames.values() for m in f["method"].unique()})
    lines = ["| method | what it is | source |", "|---|---|---|"]
    for name in names:
        try:
            method = get_method(name)
            lines.append(f"| `{name}` | {escape(method.description, None)} | {escape(method.citation, None)} |")
        except Exception:  # noqa: BLE001 - unavailable here: the rows still say what ran
            lines.append(f"| `{name}` | (not loadable here) | |")
    return lines


def _problem_part(staged: _Staged, frame: pd.DataFrame, slug: str, title: str, unit, *, error: str = "err_traj",
                  targets: Sequence[float] | None = None) -> list[str]:
    """One problem setting: its work-precision diagram, cost-to-accuracy table, and rows that are not ok."""
    row = frame.iloc[0]
    parts = [f"- **Problem**: {plain(row.get('problem_description') or row['problem'])}",
             f"- **Reference**: {plain(row.get('ref_source') or 'none')}", ""]
    parts += _figure(staged, frame, row["problem"], f"wp-{slug}.png", error=error, title=title)
    parts += _cost_part(frame, error, ReportOptions(error, ("wall_median", "nfev"), tuple(targets) if targets else None,
                                                    unit), "###")
    bad = frame[frame["status"] != "ok"]
    if not bad.empty:
        parts += ["Rows that did not solve (shown, not dropped; the diagram marks them with x at its top edge):", "",
                  "| method | setting | status | message |", "|---|---|---|---|"]
        for _, b in bad.sort_values(["method", "setting"]).iterrows():
            parts.append(f"| `{b['method']}` | {escape(b['setting'])} | {escape(b['status'])} | "
                         f"{escape(b.get('message'))} |")
        parts.append("")
    return parts


def write(study: Study, frames: dict[str, pd.DataFrame], out_dir: Path, db: str | Path | None = None) -> Path:
    """Write the study's report to ``out_dir/report.md`` with its figures (see the module docstring)."""
    from .provenance import _version
    from .store import DEFAULT_DB, Store

    out_dir.mkdir(parents=True, exist_ok=True)
    everything = pd.concat(frames.values(), ignore_index=True)
    unit = time_unit(everything)
    uname, seconds = unit
    pendulum = frames["pendulum"]
    stiff = {name: frames[name] for name in ("rober", "vdpol") if name in frames}
    with _Staged(out_dir) as staged:
        parts = [f"# {study.title}", "",
                 f"Made by: `gear-harness reproduce {study.name}` (`make reproduce`), from the rows of the results "
                 "database; nothing in it is written by hand. Times are medians on this machine (see "
                 "\"Provenance\"); the paper's are from its own 2006 machine, so only ratios compare.", "",
                 "**The question.** Wang & Wen (2006) solve a nonlinear pendulum (its Table 1) and a spur gear pair "
                 "with backlash (its eq. 9 and Figure 3) with Gear's method, and claim that it is more precise and "
                 "more efficient than the other methods, solves stiff equations they cannot, adapts its step and "
                 "order, and suits large systems. Each claim is tested below on the paper's own examples and on "
                 "stiff and large ones; the verdicts are at the end and are computed from the rows.", ""]
        parts += ["## What was run", "", *stage_summary(frames, study.stages), "",
                  *[f"- **{s.name}**: {plain(s.why)}" for s in study.stages], "",
                  f"Machine: {plain(platform.processor() or platform.machine())}, Python {platform.python_version()}; "
                  "the versions of every library, the commit and the CPU are in \"Provenance\".", ""]
        # each section names its own error column: the glossary's line on the default one is left out
        parts += [line for line in _glossary(ReportOptions(None, ("wall_median", "nfev"), None, unit))
                  if not line.startswith("Error column")]
        parts += ["## The methods", "",
                  "The paper names its Table 1 methods but defines none of them. Each is implemented as the classic "
                  "method its name stands for; the descriptions below are the methods' own (their docstrings say "
                  "more):", "", *_methods_section(frames), ""]

        # --- Table 1
        parts += ["## Table 1, reproduced", "",
                  *_pendulum_text(pendulum), "", *table_1(pendulum, unit), "", _paper_table_note(), ""]
        k_lines, orders = gear_k_table(pendulum, unit)
        parts += ["### Every k of eq. 18", "", *k_lines, "",
                  f"The order fits leave out errors below {ORDER_FLOOR:g} (relative; {100 * ORDER_FLOOR:g} % for the "
                  "peak angle): eq. 18's Newton corrector stops at corrections of 1e-12 relative and round-off is "
                  "near, so the error curve flattens there. A local error O(h^{k+1}) gives a global error O(h^k): the "
                  "observed global order should be k.", ""]
        parts += _setup_part(everything, unit)

        # --- work-precision on the pendulum
        peak_costs = _cost_table(pendulum, "peak_angle_pct_err", PEAK_TARGETS)
        parts += ["## Which method reaches a given precision at the least cost?", "",
                  "Table 1 compares methods at one step; the question it is meant to answer is the cost of a given "
                  "precision. Every method on the pendulum: fixed-step ones over h, adaptive ones over rtol; cost "
                  "as wall time and as right-hand side calls.", "",
                  "### On the paper's metric: the peak-angle error", ""]
        parts += _figure(staged, pendulum, "pendulum", "wp-pendulum-peak.png", error="peak_angle_pct_err",
                         title="pendulum: peak-angle error [%] against cost")
        parts += _cost_part(pendulum, "peak_angle_pct_err",
                            ReportOptions("peak_angle_pct_err", ("wall_median", "nfev"), PEAK_TARGETS, unit), "###")
        parts += ["### On the whole trajectory: err_traj", ""]
        parts += _figure(staged, pendulum, "pendulum", "wp-pendulum-traj.png", error="err_traj",
                         title="pendulum: err_traj against cost")
        parts += _cost_part(pendulum, "err_traj", ReportOptions("err_traj", ("wall_median", "nfev"), None, unit), "###")

        # --- gear pair
        gp = frames.get("gear-pair", pd.DataFrame())
        if not gp.empty:
            parts += ["## The gear pair (eq. 9), both backlash models", "",
                      "The poly7 coefficients are our least-squares fit of the dead zone on x = −3 … 3 (the paper "
                      "gives none). The exact dead zone has kinks at x = ±1: its reference is restarted there; the "
                      "methods step across them.", ""]
        for params, rows in (gp.groupby("params", sort=False) if not gp.empty else ()):
            model = json.loads(params).get("backlash", "?")
            parts += [f"### backlash = {model}", ""]
            parts += _problem_part(staged, rows, f"gear-pair-{model}", f"gear-pair, backlash={model}: err_traj "
                                   "against cost", unit)

        # --- stiff
        if stiff:
            parts += ["## Stiff problems", "",
                      "Stiff problems of the IVP Test Set against their published reference solutions. The explicit "
                      "and fixed-step methods run too, with a limit on steps and time per solve; their failures are "
                      "rows with a status.", ""]
        for name, rows in stiff.items():
            stage = study.stage(name)
            parts += [f"### {name}", "", f"{plain(stage.why)}; {stage.settings_text()}.", ""]
            parts += _problem_part(staged, rows, name, f"{name}: err_final against cost", unit, error="err_final")

        # --- Figure 3, traces, large
        figure3 = _figure3_part(staged)
        parts += figure3.lines
        trace = _trace_part(staged)
        parts += trace.lines
        large = frames.get("large", pd.DataFrame())
        large_stage = next((s for s in study.stages if s.name == "large"), None)
        memory = _memory(large, large_stage.problems[0]) if large_stage and not large.empty else {}
        if large_stage is not None:
            parts += _large_part(large, memory, large_stage.problems[0])

        # --- verdicts
        verdicts = [
            verdict_precision(pendulum),
            verdict_efficiency(pendulum, peak_costs),
            verdict_stiff(stiff),
            verdict_order(orders),
            verdict_poly7(figure3.poly7_distance, figure3.poly7_evidence),
            verdict_large(large, memory),
            verdict_adaptivity(trace.summaries),
            verdict_work_per_step(stiff),
            verdict_experiment(),
            verdict_universal(frames),
        ]
        parts += ["## Verdict on each claim", "", *verdict_table(verdicts), ""]
        parts += ["## All rows", "", "Every stored row this report uses, by stage (times in "
                  f"{uname}).", ""]
        for stage in study.stages:
            frame = frames.get(stage.name)
            if frame is None or frame.empty:
                continue
            for (problem, params), rows in frame.groupby(["problem", "params"], sort=True):
                parts += [f"### {stage.name}: {plain(problem)} {plain(params)}", "",
                          summary_table(rows.sort_values(["method", "rtol", "h"], na_position="last"), unit), ""]
        with Store(db or DEFAULT_DB, readonly=True) as store:
            parts.append(_provenance_footer(everything, store))
        text = clean_text("\n".join(parts) + "\n")
        staged.write("report.md", lambda target: target.write_text(text, encoding="utf-8"))
        record = {"study": study.name, "harness_version": _version("gear-harness"),
                  "files": [*staged.names, "report.json"],
                  "verdicts": [v.__dict__ for v in verdicts]}
        staged.write("report.json", lambda target: target.write_text(json.dumps(record, indent=2) + "\n"))
        staged.commit()
    return out_dir / "report.md"


def _setup_part(frame: pd.DataFrame, unit: tuple[str, float]) -> list[str]:
    """The methods that compile before they integrate (heyoka): set-up time beside integration time."""
    if "setup_s" not in frame or not numeric(frame, "setup_s").notna().any():
        return []
    name, seconds = unit
    rows = frame[numeric(frame, "setup_s").notna()].sort_values(["method", "problem", "params", "rtol"])
    lines = ["### Compile time, reported apart", "",
             "A method that compiles the problem before integrating it (heyoka: its Taylor integrator, JIT-compiled "
             "by LLVM) pays that once per problem and tolerance, in the accuracy run; its warm-up and timed runs "
             "reuse what it built, so its wall_median is integration alone. Its rows store no nfev: it never "
             "calls the right-hand side while it steps. heyoka also keeps compiled code on disk (~/.cache/heyoka): "
             "a compile time of a few ms is a load from there, the first compile of a form takes tens to hundreds "
             "of ms.", "",
             f"| method | problem | setting | status | compile [{name}] | integration, wall_median [{name}] | nsteps |",
             "|---|---|---|---|---|---|---|"]
    for _, row in rows.iterrows():
        lines.append(f"| `{row['method']}` | {escape(row['problem'])} | {escape(row['setting'])} | "
                     f"{escape(row['status'])} | {_fmt(_num(row, 'setup_s') / seconds)} | "
                     f"{_fmt(_num(row, 'wall_median') / seconds)} | {_fmt(_num(row, 'nsteps'), '.0f')} |")
    return lines + [""]


def _cost_table(frame: pd.DataFrame, error: str, targets: Sequence[float]) -> pd.DataFrame:
    from .tables import cost_to_accuracy

    return cost_to_accuracy(frame, error, ["wall_median", "nfev"], targets)


@dataclass(frozen=True)
class _Part:
    lines: list
    poly7_distance: float | None = None
    poly7_evidence: str = ""
    summaries: tuple = ()


#: mesh periods of settling before Figure 3's four: more than the problem's default 40, since the exact dead
#: zone's transient decays only by about 0.81 a mesh period (the figure states the periodicity reached)
FIGURE3_SETTLE = 100
#: Figure 3 shows a steady state when its response repeats from period to period to this fraction of its
#: peak-to-peak (gear's solution and the reference's both)
FIGURE3_PERIODIC = 1e-6
#: Figure 3's method and tolerance (gear's error is then about 1e-7 of the peak-to-peak, far below a line)
FIGURE3_RTOL = 1e-8
#: the traces of step size and order: the gear pair and a stiff problem, at this tolerance
TRACE_PROBLEMS = ("gear-pair", "rober")
TRACE_RTOL = 1e-6


def assumptions_table() -> list[str]:
    """What the paper gives of its example gear and what we assumed for the rest, with sources (the values
    are read from :mod:`gear_harness.problems.gear_pair`, not copied)."""
    from gear_harness.problems import gear_pair as gp

    g, d = gp.PAPER_GEAR, gp.PAPER
    rows = [
        ("teeth", f"{g.teeth_pinion} (both gears: the paper names one count)", "paper, sec. 4.2 (one count)"),
        ("module", f"{g.module * 1e3:g} mm", "paper"),
        ("face width", f"{g.face_width * 1e3:g} mm", "paper"),
        ("speed", f"{g.speed:g} rpm (mesh period {d.mesh_period * 1e3:.4g} ms)", "paper"),
        ("pressure angle", f"{g.pressure_angle:g}°, standard full-depth teeth", "assumed (the usual standard)"),
        ("contact ratio ε", f"{d.contact_ratio:.4g}", "from the assumed geometry"),
        ("inertias", "solid steel discs of the pitch diameter and face width, ρ = "
                     f"{g.density:g} kg/m³; m_e = {d.equivalent_mass:.4g} kg", "assumed"),
        ("mean mesh stiffness k_m", f"{d.mesh_stiffness:.4g} N/m = c' (0.75 ε + 0.25) × face width, c' = 14 N/(mm µm)",
         "ISO 6336-1 rule of thumb"),
        ("stiffness wave", f"rectangular, double/single ratio r = {g.stiffness_ratio:g}, 5 harmonics",
         "assumed (r: ISO 6336-1's mean); the paper: 5 harmonics"),
        ("half backlash b", f"{g.half_backlash * 1e6:.4g} µm", "half of ISO/TR 10064-2's minimum backlash"),
        ("damping ratio ζ", f"{g.damping_ratio:g}", "Kahraman & Singh (1990) and the work that follows"),
        ("mean load F_m", f"{d.Fm:g} (torque {g.torque:.4g} N m)", "the same literature"),
        ("transmission error ẽ", f"{g.te_amplitude * 1e6:g} µm (F_ah = {d.Fah:.4g})",
         "assumed: ground gears, ISO 1328 grade 5–6"),
        ("external load F_aT, phases", "0", "assumed"),
        ("poly7 coefficients", "our least-squares fit of the dead zone on x = −3 … 3 (the paper gives none)",
         "ours"),
        ("natural frequency ω_n", f"{d.omega_n:.5g} rad/s; Ω = {d.Omega:.4g}", "from the above"),
    ]
    return ["| quantity | value | source |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]


def _figure3_part(staged: _Staged) -> _Part:
    """Figure 3: the steady response of the paper's example gear, both backlash models, with the numbers
    that show it is steady and how close gear is to the reference."""
    from .steady_state import poly7_vs_exact, steady_response, steady_state_figure

    responses = {model: steady_response(model, rtol=FIGURE3_RTOL, settle_periods=FIGURE3_SETTLE)
                 for model in ("poly7", "exact")}
    staged.write("figure3.png", lambda target: steady_state_figure(list(responses.values()), target))
    compare = poly7_vs_exact(responses["poly7"], responses["exact"])
    first = responses["poly7"]
    from gear_harness.problems.gear_pair import PAPER

    expected_force = PAPER.mesh_stiffness * PAPER.half_backlash * float(first.params["Fm"])
    lines = ["## Figure 3, reproduced", "",
             f"The steady response of eq. 9 over {first.periods} mesh periods ({first.mesh_period_ms:.3g} ms each) of "
             f"the paper's example gear, after {first.settle_periods} mesh periods of settling from rest, computed "
             f"with `{first.method}` at rtol {first.rtol:g} (solid) over the reference (dashed: "
             f"{plain(first.reference_solver)}, restarted at the kinks x = ±1 for the exact dead zone). Computed by "
             "this report (`harness/steady_state.py`); the paper's own figure is not in our copy of its text, so "
             "only what its text says is reproduced.", "", "![Figure 3: DTE and mesh force](figure3.png)", "",
             f"| backlash | status | DTE peak-to-peak [µm] | mean DTE [µm] | x min … max | mesh force min … max [N] | "
             f"mean force [N] (k_m b F_m = {expected_force:.5g}) | repeats per period: gear / reference (≤ "
             f"{FIGURE3_PERIODIC:g}?) | |gear − reference| [µm] | nfev | nsteps |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for model, r in responses.items():
        low, high = r.force_range_n
        steady = "yes" if max(r.periodicity, r.periodicity_ref) <= FIGURE3_PERIODIC else "**no**"
        lines.append(f"| {model} | {escape(r.status)} | {r.ptp_um:.4g} | {r.mean_um:.4g} | {np.nanmin(r.x):.3g} … "
                     f"{np.nanmax(r.x):.3g} | {low:.4g} … {high:.4g} | {r.force_mean_n:.5g} "
                     f"({r.force_mean_n / expected_force - 1:+.1e}) | {r.periodicity:.2g} / {r.periodicity_ref:.2g} "
                     f"({steady}) | {r.max_error_um:.2g} ({r.max_error_rel:.2g} of the peak-to-peak) | {r.nfev} | "
                     f"{r.nsteps} |")
    lines += ["", "\"Repeats per period\": the largest |x(τ + T) − x(τ)| over the four periods, relative to the "
              f"peak-to-peak: the transient has died out to that level (the report asks for {FIGURE3_PERIODIC:g}). "
              "The mean mesh force of a periodic response is k_m b F_m = torque / R_p whatever the backlash model; "
              "its relative difference is in brackets.", "", _poly7_paragraph(compare, responses), "",
              "### What the paper omits, and what we assumed", "", *assumptions_table(), ""]
    evidence = (f"Figure 3: max |DTE_poly7 − DTE_exact| = {compare.max_difference_um:.3g} µm = "
                f"{compare.max_difference_rel:.3g} × the exact response's peak-to-peak ({compare.ptp_exact_um:.3g} µm)")
    return _Part(lines, compare.max_difference_rel, evidence)


def _poly7_paragraph(compare, responses) -> str:
    """What separates the poly7 response from the exact dead zone's, each statement decided by the data."""
    from .registry import get_problem

    a1 = get_problem("gear-pair").poly7.a1
    exact_low, exact_high = compare.x_range_exact
    poly_low, poly_high = compare.x_range_poly7
    force_low = responses["poly7"].force_range_n[0]
    text = (f"**poly7 against the exact dead zone.** The largest difference between the two responses is "
            f"{compare.max_difference_um:.3g} µm, {compare.max_difference_rel:.3g} times the exact response's "
            f"peak-to-peak. With the exact dead zone x stays in {exact_low:.3g} … {exact_high:.3g}: ")
    text += ("the teeth never separate (x > 1 throughout), so the backlash is never crossed. " if exact_low > 1
             else "the teeth separate (x ≤ 1 at times). ")
    text += f"With poly7 x stays in {poly_low:.3g} … {poly_high:.3g}"
    if poly_low < 1 <= exact_low:
        text += ", inside the backlash at times, where the dead zone would give no force"
    text += (f"; the fit's slope at x = 0 is a1 = {a1:.3g}" + (" (negative: the polynomial pushes x away from the "
             "centre of the backlash)" if a1 < 0 else ""))
    if force_low < 0:
        text += f"; its mesh force goes down to {force_low:.3g} N, a pull the teeth cannot exert"
    return text + "."


def _trace_part(staged: _Staged) -> _Part:
    """The step size h and order q of ``gear`` along a gear-pair and a stiff solution."""
    from .traces import step_trace, step_trace_figure

    traces = [step_trace(problem, rtol=TRACE_RTOL) for problem in TRACE_PROBLEMS]
    staged.write("step-order.png", lambda target: step_trace_figure(traces, target))
    lines = ["## Step size and order along a solution", "",
             f"`gear` (variable step, variable order BDF) at rtol {TRACE_RTOL:g}: the step h and the order q of every "
             "accepted step (computed by this report, `harness/traces.py`).", "",
             "![step size and order of gear](step-order.png)", "",
             "| problem | steps | rejected | h min | h max | orders used (share of steps) | order changes |",
             "|---|---|---|---|---|---|---|"]
    for t in traces:
        shares = ", ".join(f"{q}: {f:.1%}" for q, f in t.order_fractions.items())
        lines.append(f"| {t.problem} | {t.nsteps} | {t.nreject} | {t.h_min:.2g} | {t.h_max:.2g} | {shares} | "
                     f"{t.order_changes} |")
    return _Part(lines + [""], summaries=tuple(traces))


def _memory(large: pd.DataFrame, spec: str) -> dict[str, dict]:
    """The peak memory of each method's ok solve of the large problem, one fresh interpreter each."""
    from .memory import peak_memory

    readings = {}
    for _, row in _ok(large).iterrows():
        readings[row["method"]] = peak_memory(spec, row["method"], rtol=_num(row, "rtol"))
    return readings


def _large_part(large: pd.DataFrame, memory: dict[str, dict], spec: str) -> list[str]:
    """The large sparse problem: time, work and memory of each method."""
    if large.empty:
        return []
    first = large.iloc[0]
    lines = ["## A large sparse problem", "",
             f"`{spec}`: {plain(first.get('problem_description') or '')} Reference: "
             f"{plain(first.get('ref_source') or 'none')}.", "",
             "Memory: the resident-memory high-water mark of a fresh interpreter that builds the problem (baseline) "
             "and then solves it once without an output grid (peak), measured by this report (`harness/memory.py`); "
             "the other columns are the stored rows'.", "",
             "| method | setting | status | wall [s] | nfev | njev | nlu | nsteps | err_final | err_traj | baseline "
             "[MB] | peak [MB] | added by the solve [MB] | memory run |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, row in large.sort_values("method").iterrows():
        m = memory.get(row["method"], {})
        lines.append(
            f"| `{row['method']}` | {escape(row['setting'])} | {escape(row['status'])} | "
            f"{_fmt(_num(row, 'wall_median'))} | {_fmt(_num(row, 'nfev'), '.0f')} | {_fmt(_num(row, 'njev'), '.0f')} | "
            f"{_fmt(_num(row, 'nlu'), '.0f')} | {_fmt(_num(row, 'nsteps'), '.0f')} | "
            f"{_fmt(_num(row, 'err_final'), '.2e')} | "
            f"{_fmt(_num(row, 'err_traj'), '.2e')} | {_fmt(m.get('baseline_mb', math.nan), '.0f')} | "
            f"{_fmt(m.get('peak_mb', math.nan), '.0f')} | {_fmt(m.get('added_mb', math.nan), '.0f')} | "
            f"{escape(m.get('status', ''))} |")
    errors = {k: v["error"] for k, v in memory.items() if "error" in v}
    if errors:
        lines += ["", "Memory not measured: " + "; ".join(f"`{k}`: {escape(v)}" for k, v in errors.items())]
    return lines + [""]


WANG_WEN_2006 = Study(
    name="wang-wen-2006",
    title="Wang & Wen (2006), \"Gear method for solving differential equations of gear systems\", reproduced",
    stages=STAGES,
    write=write,
    summary="the paper's Table 1, Figure 3 and claims, with every built-in method",
)

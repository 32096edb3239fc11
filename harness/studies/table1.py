"""The paper's Table 1 (Wang & Wen 2006, sec. 4.1): as printed, beside the generic report's rows, and reproduced.

Table 1 compares four methods on the nonlinear pendulum at one step, h = 0.001 s: their time, the peak angle θmax
they reach and its error. This module holds

- the table as printed (:data:`PAPER_TABLE_1`, :data:`PAPER_EXACT_ANGLE`) and what its own numbers show
  (:func:`angle_error_pct`, :func:`paper_table_note`);
- the section ``gear-harness report`` adds to the pendulum's rows (:func:`pendulum_section`, passed to
  :func:`gear_harness.report.write_report` as :data:`REPORT_SECTIONS`): the table beside our measurement;
- the study's Table 1 (:func:`table_1`, :func:`gear_k_table`, :func:`pendulum_text`), which
  :mod:`gear_harness.studies.paper` prints: the paper's rows at both readings
  (:data:`~gear_harness.studies.comparison.READINGS`) beside ours, the precision ranks with the floor of the
  measurement, every other method, and every k of eq. 18 with its observed order.

Symbols: θ the pendulum's angle (rad), θmax its peak, h a fixed step (s), rtol a relative tolerance, k the step
number of eq. 18 (its order), ω0 = √(g/l); "% error" is |value − exact| / exact × 100.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..figures import numeric
from ..markdown import cell, escape
from ..report_sections import ReportOptions
from ..tables import INTERVAL, TIME_UNITS, fmt, observed_order, ratio_spread
from .comparison import (
    EPS,
    GEAR_K,
    READINGS,
    TABLE_STEP,
    TIE_FACTOR,
    at_step,
    number,
    ok_rows,
    peak_floor,
    pendulum_constants,
    row_of,
    tie_ranks,
)
from .verdicts import verdict_precision

# ---------------------------------------------------------------------------------------------
# What the paper prints
# ---------------------------------------------------------------------------------------------

#: the paper's Table 1 (Wang & Wen 2006), as printed: method, step (s), time (s), maximum angle, error (%)
PAPER_TABLE_1 = (
    ("Instantaneous linear algorithm", 0.001, 171.8, 0.0958681920, 0.00000095),
    ("Taylor method", 0.001, 85.5, 0.0958681920, 0.00000094),
    ("State space method", 0.001, 21.4, 0.0958681922, 0.00000073),
    ("GEAR method", 0.001, 6.2, 0.0958681928, 0.00000001),
)
#: the paper's exact peak angle of the pendulum (sec. 4.1), printed to 14 digits
PAPER_EXACT_ANGLE = 0.09586819289916
#: "comparable accuracy" for an adaptive method's row in Table 1: the paper's GEAR row as printed (%)
COMPARABLE_PCT = 1e-8


def angle_error_pct(angle: float, exact: float = PAPER_EXACT_ANGLE) -> float:
    """|angle − exact| / exact × 100: the Error(%) of Table 1 recomputed from a printed angle."""
    return abs(angle - exact) / exact * 100.0


def paper_table_note() -> str:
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



# ---------------------------------------------------------------------------------------------
# Beside the generic report's rows
# ---------------------------------------------------------------------------------------------


def paper_table(frame: pd.DataFrame, unit: tuple[str, float] = TIME_UNITS[2]) -> str:
    """The paper's Table 1 beside our measurement of the pendulum at the paper's step 0.001 s (and the
    adaptive methods at their tightest tolerance); times, the paper's too, in ``unit`` (name, seconds)."""
    unit_name, seconds = unit
    lines = [f"| source | method | step / tolerance | time [{unit_name}] | maximum angle [rad] | error [%] |",
             "|---|---|---|---|---|---|"]
    for method, step, paper_seconds, angle, pct in PAPER_TABLE_1:
        lines.append(f"| paper (as printed) | {method} | h={step:g} | {paper_seconds / seconds:.4g} | {angle:.10f} | "
                     f"{pct:.2e} |")
    ok = frame[frame["status"] == "ok"]
    fixed = ok[numeric(ok, "h").sub(0.001).abs() < 1e-12]
    adaptive = ok[numeric(ok, "rtol").notna()]
    if not adaptive.empty:
        tightest = numeric(adaptive, "rtol").min()
        adaptive = adaptive[numeric(adaptive, "rtol") == tightest]
    for _, row in pd.concat([fixed, adaptive]).iterrows():
        wall = pd.to_numeric(row.get("wall_median"), errors="coerce")
        lines.append(
            f"| measured | {escape(row['method'])} | {escape(row['setting'])} | {cell(wall / seconds, 'g')} | "
            f"{row.get('peak_angle_value', math.nan):.13f} | {row.get('peak_angle_pct_err', math.nan):.2e} |"
        )
    return "\n".join(lines)


def pendulum_section(problem: str, rows: pd.DataFrame, options: ReportOptions, level: str) -> list[str]:
    """The paper's Table 1 beside the rows of the pendulum (:func:`paper_table`), times in the report's unit:
    a section for :func:`gear_harness.report.write_report` (see :data:`gear_harness.report.Section`); ``[]``
    for another problem or rows without the peak angle."""
    if problem != "pendulum" or "peak_angle_value" not in rows:
        return []
    return [f"{level}# The paper's Table 1 beside our measurement", "",
            "The paper's times are from its own (unnamed) 2006 machine; ours are medians on this one. "
            "Error [%] is |θmax − exact| / exact × 100 with the exact θmax = 2 arcsin(θ'(0)/(2ω0)).", "",
            paper_table(rows, options.unit), ""]


#: the sections ``gear-harness report`` and :func:`gear_harness.write_report` pass to
#: :func:`gear_harness.report.write_report`: the paper's Table 1 beside the pendulum's rows
REPORT_SECTIONS = (pendulum_section,)

# ---------------------------------------------------------------------------------------------
# Reproduced, for the study
# ---------------------------------------------------------------------------------------------


def comparable_row(rows: pd.DataFrame, target: float = COMPARABLE_PCT) -> tuple[pd.Series | None, bool]:
    """The row of one adaptive method for Table 1: the loosest rtol whose peak-angle error is at most
    ``target`` %, and True; else its most accurate ok row, and False (``None`` when none is ok)."""
    ok = ok_rows(rows).assign(_rtol=numeric(rows, "rtol"), _err=numeric(rows, "peak_angle_pct_err"))
    ok = ok[np.isfinite(ok["_err"])]
    if ok.empty:
        return None, False
    reached = ok[ok["_err"] <= target].sort_values("_rtol", ascending=False)
    if not reached.empty:
        return reached.iloc[0], True
    return ok.sort_values("_err").iloc[0], False


def precision_ranks(pendulum: pd.DataFrame) -> dict[str, str]:
    """Each fixed-step method's rank on the peak-angle error at Table 1's step, by method: errors within
    :data:`~gear_harness.studies.comparison.TIE_FACTOR` of each other, or below the measurement's floor
    (:func:`~gear_harness.studies.comparison.peak_floor`, counted as the floor), share a rank, marked "=" ("1=")."""
    rows = ok_rows(at_step(pendulum, TABLE_STEP))
    rows = rows[np.isfinite(numeric(rows, "peak_angle_pct_err"))]
    if rows.empty:
        return {}
    constants = pendulum_constants(pendulum)
    effective = [max(number(row, "peak_angle_pct_err"), peak_floor(row, constants)) for _, row in rows.iterrows()]
    ranks = tie_ranks(effective)
    shared = {r for r in ranks if ranks.count(r) > 1}
    return {m: f"{r}{'=' if r in shared else ''}" for m, r in zip(rows["method"], ranks)}


def _paper_rows() -> list[tuple[str, str, str]]:
    """Table 1's rows at both readings: (paper's row, reading, method), a row the readings share once."""
    rows = []
    for paper_name, *_ in PAPER_TABLE_1:
        methods = {r.name: r.methods[paper_name] for r in READINGS}
        if len(set(methods.values())) == 1:
            rows.append((paper_name, "both", next(iter(methods.values()))))
        else:
            rows += [(paper_name, reading, method) for reading, method in methods.items()]
    return rows


def table_1(pendulum: pd.DataFrame, unit: tuple[str, float]) -> list[str]:
    """The paper's four rows at both readings beside ours (:data:`~gear_harness.studies.comparison.READINGS`),
    a precision verdict at each reading and the floor of the peak-angle measurement, then every other method
    (fixed-step at h = 0.001, adaptive at the tolerance that reaches comparable accuracy); times as ratios to
    the Gear row too, each with its bootstrap interval."""
    name, seconds = unit
    gear_row = row_of(pendulum, "gear-k", h=TABLE_STEP)
    paper = {row[0]: row for row in PAPER_TABLE_1}
    paper_gear = PAPER_TABLE_1[-1][2]
    ranks = precision_ranks(pendulum)
    lines = [f"| paper's row | reading | our method | step | paper time [s] | paper time / GEAR | our time [{name}] | "
             "our time / gear-k | paper θmax [rad] | our θmax [rad] | paper error [%] as printed | paper error "
             "[%] from its θmax | our error [%] | precision rank |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for paper_name, reading, method in _paper_rows():
        _, step, paper_s, paper_angle, paper_pct = paper[paper_name]
        row = row_of(pendulum, method, h=step)
        status = " (not run)" if row is None else "" if row["status"] == "ok" else f" ({row['status']})"
        ratio = "1" if method == "gear-k" else ratio_spread(row, gear_row).text()
        lines.append(
            f"| {paper_name} | {reading} | `{method}`{status} | {step:g} | {paper_s:g} | {paper_s / paper_gear:.3g} | "
            f"{fmt(number(row, 'wall_median') / seconds)} | {ratio} | {paper_angle:.10f} | "
            f"{fmt(number(row, 'peak_angle_value'), '.13f')} | {paper_pct:.2g} | {angle_error_pct(paper_angle):.3g} | "
            f"{fmt(number(row, 'peak_angle_pct_err'), '.3g')} | {ranks.get(method, '–')} |")
    lines += ["", "**More precise at each reading** (the rule is in \"Verdict on each claim\"): "
              + "; ".join(f"{r.name} ({', '.join(r.rivals)}): **{verdict_precision(pendulum, r).verdict}**"
                          for r in READINGS) + ".", "", *_floor_text(pendulum, ranks), "",
              f"Time ratios carry their {INTERVAL:.0%} bootstrap interval [low–high] over resamples of the rows' "
              "timing samples; a ratio without one rests on rows that hold one timing sample each (no spread "
              "measured). The paper's times are single figures.", ""]
    lines += [f"Every other method of the registry: fixed-step ones at h = {TABLE_STEP:g}; adaptive ones at the "
              f"loosest tolerance whose peak-angle error is at most {COMPARABLE_PCT:g} % (the paper's GEAR row as "
              "printed), or, when none reaches it, at their most accurate tolerance (marked \"not reached\").", "",
              f"| method | kind | setting | status | time [{name}] | time / gear-k | nfev | θmax [rad] | error [%] | "
              "precision rank |", "|---|---|---|---|---|---|---|---|---|---|"]
    shown = {m for r in READINGS for m in r.methods.values()}
    for method, rows in pendulum.groupby("method", sort=True):
        if method in shown:
            continue
        if numeric(rows, "h").notna().any():
            row, kind = row_of(rows, method, h=TABLE_STEP), "fixed step"
        else:
            row, reached = comparable_row(rows)
            kind = "adaptive" + ("" if reached else ", not reached")
        if row is None:
            continue
        lines.append(f"| `{method}` | {kind} | {escape(row['setting'])} | {escape(row['status'])} | "
                     f"{fmt(number(row, 'wall_median') / seconds)} | {ratio_spread(row, gear_row).text()} | "
                     f"{fmt(number(row, 'nfev'), '.0f')} | {fmt(number(row, 'peak_angle_value'), '.13f')} | "
                     f"{fmt(number(row, 'peak_angle_pct_err'), '.3g')} | {ranks.get(method, '')} |")
    return lines


def _floor_text(pendulum: pd.DataFrame, ranks: dict[str, str]) -> list[str]:
    """What the peak-angle measurement resolves at Table 1's step, derived as
    :func:`~gear_harness.studies.comparison.peak_floor` does, and the rows at its floor."""
    gear = row_of(pendulum, "gear-k", h=TABLE_STEP)
    if gear is None:
        return []
    c = pendulum_constants(pendulum)
    peak_time = c["period"] / 4.0
    s = peak_time / TABLE_STEP - math.floor(peak_time / TABLE_STEP)
    fourth = c["w0"] ** 4 * math.sin(c["exact"]) * math.cos(c["exact"])
    interpolation = fourth / 24.0 * (s * (1.0 - s) * TABLE_STEP**2) ** 2
    round_off = math.sqrt(peak_time / TABLE_STEP) * EPS * c["exact"]
    floor = peak_floor(gear, c)
    rows = ok_rows(at_step(pendulum, TABLE_STEP))
    near = sorted(((m, e) for m, e in zip(rows["method"], numeric(rows, "peak_angle_pct_err"))
                   if e <= TIE_FACTOR * floor), key=lambda pair: pair[1])
    text = ("**The floor of the peak-angle measurement.** θmax is read where θ' falls through 0 on the cubic "
            "Hermite interpolant of a fixed-step method's steps, at the first peak t* = T/4 = "
            f"{peak_time:.6f} s, s = {s:.3f} of the way into its step of h = {TABLE_STEP:g}. That interpolant is "
            f"off by |θ''''(t*)| / 24 · (s (1 − s) h²)² = {interpolation:.2g} rad there (θ''''(t*) = ω0⁴ sin θmax "
            f"cos θmax = {fourth:.4g} rad/s⁴); round-off over the N = {peak_time / TABLE_STEP:.0f} steps to the peak "
            f"adds up to about √N · eps · θmax = {round_off:.2g} rad. The larger, {floor * c['exact'] / 100:.2g} rad "
            f"= {floor:.2g} %, is the floor: an error below it is the measurement's, not the method's, so it counts "
            f"as the floor, and errors within {TIE_FACTOR:g}× of each other share a rank.")
    if near:
        text += (f" Within {TIE_FACTOR:g}× of the floor: "
                 + ", ".join(f"`{m}` {e:.2g} % (rank {ranks.get(m, '–')})" for m, e in near)
                 + ". Their two-digit errors are set by where the peak falls in its step and how it is located, not "
                 "by the method: located another way they change by up to 5×, and their order with them; they are "
                 "ranked as tied.")
    return [text]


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
        row = row_of(rows, method, h=TABLE_STEP)
        traj = observed_order(rows[numeric(rows, "err_traj") >= ORDER_FLOOR], "err_traj")
        peak = observed_order(rows[numeric(rows, "peak_angle_pct_err") >= 100 * ORDER_FLOOR], "peak_angle_pct_err")
        orders[k] = traj.order
        lines.append(f"| {k} | `{method}` | {fmt(number(row, 'peak_angle_pct_err'), '.3g')} | "
                     f"{fmt(number(row, 'err_traj'), '.3g')} | {fmt(number(row, 'wall_median') / seconds)} | "
                     f"{fmt(traj.order, '.2f')} | {traj.h_from:g} … {traj.h_to:g} ({traj.points} points) | "
                     f"{fmt(peak.order, '.2f')} | {k} |")
    return lines, orders


def pendulum_text(pendulum: pd.DataFrame) -> list[str]:
    """The paragraph that opens the study's Table 1: the pendulum, its span and periods, and how θmax and its
    error are measured (from the rows' parameters)."""
    c = pendulum_constants(pendulum)
    return [f"The pendulum θ'' + (g/l) sin θ = 0, θ(0) = 0, θ'(0) = {c['rate']:g} rad/s, g = {c['g']:g}, "
            f"l = {c['length']:g} (sec. 4.1), over t ∈ [0, {c['t_end']:g}] s: the paper gives no span; ours holds "
            f"{c['t_end'] / c['period']:.2f} periods of 4 K(k²)/ω0 = {c['period']:.7g} s. θmax is located from the "
            "solution, at the zeros of θ' (the peak-angle quantity of `problems/pendulum.py`), and its error is "
            f"against the exact 2 arcsin(θ'(0)/(2ω0)) = {c['exact']:.14f} rad (the paper prints "
            f"{PAPER_EXACT_ANGLE!r}). `gear-k` is eq. 18 with k = 4 (BDF4)."]


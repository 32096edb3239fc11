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
problem's time and memory, and the verdict table. Every verdict is computed from the rows by the rules of
:mod:`gear_harness.verdicts`, stated beside it, and those that rest on times are recomputed on resampled
timings; nothing in the report is written by hand, so another machine changes its times, not its reasoning.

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

from ..atomic import Staged
from ..figures import closing, numeric, save_png, work_precision_plot
from ..report import (
    PAPER_TABLE_1,
    ReportOptions,
    _cost_part,
    _glossary,
    _provenance_footer,
    escape,
    plain,
    summary_table,
)
from ..tables import INTERVAL, fmt, observed_order, ratio_spread, time_unit
from ..text import clean_text
from .reproduce import Stage, Study, stage_summary
from .verdicts import (
    EPS,
    GEAR_K,
    PEAK_TARGETS,
    READINGS,
    TABLE_STEP,
    TIE_FACTOR,
    at_step,
    number,
    ok_rows,
    peak_floor,
    pendulum_constants,
    robust,
    row_of,
    tie_ranks,
    verdict_adaptivity,
    verdict_efficiency,
    verdict_experiment,
    verdict_large,
    verdict_order,
    verdict_poly7,
    verdict_precision,
    verdict_stiff,
    verdict_table,
    verdict_universal,
    verdict_work_per_step,
)

# ---------------------------------------------------------------------------------------------
# What the paper prints
# ---------------------------------------------------------------------------------------------

#: the paper's exact peak angle of the pendulum (sec. 4.1), printed to 14 digits
PAPER_EXACT_ANGLE = 0.09586819289916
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
#: the large stage's methods of other families than BDF ("suits large systems especially" is a comparison with
#: them): each solves n = 2048 within the stage's 30 s per solve here, or is a row with its status (LSODA, which
#: factors a dense 2048 × 2048 Jacobian, times out)
LARGE_OTHER_FAMILIES = ("scipy-radau", "scipy-lsoda", "scipy-rk45", "scipy-dop853")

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
          methods=("gear", "scipy-bdf", "cvode-bdf", "cvode-bdf-spgmr", "cvode-bdf-spgmr-lu", *LARGE_OTHER_FAMILIES),
          repeats=3, time_budget=2.0, time_limit=30.0,
          why="large (sec. 5: \"especially for large differential equations\"): the 2-D Brusselator, n = 2048, sparse; "
              "the BDF codes and methods of other families that can take it: Radau IIA with the sparse Jacobian, "
              "LSODA (dense Jacobians only), two explicit Runge-Kutta pairs"),
)


# ---------------------------------------------------------------------------------------------
# Table 1
# ---------------------------------------------------------------------------------------------


def angle_error_pct(angle: float, exact: float = PAPER_EXACT_ANGLE) -> float:
    """|angle − exact| / exact × 100: the Error(%) of Table 1 recomputed from a printed angle."""
    return abs(angle - exact) / exact * 100.0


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
    :data:`~gear_harness.verdicts.TIE_FACTOR` of each other, or below the measurement's floor
    (:func:`~gear_harness.verdicts.peak_floor`, counted as the floor), share a rank, marked "=" ("1=")."""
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
    """The paper's four rows at both readings beside ours (:data:`~gear_harness.verdicts.READINGS`), a precision
    verdict at each reading and the floor of the peak-angle measurement, then every other method (fixed-step at
    h = 0.001, adaptive at the tolerance that reaches comparable accuracy); times as ratios to the Gear row too,
    each with its bootstrap interval."""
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
    :func:`~gear_harness.verdicts.peak_floor` does, and the rows at its floor."""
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


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def _figure(staged: Staged, frame: pd.DataFrame, problem: str, name: str, *, error: str, title: str,
            costs: tuple[str, ...] = ("wall_median", "nfev")) -> list[str]:
    fig = work_precision_plot(frame, problem, error=error, costs=costs, title=title)
    if fig is None:
        return [f"(no {error} measured: no diagram)", ""]
    with closing(fig):
        staged.write(name, lambda target: save_png(fig, target))
    return [f"![{escape(title)}]({name})", ""]


def _methods_section(frames: dict[str, pd.DataFrame]) -> list[str]:
    from ..registry import get_method

    names = sorted({m for f in frames.values() for m in f["method"].unique()})
    lines = ["| method | what it is | source |", "|---|---|---|"]
    for name in names:
        try:
            method = get_method(name)
            lines.append(f"| `{name}` | {escape(method.description, None)} | {escape(method.citation, None)} |")
        except Exception:  # noqa: BLE001 - unavailable here: the rows still say what ran
            lines.append(f"| `{name}` | (not loadable here) | |")
    return lines


def _problem_part(staged: Staged, frame: pd.DataFrame, slug: str, title: str, unit, *, error: str = "err_traj",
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
    from ..provenance import distribution_version
    from ..store import DEFAULT_DB, Store

    out_dir.mkdir(parents=True, exist_ok=True)
    everything = pd.concat(frames.values(), ignore_index=True)
    unit = time_unit(everything)
    uname, seconds = unit
    pendulum = frames["pendulum"]
    stiff = {name: frames[name] for name in ("rober", "vdpol") if name in frames}
    with Staged(out_dir) as staged:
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
            *(verdict_precision(pendulum, reading) for reading in READINGS),
            robust(verdict_efficiency, pendulum),
            verdict_stiff(stiff),
            verdict_order(orders),
            verdict_poly7(figure3.poly7_distance, figure3.poly7_evidence),
            robust(lambda rows: verdict_large(rows, memory), large),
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
        record = {"study": study.name, "harness_version": distribution_version("gear-harness"),
                  "files": [*staged.names, "report.json"],
                  "verdicts": [v.record() for v in verdicts]}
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
                     f"{escape(row['status'])} | {fmt(number(row, 'setup_s') / seconds)} | "
                     f"{fmt(number(row, 'wall_median') / seconds)} | {fmt(number(row, 'nsteps'), '.0f')} |")
    return lines + [""]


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


def _figure3_part(staged: Staged) -> _Part:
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
    from ..registry import get_problem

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


def _trace_part(staged: Staged) -> _Part:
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
    from ..memory import peak_memory

    readings = {}
    for _, row in ok_rows(large).iterrows():
        readings[row["method"]] = peak_memory(spec, row["method"], rtol=number(row, "rtol"))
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
            f"{fmt(number(row, 'wall_median'))} | {fmt(number(row, 'nfev'), '.0f')} | "
            f"{fmt(number(row, 'njev'), '.0f')} | {fmt(number(row, 'nlu'), '.0f')} | "
            f"{fmt(number(row, 'nsteps'), '.0f')} | "
            f"{fmt(number(row, 'err_final'), '.2e')} | "
            f"{fmt(number(row, 'err_traj'), '.2e')} | {fmt(m.get('baseline_mb', math.nan), '.0f')} | "
            f"{fmt(m.get('peak_mb', math.nan), '.0f')} | {fmt(m.get('added_mb', math.nan), '.0f')} | "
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

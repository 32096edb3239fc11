"""Tolerance proportionality of the BDF codes; writes results/benchmarks/tolerance.md.

Usage::

    python benchmarks/tolerance_bench.py            # rtol 1e-2 … 1e-10 (a few minutes on 2 cores)
    python benchmarks/tolerance_bench.py --force    # run cells again even when the store has them

A code is tolerance proportional when its error follows the tolerance it is given: error / rtol stays
of order one from loose to tight tolerances, and log(error) against log(rtol) has slope 1. A local
error control does not guarantee either (the global error sums the local errors of all steps, and
their number grows as the tolerance shrinks), so the property is measured, not assumed:

* problems: the stiff test set (rober, hires, vdpol, vdpolm, orego, e5, pollu) and the pendulum;
* methods: ``gear``, ``cvode-bdf``, ``scipy-bdf``, ``scipy-lsoda`` (one that is unavailable here gets
  its rows with that status);
* rtol = 1e-2, 1e-3, …, 1e-10, atol as each problem suggests;
* error: ``err_final``, the max-norm relative error at t_end against the problem's reference.

Reported: per problem, error / rtol for every method and tolerance and the slope of a least-squares
fit of log10(error) on log10(rtol); per method, the median and the largest error / rtol (over all
cells and over the loose tolerances rtol ≥ LOOSE_RTOL alone) and the median slope. The solves go
through ``gear_harness.run`` (isolated cells; one timing run, since this is about accuracy) into a scratch
store, ``results/scratch/tolerance.sqlite``; the report is written from the frame the run returns.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gear_harness  # noqa: E402

OUT_DIR = ROOT / "results" / "benchmarks"
REPORT = OUT_DIR / "tolerance.md"
DB = ROOT / "results" / "scratch" / "tolerance.sqlite"

PROBLEMS = ("rober", "hires", "vdpol", "vdpolm", "orego", "e5", "pollu", "pendulum")
METHODS = ("gear", "cvode-bdf", "scipy-bdf", "scipy-lsoda")
RTOLS = tuple(10.0**-k for k in range(2, 11))
#: the tolerances summarized separately as "loose"
LOOSE_RTOL = 1e-4
#: a problem on which no method's slope reaches this is named in the report as one where the error
#: does not follow rtol for any code
NOBODY_PROPORTIONAL = 0.6
ERROR = "err_final"


def run(force: bool) -> pd.DataFrame:
    frame = gear_harness.run(problems=list(PROBLEMS), methods=list(METHODS), rtol=list(RTOLS), repeats=1,
                        time_budget=0.5, db=str(DB), force=force, progress=True)
    frame = frame[frame["problem"].isin(PROBLEMS) & frame["method"].isin(METHODS)].copy()
    frame["rtol"] = frame["rtol"].astype(float)
    error = pd.to_numeric(frame[ERROR], errors="coerce")
    frame["ratio"] = np.where(frame["status"] == "ok", error / frame["rtol"], np.nan)
    return frame


def slope(cells: pd.DataFrame) -> float:
    """The slope of log10(error) on log10(rtol) over the cells with a positive finite error (NaN with
    fewer than three)."""
    ok = cells[(cells["ratio"] > 0) & np.isfinite(cells["ratio"])]
    if len(ok) < 3:
        return math.nan
    return float(np.polyfit(np.log10(ok["rtol"]), np.log10(ok["ratio"] * ok["rtol"]), 1)[0])


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for method in METHODS:
        cells = frame[frame["method"] == method]
        ratios = cells["ratio"].dropna()
        loose = cells[cells["rtol"] >= LOOSE_RTOL]["ratio"].dropna()
        slopes = pd.Series([slope(cells[cells["problem"] == p]) for p in PROBLEMS]).dropna()
        worst = cells.loc[ratios.idxmax()] if len(ratios) else None
        rows.append({
            "method": method,
            "cells ok": f"{len(ratios)} / {len(cells)}",
            "median err/rtol": ratios.median(),
            "max err/rtol": ratios.max(),
            "max at": "–" if worst is None else f"{worst['problem']} {worst['rtol']:g}",
            f"median err/rtol, rtol ≥ {LOOSE_RTOL:g}": loose.median(),
            f"max err/rtol, rtol ≥ {LOOSE_RTOL:g}": loose.max(),
            "median slope": slopes.median(),
            "slope range": f"{slopes.min():.2f} … {slopes.max():.2f}" if len(slopes) else "–",
        })
    return pd.DataFrame(rows)


def cell_text(cells: pd.DataFrame) -> str:
    if cells.empty:
        return "missing"
    row = cells.iloc[0]
    if row["status"] != "ok":
        return str(row["status"])
    return f"{row['ratio']:.3g}" if np.isfinite(row["ratio"]) else "–"


def problem_table(frame: pd.DataFrame, problem: str) -> list[str]:
    cells = frame[frame["problem"] == problem]
    lines = ["| rtol | " + " | ".join(METHODS) + " |", "|---|" + "---|" * len(METHODS)]
    for rtol in RTOLS:
        at = cells[np.isclose(cells["rtol"], rtol, rtol=1e-9, atol=0.0)]
        lines.append(f"| {rtol:g} | " + " | ".join(cell_text(at[at["method"] == m]) for m in METHODS) + " |")
    slopes = [slope(cells[cells["method"] == m]) for m in METHODS]
    lines.append("| slope | " + " | ".join("–" if math.isnan(s) else f"{s:.2f}" for s in slopes) + " |")
    return lines


def fmt(value) -> str:
    if isinstance(value, str):
        return value
    return "–" if value is None or not math.isfinite(value) else f"{value:.3g}"


def write_report(frame: pd.DataFrame, seconds: float) -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    table = summary(frame)
    lines = [
        "# Tolerance proportionality of the BDF codes",
        "",
        f"Written by `benchmarks/tolerance_bench.py` on {time.strftime('%Y-%m-%d %H:%M')} in {seconds / 60:.1f} min. "
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, NumPy {np.__version__}, SciPy {__import__('scipy').__version__}.",
        "",
        f"Error: `{ERROR}` (max-norm relative error at t_end against each problem's reference); atol as each "
        f"problem suggests; rtol ∈ {{{', '.join(f'{r:g}' for r in RTOLS)}}}. A proportional code keeps "
        "err/rtol of order one at every tolerance and has slope 1 (log10 err against log10 rtol, least "
        "squares over the tolerances that succeeded). A cell that did not succeed shows its status.",
        "",
        "## Summary per method",
        "",
        "| " + " | ".join(table.columns) + " |",
        "|---|" + "---|" * (len(table.columns) - 1),
    ]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(fmt(v) for v in row) + " |")
    nobody = [p for p in PROBLEMS
              if max((slope(frame[(frame["problem"] == p) & (frame["method"] == m)]) for m in METHODS),
                     key=lambda v: -math.inf if math.isnan(v) else v) < NOBODY_PROPORTIONAL]
    if nobody:
        lines += ["", f"No code reaches slope {NOBODY_PROPORTIONAL} on {', '.join(nobody)}: there the error does not "
                      "follow rtol for any of them, and its ratios describe the problem and its error measure more "
                      "than a code."]
    lines += ["", "## err/rtol per problem", ""]
    for problem in PROBLEMS:
        lines += [f"### {problem}", "", *problem_table(frame, problem), ""]
    failed = frame[frame["status"] != "ok"]
    if not failed.empty:
        lines += ["## Cells that did not succeed", ""]
        for _, row in failed.sort_values(["problem", "method", "rtol"]).iterrows():
            lines.append(f"* {row['problem']}, {row['method']}, rtol {row['rtol']:g}: {row['status']} — "
                         f"{str(row['message'])[:200]}")
        lines.append("")
    REPORT.write_text("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--force", action="store_true", help="run cells again even when stored")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    frame = run(args.force)
    write_report(frame, time.perf_counter() - started)
    pd.set_option("display.width", 200)
    print(summary(frame).to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print(f"wrote {REPORT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""CVODE on a large sparse problem: the Brusselator against ``gear`` and ``scipy-bdf``; writes
results/benchmarks/brusselator.md.

Usage::

    python benchmarks/brusselator_bench.py            # N = 16 and 64 at rtol 1e-4, 1e-6, 1e-8 (about 8 minutes)
    python benchmarks/brusselator_bench.py --quick    # N = 64 at rtol 1e-6 only, one timing run
    python benchmarks/brusselator_bench.py --force    # run cells again even when the store has them

What is measured (reported, not asserted), on brusselator-2d (Hairer & Wanner's 2-D Brusselator, n = 2 N²):

* through ``gear_harness.run`` (isolated cells, an accuracy run against the problem's computed reference, then
  warm-up and repeated timing runs without output grid; store ``results/scratch/brusselator.sqlite``):
  status, median wall time, ``nfev``, ``nsteps``, ``njev``, ``nlu``, ``err_final``, ``err_traj``;
* in a fresh interpreter per (N, method, rtol): the peak resident memory of one solve without output grid
  (Linux's VmHWM), beside that of an interpreter that only builds the problem, and for the CVODE methods the
  Krylov counters of that solve that have no name of ours (``NumLinIters``, ``NumJtimesEvals``).

Methods: ``gear`` and ``scipy-bdf`` (both with the sparse Jacobian and SuperLU), the two CVODE Krylov
methods ``cvode-bdf-spgmr`` (matrix-free) and ``cvode-bdf-spgmr-lu`` (preconditioned by the SuperLU factors
of I − γJ), and ``cvode-bdf`` with its dense solver, which refuses N = 64 as unsupported. The reference at
N = 64 is the problem's large-grid reference (problems/brusselator.py), computed once and cached under
results/.cache; the time this run took to resolve it is reported (a fraction of a second when cached).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gear_harness  # noqa: E402
from gear_harness import references  # noqa: E402
from gear_harness.core import Request  # noqa: E402
from gear_harness.provenance import provenance  # noqa: E402
from gear_harness.registry import get_method, get_problem  # noqa: E402

OUT_DIR = ROOT / "results" / "benchmarks"
REPORT = OUT_DIR / "brusselator.md"
DB = ROOT / "results" / "scratch" / "brusselator.sqlite"

PROBLEM = "brusselator-2d"
GRIDS = (16, 64)
RTOLS = (1e-4, 1e-6, 1e-8)
QUICK_GRIDS = (64,)
QUICK_RTOLS = (1e-6,)
METHODS = ("gear", "scipy-bdf", "cvode-bdf-spgmr", "cvode-bdf-spgmr-lu", "cvode-bdf")
REPEATS = 3
TIME_BUDGET = 1.0
TIME_LIMIT = 300.0


def spec(N: int) -> str:
    return f"{PROBLEM}:N={N}"


# ---------------------------------------------------------------------------------------------
# Measurements
# ---------------------------------------------------------------------------------------------


def prepare_references(grids) -> dict[int, dict]:
    """Resolve each grid's reference (computed once, then read from the cache) and time that."""
    out = {}
    for N in grids:
        start = time.perf_counter()
        ref = references.resolve(get_problem(PROBLEM, N=N))
        out[N] = {"source": ref.source, "error": ref.error, "grid_error": getattr(ref, "grid_error", math.nan),
                  "seconds": time.perf_counter() - start}
    return out


def run_cells(grids, rtols, force: bool) -> pd.DataFrame:
    frame = gear_harness.run(problems=[spec(N) for N in grids], methods=list(METHODS), rtol=list(rtols),
                        repeats=REPEATS, time_budget=TIME_BUDGET, time_limit=TIME_LIMIT, db=str(DB), force=force,
                        progress=True)
    frame = frame[frame["method"].isin(METHODS)].copy()
    frame["N"] = [json.loads(p)["N"] if isinstance(p, str) else math.nan for p in frame["params"]]
    return frame


def memory_child(method_name: str, N: int, rtol: float) -> dict:
    """One solve without output grid in this fresh interpreter: its peak RSS and, for CVODE, its Krylov counters.
    ``method_name == "none"`` only builds the problem (the baseline)."""
    problem = get_problem(PROBLEM, N=N)
    out: dict = {}
    if method_name != "none":
        method = get_method(method_name)
        request = Request(rtol=rtol, atol=problem.suggested_atol(rtol))
        if hasattr(method, "solve_with_info"):
            solution, info = method.solve_with_info(problem, request)
            out.update({k: info.get(k) for k in ("NumLinIters", "NumJtimesEvals", "NumPrecSolves")})
        else:
            solution = method.solve(problem, request)
        out["status"] = str(solution.status)
    out["peak_rss_mb"] = peak_rss_mb()
    return out


def peak_rss_mb() -> float:
    """This process's peak resident memory (Linux's VmHWM): :func:`gear_harness.memory.high_water_mb`."""
    from gear_harness.memory import high_water_mb

    return high_water_mb()[0]


def measure_memory(frame: pd.DataFrame, grids) -> tuple[pd.DataFrame, dict[int, float]]:
    """Peak RSS (and Krylov counters) of each finished cell, one fresh interpreter per solve."""
    def child(*args) -> dict:
        done = subprocess.run([sys.executable, __file__, "--memory-child", *map(str, args)], capture_output=True,
                              text=True, cwd=ROOT, check=False)
        if done.returncode != 0:
            return {"memory_message": done.stderr.strip()[-300:]}
        return json.loads(done.stdout.strip().splitlines()[-1])

    baseline = {N: child("none", N, 0.0)["peak_rss_mb"] for N in grids}
    extra = []
    for _, row in frame.iterrows():
        if row["status"] == "ok":
            extra.append(child(row["method"], int(row["N"]), row["rtol"]))
        else:
            extra.append({})
    measured = pd.DataFrame(extra, index=frame.index)
    measured = measured.drop(columns=[c for c in ("status",) if c in measured])
    return frame.join(measured), baseline


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def fmt(value, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def integer(value) -> str:
    return "–" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{int(value)}"


def write_report(frame: pd.DataFrame, baseline: dict[int, float], refs: dict[int, dict], seconds: float,
                 command: str, grids, rtols) -> None:
    prov = provenance()
    lines = [
        "# CVODE on a large sparse problem: brusselator-2d",
        "",
        f"Written by `{command}` on {time.strftime('%Y-%m-%d %H:%M')} in {seconds / 60:.1f} min. Machine: "
        f"{prov['cpu']}, {os.cpu_count()} CPUs (shared with other work: treat time ratios within about ±20 % as "
        f"noise); Python {platform.python_version()}, NumPy {np.__version__}, SciPy {prov['scipy']}, "
        f"scikits.odes {prov['scikits_odes']}, SUNDIALS {prov['sundials']}.",
        "",
        "Hairer & Wanner's 2-D Brusselator with diffusion on a periodic N × N grid (n = 2 N² unknowns, sparse "
        f"Jacobian), on [0, 11.5]; rtol ∈ {{{', '.join(f'{r:g}' for r in rtols)}}}, atol = 1e-2 rtol (the "
        "problem's suggestion). Wall: median of timing runs without output grid after a warm-up "
        f"(gear_harness.run, up to {REPEATS} runs in a {TIME_BUDGET:g} s budget, at least one). Peak RSS: "
        "the high-water mark (VmHWM) of a fresh interpreter that solves once without output grid; *baseline* is "
        "one that only builds the problem. `err_final`: max relative error at t_end; `err_traj`: on the "
        "101-point grid, both against the computed reference below. `lin iters` / `Jv`: CVODE's GMRES iterations and "
        "difference-quotient Jacobian-vector products (each one rhs call, included in `nfev`).",
        "",
        "Methods: `gear` (handwritten Nordsieck BDF) and `scipy-bdf` with the sparse Jacobian and SuperLU; "
        "`cvode-bdf-spgmr`: CVODE BDF with SPGMR (maxl 20), no preconditioner, matrix-free; "
        "`cvode-bdf-spgmr-lu`: the same, preconditioned on the left by I − γJ factored by SuperLU; "
        "`cvode-bdf`: CVODE's dense direct solver (a sparse Jacobian is densified).",
        "",
        "## References",
        "",
        "| N | error estimate (err_final) | on the grid (err_traj) | resolved in | source |",
        "|---|---|---|---|---|",
    ]
    for N in grids:
        r = refs[N]
        lines.append(f"| {N} | {fmt(r['error'], '.2e')} | {fmt(r['grid_error'], '.2e')} | {r['seconds']:.1f} s | "
                     f"{r['source']} |")
    for N in grids:
        group = frame[frame["N"] == N].copy()
        lines += ["", f"## N = {N} (n = {2 * N * N}); baseline RSS {baseline[N]:.0f} MB", ""]
        lines.append("| method | rtol | status | wall [s] | peak RSS [MB] | nfev | nsteps | njev | nlu | lin iters | "
                     "Jv | err_final | err_traj |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        group["order"] = [METHODS.index(m) for m in group["method"]]
        for _, r in group.sort_values(["rtol", "order"], ascending=[False, True]).iterrows():
            lines.append(
                f"| {r['method']} | {r['rtol']:g} | {r['status']} | {fmt(r.get('wall_median'), '.2f')} | "
                f"{fmt(r.get('peak_rss_mb'), '.0f')} | {integer(r.get('nfev'))} | {integer(r.get('nsteps'))} | "
                f"{integer(r.get('njev'))} | {integer(r.get('nlu'))} | {integer(r.get('NumLinIters'))} | "
                f"{integer(r.get('NumJtimesEvals'))} | {fmt(r.get('err_final'), '.2e')} | "
                f"{fmt(r.get('err_traj'), '.2e')} |"
            )
        notes = group[group["status"] != "ok"]
        for (method, status, message), cells in notes.groupby(["method", "status", "message"], sort=False):
            at = ", ".join(f"{rtol:g}" for rtol in sorted(cells["rtol"], reverse=True))
            lines += ["", f"{method} (rtol {at}): {status}: {message}"]
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    REPORT.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="N = 64 at rtol 1e-6 only")
    parser.add_argument("--force", action="store_true", help="run cells again even when stored")
    parser.add_argument("--memory-child", nargs=3, metavar=("METHOD", "N", "RTOL"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.memory_child:
        method, N, rtol = args.memory_child
        print(json.dumps(memory_child(method, int(N), float(rtol))))
        return 0
    started = time.perf_counter()
    grids, rtols = (QUICK_GRIDS, QUICK_RTOLS) if args.quick else (GRIDS, RTOLS)
    refs = prepare_references(grids)
    frame = run_cells(grids, rtols, args.force)
    frame, baseline = measure_memory(frame, grids)
    command = "python benchmarks/brusselator_bench.py" + (" --quick" if args.quick else "")
    write_report(frame, baseline, refs, time.perf_counter() - started, command, grids, rtols)
    cols = ["N", "method", "rtol", "status", "wall_median", "peak_rss_mb", "nfev", "err_final"]
    pd.set_option("display.width", 200)
    print(frame[[c for c in cols if c in frame]].to_string(index=False))
    print(f"wrote {REPORT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark of the handwritten Gear method against CVODE and SciPy's BDF; writes results/benchmarks/gear.md.

Usage::

    python benchmarks/gear_bench.py            # everything (about 10 minutes on 2 cores)
    python benchmarks/gear_bench.py --quick    # fewer tolerances and repeats (a smoke run)
    python benchmarks/gear_bench.py --force    # run cells again even when the store has them

Three measurements, side by side in one run (they are reported, not asserted):

1. **work** — at rtol ∈ {1e-4, 1e-6, 1e-8} on vdpol, rober, hires, orego, e5 and pollu: ``gear``'s
   nsteps and nfev over ``cvode-bdf``'s at the same tolerance (target ≤ 1.5);
2. **time at matched accuracy** — ``gear``'s median wall time over the wall time ``scipy-bdf`` (and
   ``cvode-bdf``) needs for the same error, read off their work-precision curves by log-log
   interpolation between the tolerances run (target ≤ 0.5 against SciPy; the ratio to CVODE is reported);
3. **scale** — brusselator-2d at N = 64 (8 192 unknowns, sparse Jacobian) at rtol 1e-6: wall time and
   peak memory (VmHWM of a fresh interpreter per solve) of ``gear`` and ``scipy-bdf`` with its
   sparse Jacobian (targets: memory < 1 GB, time ≤ SciPy's).

The solves go through ``gear_harness.run`` (isolated cells, warm-up, median of repeats, the store in
``results/benchmarks/gear.sqlite``); the figures are the harness's work-precision diagrams. A cProfile
of ``gear`` on each problem says where the time of a step goes.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import json
import math
import os
import platform
import pstats
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from brusselator_bench import peak_rss_mb  # noqa: E402 - benchmarks/ is on the path of a script run from it

import gear_harness  # noqa: E402
from gear_harness.core import Request  # noqa: E402
from gear_harness.figures import error_column  # noqa: E402
from gear_harness.instrument import CallCounter, instrument  # noqa: E402
from gear_harness.registry import get_method, get_problem  # noqa: E402
from gear_harness.report import work_precision_figure  # noqa: E402

OUT_DIR = ROOT / "results" / "benchmarks"
REPORT = OUT_DIR / "gear.md"
#: the heading of the section of gear.md that a run keeps as it is (the figures quoted by methods/gear.py)
CHOICES_HEADING = "## Measurements behind the choices in methods/gear.py"
DB = OUT_DIR / "gear.sqlite"

PROBLEMS = ("vdpol", "rober", "hires", "orego", "e5", "pollu")
METHODS = ("gear", "cvode-bdf", "scipy-bdf")
TARGET_RTOLS = (1e-4, 1e-6, 1e-8)
#: the tolerances of the work-precision curves (wider than the targets so that SciPy's curve, which is
#: more accurate at the same rtol, brackets gear's errors)
CURVE_RTOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
QUICK_RTOLS = (1e-3, 1e-4, 1e-6, 1e-8, 1e-9)

WORK_TARGET = 1.5
TIME_TARGET = 0.5
BRUSSELATOR = "brusselator-2d"
BRUSSELATOR_N = 64
BRUSSELATOR_RTOL = 1e-6
BRUSSELATOR_METHODS = ("gear", "scipy-bdf")
MEMORY_TARGET_MB = 1024.0
PROFILE_RTOL = 1e-6
PROFILE_TIMING_REPEATS = 5


# ---------------------------------------------------------------------------------------------
# 1 and 2: the test set through gear_harness.run
# ---------------------------------------------------------------------------------------------


def run_test_set(rtols, repeats: int, force: bool) -> pd.DataFrame:
    frame = gear_harness.run(problems=list(PROBLEMS), methods=list(METHODS), rtol=list(rtols), repeats=repeats,
                        time_budget=2.0, db=str(DB), force=force, progress=True)
    return frame[frame["problem"].isin(PROBLEMS) & frame["method"].isin(METHODS)]


def pareto_front(curve: pd.DataFrame, err_col: str) -> tuple[np.ndarray, np.ndarray]:
    """log(error), log(wall) of the runs no other run beats in both (sorted by error): a curve that is
    not monotone (err_final of an oscillator at loose tolerances) is judged by its best runs."""
    points = curve[(curve[err_col] > 0) & np.isfinite(curve[err_col]) & (curve["wall_median"] > 0)]
    points = points.sort_values([err_col, "wall_median"])
    errors, walls = [], []
    for err, wall in zip(points[err_col].to_numpy(float), points["wall_median"].to_numpy(float)):
        if not walls or wall < walls[-1]:
            errors.append(err)
            walls.append(wall)
    return np.log(errors[::-1]), np.log(walls[::-1])


def interpolate_wall(curve: pd.DataFrame, error: float, err_col: str) -> tuple[float, bool]:
    """The wall time a method needs for ``error``: log-log interpolation on its Pareto front, and whether
    ``error`` lies inside the front's range (else its nearest segment is extended)."""
    le, lw = pareto_front(curve, err_col)
    if len(le) < 2 or not (error > 0 and math.isfinite(error)):
        return math.nan, False
    order = np.argsort(le)
    le, lw = le[order], lw[order]
    x = math.log(error)
    inside = bool(le[0] <= x <= le[-1])
    i = int(np.clip(np.searchsorted(le, x) - 1, 0, len(le) - 2))
    return float(np.exp(lw[i] + (lw[i + 1] - lw[i]) * (x - le[i]) / (le[i + 1] - le[i]))), inside


def ratio_table(frame: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for problem in PROBLEMS:
        group = frame[frame["problem"] == problem]
        ok = group[group["status"] == "ok"]
        err_col = error_column(ok) if not ok.empty else "err_final"
        ok = ok.assign(**{err_col: pd.to_numeric(ok[err_col], errors="coerce")})
        for rtol in TARGET_RTOLS:
            same = np.isclose(group["rtol"].astype(float), rtol, rtol=1e-9, atol=0.0)
            at = {m: group[(group["method"] == m) & same] for m in METHODS}
            row = {"problem": problem, "rtol": rtol, "error": err_col}
            g, cv = at["gear"], at["cvode-bdf"]
            row["gear status"] = g["status"].iloc[0] if len(g) else "missing"
            row["cvode status"] = cv["status"].iloc[0] if len(cv) else "missing"
            if len(g) and len(cv) and row["gear status"] == "ok" and row["cvode status"] == "ok":
                row["nsteps ratio (gear/cvode)"] = g["nsteps"].iloc[0] / cv["nsteps"].iloc[0]
                row["nfev ratio (gear/cvode)"] = g["nfev"].iloc[0] / cv["nfev"].iloc[0]
            if len(g) and row["gear status"] == "ok":
                err = float(g[err_col].iloc[0])
                wall = float(g["wall_median"].iloc[0])
                row["gear error"], row["gear wall [ms]"] = err, 1e3 * wall
                for other, label in (("scipy-bdf", "scipy"), ("cvode-bdf", "cvode")):
                    other_wall, inside = interpolate_wall(ok[ok["method"] == other], err, err_col)
                    row[f"time ratio vs {label}"] = wall / other_wall if other_wall > 0 else math.nan
                    row[f"{label} in range"] = inside
            rows.append(row)
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------------
# 3: the Brusselator, one fresh interpreter per solve
# ---------------------------------------------------------------------------------------------


def brusselator_child(method_name: str) -> dict:
    """Solve the Brusselator once here and report wall time, counters and this process's peak RSS."""
    problem = get_problem(BRUSSELATOR, N=BRUSSELATOR_N)
    counter = CallCounter()
    counted = instrument(problem, counter)
    request = Request(rtol=BRUSSELATOR_RTOL, atol=problem.suggested_atol(BRUSSELATOR_RTOL))
    start = time.perf_counter()
    solution = get_method(method_name).solve(counted, request)
    wall = time.perf_counter() - start
    return {
        "method": method_name,
        "status": str(solution.status),
        "message": solution.message,
        "wall": wall,
        "n": problem.n,
        "nfev": counter.nfev,
        **{k: v for k, v in solution.counters.as_dict().items() if k != "nfev"},
        "peak_rss_mb": peak_rss_mb(),
        "y_final": None if solution.y_final is None else solution.y_final.tolist(),
    }


def run_brusselator(repeats: int) -> pd.DataFrame:
    rows = []
    finals = {}
    for method in BRUSSELATOR_METHODS:
        walls = []
        for _ in range(repeats):
            out = subprocess.run([sys.executable, __file__, "--brusselator-child", method], capture_output=True,
                                 text=True, cwd=ROOT, check=False)
            if out.returncode != 0:
                rows.append({"method": method, "status": "failed", "message": out.stderr.strip()[-300:]})
                break
            result = json.loads(out.stdout.strip().splitlines()[-1])
            walls.append(result["wall"])
            finals[method] = result.pop("y_final")
        else:
            result["wall_median"] = float(np.median(walls))
            result["walls"] = ", ".join(f"{w:.2f}" for w in walls)
            rows.append(result)
    frame = pd.DataFrame(rows)
    if len(finals) == 2:
        a, b = (np.array(finals[m]) for m in BRUSSELATOR_METHODS)
        frame.attrs["max_difference"] = float(np.max(np.abs(a - b)))
    return frame


# ---------------------------------------------------------------------------------------------
# Profile: where the time of a step goes
# ---------------------------------------------------------------------------------------------

CATEGORIES = (
    ("right-hand side", lambda file, name: "/problems/" in file and "jac" not in name),
    ("Jacobian", lambda file, name: "/problems/" in file and "jac" in name),
    ("LU factorization", lambda file, name: "getrf" in name or "gstrf" in name),
    ("LU solves", lambda file, name: "getrs" in name or "SuperLU" in name),
    ("Nordsieck kernels", lambda file, name: file.endswith("methods/nordsieck.py")),
    ("step logic (gear.py)", lambda file, name: file.endswith("methods/gear.py")),
    ("harness wrappers", lambda file, name: "/harness/" in file or "scipy/integrate/_ivp/base.py" in file),
)


def profile(problem_name: str, rtol: float, **params) -> dict:
    problem = get_problem(problem_name, **params)
    counted = problem
    request = Request(rtol=rtol, atol=problem.suggested_atol(rtol))
    gear = get_method("gear")
    gear.solve(counted, request)  # warm-up
    walls = []
    gc.collect()
    gc.disable()  # as in the harness's timing runs: a collection would be charged to whatever runs then
    try:
        for _ in range(PROFILE_TIMING_REPEATS):
            start = time.perf_counter()
            gear.solve(counted, request)
            walls.append(time.perf_counter() - start)
        profiler = cProfile.Profile()
        profiler.enable()
        solution = gear.solve(counted, request)
        profiler.disable()
    finally:
        gc.enable()
    stats = pstats.Stats(profiler).stats
    totals = {label: 0.0 for label, _ in CATEGORIES}
    totals["numpy and other"] = 0.0
    for (file, _line, name), (_cc, _nc, tottime, _ct, _callers) in stats.items():
        for label, match in CATEGORIES:
            if match(file, name):
                totals[label] += tottime
                break
        else:
            totals["numpy and other"] += tottime
    total = sum(totals.values())
    steps = max(1, solution.counters.nsteps or 1)
    top = sorted(stats.items(), key=lambda kv: -kv[1][2])[:6]
    return {
        "problem": problem_name,
        "n": problem.n,
        "nsteps": steps,
        "us_per_step": 1e6 * min(walls) / steps,
        "profiled_us_per_step": 1e6 * total / steps,
        "shares": {k: v / total for k, v in totals.items()},
        "top": [(f"{Path(f).name}:{n}", tt / total) for (f, _l, n), (_a, _b, tt, _c, _d) in top],
    }


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def fmt(value, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def verdict(ok: bool) -> str:
    return "met" if ok else "**not met**"


def write_report(frame: pd.DataFrame, ratios: pd.DataFrame, bruss: pd.DataFrame, profiles: list[dict],
                 seconds: float, rtols) -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    lines = [
        "# The handwritten Gear method against CVODE and SciPy's BDF",
        "",
        f"Written by `benchmarks/gear_bench.py` on {time.strftime('%Y-%m-%d %H:%M')} in {seconds / 60:.1f} min. "
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, NumPy {np.__version__}, SciPy {__import__('scipy').__version__}. "
        "Wall times are medians of repeated solves without output grid (gear_harness.run: warm-up, GC off); the "
        "machine may have been shared, so treat ratios within about ±20 % as noise.",
        "",
        f"Tolerances run: rtol ∈ {{{', '.join(f'{r:g}' for r in rtols)}}}, atol as each problem suggests. "
        "Errors: `err_final` (max relative error at t_end against the IVP Test Set's reference).",
        "",
        "## Targets",
        "",
    ]
    work = ratios[["nsteps ratio (gear/cvode)", "nfev ratio (gear/cvode)"]].max(axis=1)
    time_scipy = ratios["time ratio vs scipy"]
    lines += [
        "| target | result |",
        "|---|---|",
        f"| (1) work: nsteps and nfev ≤ {WORK_TARGET}× cvode-bdf at each target rtol | "
        f"{verdict(bool((work.dropna() <= WORK_TARGET).all()))}: largest ratio {fmt(work.max(), '.2f')} "
        f"({int(work.isna().sum())} cells without a CVODE comparison) |",
        f"| (2) time: ≤ {TIME_TARGET}× scipy-bdf's wall time at matched accuracy | "
        f"{verdict(bool((time_scipy.dropna() <= TIME_TARGET).all()))}: largest ratio {fmt(time_scipy.max(), '.2f')}, "
        f"median {fmt(time_scipy.median(), '.2f')} |",
    ]
    if not bruss.empty and "wall_median" in bruss:
        b = bruss.set_index("method")
        mem_ok = bool((b["peak_rss_mb"] < MEMORY_TARGET_MB).get("gear", False))
        faster = bool(b.loc["gear", "wall_median"] <= b.loc["scipy-bdf", "wall_median"]) if len(b) == 2 else False
        lines.append(
            f"| (3) scale: brusselator-2d N={BRUSSELATOR_N} at rtol {BRUSSELATOR_RTOL:g}, peak memory < 1 GB, "
            f"wall ≤ scipy-bdf's | {verdict(mem_ok and faster)}: {fmt(b.loc['gear', 'peak_rss_mb'], '.0f')} MB, "
            f"{fmt(b.loc['gear', 'wall_median'], '.2f')} s against {fmt(b.loc['scipy-bdf', 'wall_median'], '.2f')} s |"
        )
    lines += ["", "## Ratios per problem and tolerance", ""]
    lines += [
        "Work ratios compare the same rtol. Time ratios compare equal error: gear's wall time over the wall "
        "time the other method needs for gear's error, interpolated log-log on the other method's Pareto front "
        "(its runs that no other of its runs beats in both error and time; `*` marks an error outside the "
        "front's range, where its nearest segment is extended).",
        "",
        "| problem | rtol | gear err | nsteps gear/cvode | nfev gear/cvode | gear wall [ms] | time gear/scipy | "
        "time gear/cvode | status gear / cvode |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in ratios.iterrows():
        star_s = "" if r.get("scipy in range", True) is True else "*"
        star_c = "" if r.get("cvode in range", True) is True else "*"
        lines.append(
            f"| {r['problem']} | {r['rtol']:g} | {fmt(r.get('gear error'), '.2e')} | "
            f"{fmt(r.get('nsteps ratio (gear/cvode)'), '.2f')} | {fmt(r.get('nfev ratio (gear/cvode)'), '.2f')} | "
            f"{fmt(r.get('gear wall [ms]'), '.1f')} | {fmt(r.get('time ratio vs scipy'), '.2f')}{star_s} | "
            f"{fmt(r.get('time ratio vs cvode'), '.2f')}{star_c} | {r['gear status']} / {r['cvode status']} |"
        )
    lines += ["", "## Work-precision diagrams", ""]
    for problem in PROBLEMS:
        path = work_precision_figure(frame[frame["problem"] == problem], problem, OUT_DIR / f"gear_{problem}.png")
        if path is not None:
            lines.append(f"![{problem}](gear_{problem}.png)")
            lines.append("")
    lines += ["## All cells", ""]
    cols = ["problem", "method", "rtol", "status", "err_final", "nsteps", "nfev", "njev", "nlu", "nreject",
            "wall_median"]
    table = frame[[c for c in cols if c in frame]]
    table = table.sort_values(["problem", "method", "rtol"], ascending=[True, True, False])
    lines.append(table.to_markdown(index=False, floatfmt=".3g"))
    lines += ["", f"## Scale: {BRUSSELATOR}, N = {BRUSSELATOR_N}", ""]
    if not bruss.empty:
        bcols = [c for c in ("method", "status", "n", "wall_median", "walls", "peak_rss_mb", "nsteps", "nfev", "njev",
                             "nlu", "nreject", "message") if c in bruss]
        lines.append(bruss[bcols].to_markdown(index=False, floatfmt=".3g"))
        if "max_difference" in bruss.attrs:
            lines += ["", f"Largest difference between the two final states: {bruss.attrs['max_difference']:.2e} "
                          "(u and v are of order 1–5; errors against the N = 64 reference, and CVODE's Krylov rows: "
                          "[brusselator.md](brusselator.md))."]
    lines += ["", "## Where the time goes (cProfile of `gear`, rtol 1e-6)", ""]
    labels = [label for label, _ in CATEGORIES] + ["numpy and other"]
    lines.append("| problem | n | steps | µs per step | profiled µs per step | " + " | ".join(labels) + " |")
    lines.append("|---|---|---|---|---|" + "---|" * len(labels))
    for p in profiles:
        shares = " | ".join(f"{100 * p['shares'][label]:.0f} %" for label in labels)
        lines.append(f"| {p['problem']} | {p['n']} | {p['nsteps']} | {p['us_per_step']:.0f} | "
                     f"{p['profiled_us_per_step']:.0f} | {shares} |")
    lines += ["", "Largest single entries (share of the profiled time):", ""]
    for p in profiles:
        lines.append(f"* {p['problem']}: " + ", ".join(f"{name} {100 * share:.0f} %" for name, share in p["top"]))
    lines += ["", "µs per step: the fastest of a few unprofiled solves (GC off) over the steps taken. The shares come "
                  "from one cProfile run, which inflates Python-level calls (about 2× the unprofiled time): read them "
                  "as proportions of the Python work. The solves use the problems without the harness's counting "
                  "wrappers.", ""]
    # the measurements behind the choices of methods/gear.py are quoted from earlier runs, not made here: kept
    kept = REPORT.read_text().partition(CHOICES_HEADING)[1:] if REPORT.exists() else ()
    REPORT.write_text("\n".join(lines) + "\n" + ("".join(kept) if kept and kept[0] else ""))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer tolerances and repeats")
    parser.add_argument("--force", action="store_true", help="run cells again even when stored")
    parser.add_argument("--brusselator-child", metavar="METHOD", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.brusselator_child:
        print(json.dumps(brusselator_child(args.brusselator_child)))
        return 0
    started = time.perf_counter()
    rtols = QUICK_RTOLS if args.quick else CURVE_RTOLS
    frame = run_test_set(rtols, repeats=3 if args.quick else 7, force=args.force)
    ratios = ratio_table(frame)
    bruss = run_brusselator(repeats=1 if args.quick else 3)
    profiles = [profile(p, PROFILE_RTOL) for p in PROBLEMS]
    profiles.append(profile(BRUSSELATOR, PROFILE_RTOL, N=BRUSSELATOR_N))
    write_report(frame, ratios, bruss, profiles, time.perf_counter() - started, rtols)
    pd.set_option("display.width", 200)
    print(ratios[["problem", "rtol", "nsteps ratio (gear/cvode)", "nfev ratio (gear/cvode)", "time ratio vs scipy",
                  "time ratio vs cvode"]].to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if not bruss.empty:
        print(bruss[[c for c in ("method", "status", "wall_median", "peak_rss_mb", "nsteps") if c in bruss]]
              .to_string(index=False))
    print(f"wrote {REPORT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The issue's default frequency-response sweep, timed: -> results/benchmarks/sweep.md.

The gear pair of the paper's example, Ω from 0.4 to 1.2 in steps of 0.002, up and down, with the exact dead
zone and with poly7: 4 sweeps of 401 points, 150 settling and 64 measured forcing periods a point, cvode-bdf
at rtol 1e-6 (the defaults of :class:`gear_harness.sweep.SweepSpec`). The two backlash models run side by
side in two processes (each its up- then its down-sweep, which need each other's order for continuation
only within a direction), into a fresh sweep database each; the target is under 10 minutes on 2 cores.

    python benchmarks/sweep_bench.py            # about 7 minutes on 2 cores
"""

from __future__ import annotations

import multiprocessing
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "benchmarks" / "sweep.md"
MODELS = ("exact", "poly7")


def sweep_model(args: tuple[str, str]) -> dict:
    """Both directions of one model into the database ``path``: points, failures, wall and solve seconds,
    rhs calls and the jumps."""
    from gear_harness.sweep import SweepSpec, detect_jumps, run_sweep

    model, path = args
    up = SweepSpec(0.4, 1.2, 0.002, "up", fixed={"backlash": model})
    started = time.perf_counter()
    branches = []
    walls = []
    for spec in (up, up.reversed()):
        began = time.perf_counter()
        branches.append(run_sweep(spec, db=path))
        walls.append(time.perf_counter() - began)
    points = [p for branch in branches for p in branch]
    jumps = detect_jumps(*branches)
    return {
        "model": model, "points": len(points), "failed": sum(p.status != "ok" for p in points),
        "wall": time.perf_counter() - started, "up_wall": walls[0], "down_wall": walls[1],
        "solve": sum(p.wall_s for p in points), "nfev": sum(p.nfev or 0 for p in points),
        "per_point": sorted(p.wall_s for p in points)[len(points) // 2],
        "jumps": [(j.low, j.high, j.up_change and (j.up_change.before, j.up_change.after),
                   j.down_change and (j.down_change.before, j.down_change.after)) for j in jumps],
        "method": up.method, "rtol": up.rtol, "settle": up.settle_periods, "measured": up.measured_periods,
    }


def main() -> int:
    from gear_harness.provenance import provenance

    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        jobs = [(model, str(Path(folder) / f"{model}.sqlite")) for model in MODELS]
        with multiprocessing.get_context("spawn").Pool(len(jobs)) as pool:
            results = pool.map(sweep_model, jobs)
    wall = time.perf_counter() - started
    prov = provenance()
    first = results[0]
    lines = [
        "# The default frequency-response sweep, timed",
        "",
        f"Written by `python benchmarks/sweep_bench.py` on {time.strftime('%Y-%m-%d %H:%M')} in {wall / 60:.1f} min. "
        f"Machine: {prov.get('cpu')}, {multiprocessing.cpu_count()} CPUs (shared with other work); Python "
        f"{platform.python_version()}, gear-harness commit {prov.get('git_commit')}, SUNDIALS {prov.get('sundials')}.",
        "",
        f"The paper's example gear, Ω = 0.4 … 1.2 step 0.002, up and down, both backlash models: "
        f"{sum(r['points'] for r in results)} points, each {first['settle']} settling + {first['measured']} measured "
        f"forcing periods from the previous point's end state, `{first['method']}` at rtol {first['rtol']:g}. The two "
        "models run side by side in two processes (`multiprocessing`, spawn), each into its own fresh sweep database.",
        "",
        f"**Wall time: {wall / 60:.2f} min on 2 cores** (the issue's target: under 10 min). Where it goes: the solver, "
        "per model below (\"solve\" is the sum of the points' solve times; the rest of a model's wall time is building "
        "problems, classifying and storing); the wall time is the slower model's plus process start-up.",
        "",
        "| model | points | not solved | wall [s] | up / down [s] | solve [s] | median per point [s] | nfev | "
        "hysteresis and jumps (up-sweep jumps between; down-sweep jumps between) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        jumps = "; ".join(f"[{low:g}, {high:g}]" + (f", up {u[0]:g}→{u[1]:g}" if u else "")
                          + (f", down {d[0]:g}→{d[1]:g}" if d else "") for low, high, u, d in r["jumps"]) or "none"
        lines.append(f"| {r['model']} | {r['points']} | {r['failed']} | {r['wall']:.0f} | {r['up_wall']:.0f} / "
                     f"{r['down_wall']:.0f} | {r['solve']:.0f} | {r['per_point']:.3f} | {r['nfev']} | {jumps} |")
    serial = sum(r["wall"] for r in results)
    lines += ["", f"Serially the two models would take {serial / 60:.1f} min; side by side {wall / 60:.1f} min "
              f"({serial / wall:.2f}×, bounded by the slower model, {max(r['wall'] for r in results) / 60:.1f} min)."]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {OUT} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

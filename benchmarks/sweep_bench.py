"""The issue's default frequency-response sweep, timed: -> results/benchmarks/sweep.md.

The gear pair of the paper's example, Ω from 0.4 to 1.2 in steps of 0.002, up and down, with the exact dead
zone and with poly7: 4 sweeps of 401 points, 150 settling and 64 measured forcing periods a point, cvode-bdf
at rtol 1e-6 (the defaults of :class:`gear_harness.studies.sweep.SweepSpec`). The four sweeps run side by side through
the harness's own path, :func:`gear_harness.studies.sweep.run_sweeps` with ``jobs=2`` (what ``gear-harness sweep
--jobs 2`` does): two points in flight, each in a child process of its own, each sweep's points in order
(continuation), into a fresh sweep database; the target is under 10 minutes on 2 cores.

    python benchmarks/sweep_bench.py            # about 7 minutes on 2 cores
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "benchmarks" / "sweep.md"
MODELS = ("exact", "poly7")
JOBS = 2


def main() -> int:
    from gear_harness.provenance import provenance
    from gear_harness.studies.sweep import SweepSpec, detect_jumps, run_sweeps

    specs = []
    for model in MODELS:
        up = SweepSpec(0.4, 1.2, 0.002, "up", fixed={"backlash": model})
        specs += [up, up.reversed()]
    finished: dict[int, float] = {}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        keys = [spec.key for spec in specs]

        def each(spec, point):
            finished[keys.index(spec.key)] = time.perf_counter() - started

        branches = run_sweeps(specs, db=Path(folder) / "sweeps.sqlite", jobs=JOBS, on_point=each)
    wall = time.perf_counter() - started
    prov = provenance()
    first = specs[0]
    points = [p for branch in branches for p in branch]
    solve = sum(p.wall_s for p in points)
    lines = [
        "# The default frequency-response sweep, timed",
        "",
        f"Written by `python benchmarks/sweep_bench.py` on {time.strftime('%Y-%m-%d %H:%M')} in {wall / 60:.1f} min. "
        f"Machine: {prov.get('cpu')}, {os.cpu_count()} CPUs (shared with other work; load average before/after in "
        f"the last line); Python {platform.python_version()}, gear-harness commit {prov.get('git_commit')}, "
        f"SUNDIALS {prov.get('sundials')}.",
        "",
        f"The paper's example gear, Ω = 0.4 … 1.2 step 0.002, up and down, both backlash models: {len(points)} "
        f"points, each {first.settle_periods} settling + {first.measured_periods} measured forcing periods from the "
        f"previous point's end state, `{first.method}` at rtol {first.rtol:g}. The four sweeps run side by side "
        f"through `run_sweeps(..., jobs={JOBS})` (what `gear-harness sweep --jobs {JOBS}` does): {JOBS} points in "
        "flight, each in a child process of its own, each sweep's points in order, into a fresh sweep database.",
        "",
        f"**Wall time: {wall / 60:.2f} min on {JOBS} cores** (the issue's target: under 10 min). Where it goes: the "
        f"points' solves take {solve:.0f} s in all ({solve / (JOBS * wall):.0%} of the {JOBS} × {wall:.0f} s "
        "available); the rest is forking each point's child, building its problem, classifying its window, storing "
        "it, and the slots left idle when fewer than two sweeps have a point ready.",
        "",
        "| model | sweep | points | not solved | finished at [s] | solve [s] | median per point [s] | nfev |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, (spec, branch) in enumerate(zip(specs, branches)):
        walls = sorted(p.wall_s for p in branch)
        lines.append(f"| {spec.fixed_params['backlash']} | {spec.direction} | {len(branch)} | "
                     f"{sum(not p.ok for p in branch)} | {finished.get(i, float('nan')):.0f} | {sum(walls):.0f} | "
                     f"{walls[len(walls) // 2]:.3f} | {sum(p.nfev or 0 for p in branch)} |")
    lines += ["", "| model | hysteresis [Ω] | up-sweep jumps between | down-sweep jumps between |", "|---|---|---|---|"]
    for m, model in enumerate(MODELS):
        for j in detect_jumps(branches[2 * m], branches[2 * m + 1]):
            up = f"{j.up_change.before:g} → {j.up_change.after:g}" if j.up_change else "–"
            down = f"{j.down_change.before:g} → {j.down_change.after:g}" if j.down_change else "–"
            lines.append(f"| {model} | {j.low:g} … {j.high:g} | {up} | {down} |")
    lines += ["", f"Load average (1 min) at the end: {os.getloadavg()[0]:.2f}."]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {OUT} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

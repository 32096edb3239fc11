"""Issue 11, §4: the executors' speedup with 2 workers and their overhead per cell -> results/benchmarks/executors.md.

Usage::

    python benchmarks/executor_bench.py              # 3 interleaved repeats (6.5 min on 2 cores; 13 min when loaded)
    python benchmarks/executor_bench.py --repeats 5  # more repeats
    python benchmarks/executor_bench.py --quick      # a smoke run: small matrices, one repeat (seconds)

What is measured (reported, not asserted), each configuration on a fresh temporary results database (nothing
is resumed), through :func:`gear_harness.runner.run_matrix`:

* **speedup**: a matrix of independent cells, ``pendulum`` with ``rk4`` at 14 fixed steps h = 6e-4 … 1.4e-3
  (0.6–1.5 s a cell: an accuracy run, a warm-up and one timing run; ``repeats=1`` and a large time budget, so
  that each cell does the same work however the machine is loaded), serially (``jobs=1``), on the local pool
  (``jobs=2``: threads, each waiting on its cell's forked child) and on a ``LocalCluster`` of 2 workers
  (``--executor dask``). Wall time of the run and speedup = serial / parallel; for the cluster with and without
  its start-up (measured apart: from creating the cluster to the first task's answer).
* **overhead per cell**: 60 cells of a trivial problem (``dahlquist`` with ``rk4`` at steps 0.05 … 0.1: a solve of
  some microseconds) through the same three configurations: cells per second and milliseconds per cell.
* **dask-warm**: the same cluster again, right after its first run (a ``client.run`` of :func:`_warm_worker`
  counts the modules each worker holds). Each worker imports what a cell imports before its first cell
  (:func:`gear_harness.executors.warm_worker`), so *dask* pays that once per worker inside its run, and
  *dask-warm* not at all: the difference is the warm-up's share of a short run.
* **gc.freeze()**: each of the above with :data:`gear_harness.sandbox.FREEZE_BEFORE_FORK` on and off (the module
  attribute for this process; for the cluster's workers, which import the sandbox themselves, the environment
  variable :data:`gear_harness.sandbox.FREEZE_ENV`, set before the cluster starts and checked on the workers),
  and the bare cost of forking an empty child through :func:`gear_harness.sandbox.run_in_child`.

The configurations are interleaved (serial, pool, dask, serial, pool, dask, …; freeze on and off alternating
which comes first) so that a change of the machine's load falls on all of them; medians and the per-repeat
ratios are quoted. The machine is shared: its load average is recorded before and after each configuration.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gear_harness import sandbox  # noqa: E402
from gear_harness.runner import Matrix, RunOptions, run_matrix  # noqa: E402

OUT = ROOT / "results" / "benchmarks" / "executors.md"
TARGET = 1.7
JOBS = 2
CONFIGS = ("serial", "pool", "dask", "dask-warm")

#: the speedup matrix: the most expensive cells first (smallest h), so that the last cells in flight are short
SPEED_STEPS = (6e-4, 6.5e-4, 7e-4, 7.5e-4, 8e-4, 8.5e-4, 9e-4, 9.5e-4, 1e-3, 1.1e-3, 1.2e-3, 1.25e-3, 1.3e-3, 1.4e-3)
QUICK_SPEED_STEPS = (4e-3, 5e-3, 6e-3, 7e-3)
SPEED_OPTIONS = RunOptions(repeats=1, time_budget=60.0, time_limit=60.0)
#: the overhead matrix: trivial solves
TRIVIAL_CELLS = 60
QUICK_TRIVIAL_CELLS = 12
TRIVIAL_OPTIONS = RunOptions(repeats=1, time_budget=0.01, time_limit=10.0)
#: empty children forked to time the fork itself
FORKS = 40


def speed_matrix(quick: bool) -> Matrix:
    return Matrix(problems=["pendulum"], methods=["rk4"], rtols=(), steps=QUICK_SPEED_STEPS if quick else SPEED_STEPS)


def trivial_matrix(quick: bool) -> Matrix:
    n = QUICK_TRIVIAL_CELLS if quick else TRIVIAL_CELLS
    steps = tuple(round(0.05 + 0.05 * i / (n - 1), 6) for i in range(n))
    return Matrix(problems=["dahlquist"], methods=["rk4"], rtols=(), steps=steps)


def _loadavg() -> tuple[float, float, float]:
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


def _cpu_ticks() -> tuple[int, int]:
    """The machine's busy and total CPU ticks so far (all processes, all CPUs: /proc/stat), (0, 0) elsewhere."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    total = sum(fields[:8])  # guest time is counted in user already
    return total - idle, total


def _solve_seconds(frame) -> float:
    """The seconds the cells spent solving: the accuracy run, the warm-up and the timing runs (≈ the median
    timing run for the warm-up and each timing run)."""
    total = 0.0
    for _, row in frame.iterrows():
        accuracy = float(row.get("wall_accuracy") or 0.0)
        median = float(row.get("wall_median") or 0.0)
        repeats = int(row.get("repeats") or 0)
        total += accuracy + median * (repeats + 1)
    return total


def _timed_run(matrix: Matrix, options: RunOptions, folder: str, name: str, jobs: int, executor=None) -> dict:
    """One run on a fresh database: wall time, the cells' end times (from its start), their solve seconds."""
    db = Path(folder) / f"{name}.sqlite"
    ends: list[float] = []
    busy0, total0 = _cpu_ticks()
    started = time.perf_counter()
    frame = run_matrix(matrix, db=db, options=options, jobs=jobs, executor=executor, progress=False,
                       on_progress=lambda done, total: ends.append(time.perf_counter() - started))
    wall = time.perf_counter() - started
    busy1, total1 = _cpu_ticks()
    cpus_busy = (os.cpu_count() or 1) * (busy1 - busy0) / (total1 - total0) if total1 > total0 else float("nan")
    assert len(frame.attrs["ran"]) == len(matrix.cells()), "a cell was not run (resumed?)"
    bad = frame[frame["status"] != "ok"]
    assert bad.empty, bad[["setting", "status", "message"]].to_string()
    return {"wall": wall, "ends": ends, "solve": _solve_seconds(frame), "cells": len(frame), "cpus_busy": cpus_busy,
            "wall_median": dict(zip(frame["setting"], frame["wall_median"]))}


def _workers_freeze(client) -> list[bool]:
    def read() -> bool:
        from gear_harness import sandbox as worker_sandbox

        return bool(worker_sandbox.FREEZE_BEFORE_FORK)

    return sorted(client.run(read).values())


def _warm_worker() -> int:
    """The worker's number of modules after :func:`gear_harness.executors.warm_worker` (which the first run on
    the cluster has done already)."""
    from gear_harness.executors import warm_worker

    warm_worker()
    return len(sys.modules)


def run_config(config: str, freeze: bool, quick: bool, folder: str) -> list[dict]:
    """Both workloads through one configuration, with ``gc.freeze()`` before fork on or off. ``dask`` gives two
    results on the same cluster: ``dask`` (its first run, which pays each worker's warm-up) and then ``dask-warm``
    (a second run, the workers warm)."""
    sandbox.FREEZE_BEFORE_FORK = freeze
    os.environ[sandbox.FREEZE_ENV] = "1" if freeze else "0"
    out: dict = {"config": config, "freeze": freeze, "load_before": _loadavg()}
    tag = f"{config}-{'freeze' if freeze else 'nofreeze'}-{time.monotonic_ns()}"
    if config == "dask":
        from gear_harness.executors import dask_executor

        began = time.perf_counter()
        with dask_executor(None, JOBS) as executor:
            executor.submit(os.getpid).result()
            out["startup"] = time.perf_counter() - began
            out["workers_freeze"] = _workers_freeze(executor.client)
            out["speed"] = _timed_run(speed_matrix(quick), SPEED_OPTIONS, folder, f"speed-{tag}", JOBS, executor)
            out["trivial"] = _timed_run(trivial_matrix(quick), TRIVIAL_OPTIONS, folder, f"trivial-{tag}", JOBS,
                                        executor)
            out["load_after"] = _loadavg()
            warm = {"config": "dask-warm", "freeze": freeze, "load_before": _loadavg(), "startup": out["startup"],
                    "workers_freeze": out["workers_freeze"]}
            began = time.perf_counter()
            modules = executor.client.run(_warm_worker)
            warm["warmup"] = time.perf_counter() - began
            warm["modules"] = sorted(modules.values())
            warm["speed"] = _timed_run(speed_matrix(quick), SPEED_OPTIONS, folder, f"wspeed-{tag}", JOBS, executor)
            warm["trivial"] = _timed_run(trivial_matrix(quick), TRIVIAL_OPTIONS, folder, f"wtrivial-{tag}", JOBS,
                                         executor)
            warm["load_after"] = _loadavg()
            closing = time.perf_counter()
        out["shutdown"] = warm["shutdown"] = time.perf_counter() - closing
        return [out, warm]
    else:
        jobs = 1 if config == "serial" else JOBS
        out["speed"] = _timed_run(speed_matrix(quick), SPEED_OPTIONS, folder, f"speed-{tag}", jobs)
        out["trivial"] = _timed_run(trivial_matrix(quick), TRIVIAL_OPTIONS, folder, f"trivial-{tag}", jobs)
    out["load_after"] = _loadavg()
    return [out]


def _empty_child(conn) -> None:
    conn.send(None)
    conn.close()


def fork_cost(freeze: bool, n: int) -> float:
    """Median seconds of starting an empty child through :func:`gear_harness.sandbox.run_in_child` and getting its
    message."""
    sandbox.FREEZE_BEFORE_FORK = freeze
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        kind, _ = sandbox.run_in_child(_empty_child, (), 30.0)
        times.append(time.perf_counter() - t0)
        assert kind == "result"
    return statistics.median(times)


def greedy_makespan(durations: list[float], workers: int) -> float:
    """The wall time of cells of these durations handed out in this order to ``workers`` free workers."""
    free = [0.0] * workers
    for d in durations:
        i = free.index(min(free))
        free[i] += d
    return max(free)


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def _med(values) -> float:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def _fmt_load(load) -> str:
    return "/".join(f"{x:.2f}" for x in load)


def report(results: list[dict], forks: dict[bool, float], args, wall: float, loads: tuple) -> str:
    import dask
    import distributed

    from gear_harness.provenance import commit_sentence, provenance

    prov = provenance()
    quick = args.quick
    by = {(r["repeat"], r["freeze"], r["config"]): r for r in results}
    repeats = sorted({r["repeat"] for r in results})
    speed_cells = len(speed_matrix(quick).cells())
    trivial_cells = len(trivial_matrix(quick).cells())
    lines = [
        "# Executors: speedup with 2 workers and overhead per cell (issue 11, §4)",
        "",
        f"Written by `python benchmarks/executor_bench.py{' --quick' if quick else ''}"
        f"{f' --repeats {args.repeats}' if args.repeats != 3 else ''}` on {time.strftime('%Y-%m-%d %H:%M %Z')} "
        f"in {wall / 60:.1f} min. {commit_sentence(prov.get('git_commit'))}",
        "",
        f"Machine: {prov.get('cpu')}, {os.cpu_count()} CPUs, **shared with other work** (other sessions run tests and "
        f"benchmarks on it at the same time), load average (1/5/15 min) {_fmt_load(loads[0])} at the start and "
        f"{_fmt_load(loads[1])} at the end. Python {platform.python_version()}, dask {dask.__version__}, "
        f"distributed {distributed.__version__}.",
        "",
        f"Each configuration runs on a fresh temporary results database (nothing resumed); the configurations are "
        f"interleaved (serial, pool, dask, …) over {len(repeats)} repeat(s), each repeat with `gc.freeze()` before "
        "fork on and off (alternating which comes first). *serial*: `jobs=1`; *pool*: `jobs=2` (a thread pool, each "
        "thread waiting on its cell's forked child); *dask*: a `LocalCluster` of 2 single-threaded non-daemonic "
        "worker processes (`--executor dask --jobs 2`), a fresh cluster per repeat, whose workers each import what a "
        "cell imports before their first cell (`gear_harness.executors.warm_worker`), inside this run; *dask-warm*: "
        "a second run on the same cluster right after, its workers warm.",
        "",
    ]

    def speedups(freeze: bool, config: str, with_startup: bool = False) -> list[float]:
        out = []
        for k in repeats:
            s, p = by.get((k, freeze, "serial")), by.get((k, freeze, config))
            if s and p:
                start = p.get("startup", 0.0) + p.get("warmup", 0.0)
                parallel = p["speed"]["wall"] + (start if with_startup else 0.0)
                out.append(s["speed"]["wall"] / parallel)
        return out

    # verdicts first
    lines += ["## Verdict", ""]
    freeze_default = runner_default_freeze()
    for config, label in (("pool", "local pool"), ("dask", "LocalCluster")):
        ratios = speedups(freeze_default, config)
        median = _med(ratios)
        met = "met" if median >= TARGET else "not met"
        extra = ""
        if config == "dask":
            extra = f"; counting the cluster's start-up: {_med(speedups(freeze_default, config, True)):.2f}×"
        lines.append(f"* **{TARGET}× with the {label}: {met} on this machine** — median speedup "
                     f"{median:.2f}× (per repeat: {', '.join(f'{x:.2f}' for x in ratios)}), with `gc.freeze()` "
                     f"{'on' if freeze_default else 'off'} (the default){extra}.")
    serial_busy = [by[(k, f, "serial")]["speed"]["cpus_busy"] for k in repeats for f in (True, False)
                   if (k, f, "serial") in by]
    if serial_busy and _med(serial_busy) > 1.5:
        lines.append(f"* **Caution: the machine was busy.** While the serial runs ran, {_med(serial_busy):.2f} of "
                     f"{os.cpu_count()} CPUs were busy (median; per run: "
                     f"{', '.join(f'{x:.2f}' for x in serial_busy)}): other work held most of the second CPU, so a "
                     "parallel run had little free CPU to gain from, and its cells' solves ran slower (*solve Σ / "
                     "serial's* below). These verdicts are of this loaded machine, not of the executors alone.")
    quiet = min(((by[(k, f, "serial")]["speed"]["cpus_busy"], k, f) for k in repeats for f in (True, False)
                 if (k, f, "serial") in by), default=None)
    if quiet is not None and len(repeats) > 1:
        busy, k, f = quiet
        parts = []
        for config in ("pool", "dask", "dask-warm"):
            if (k, f, config) in by:
                ratio = by[(k, f, "serial")]["speed"]["wall"] / by[(k, f, config)]["speed"]["wall"]
                parts.append(f"{config} {ratio:.2f}×")
        lines.append(f"* The least loaded repeat (repeat {k + 1}, `gc.freeze()` {'on' if f else 'off'}, its serial run "
                     f"with {busy:.2f} CPUs busy): {', '.join(parts)} (without the cluster's start-up).")
    warm = _med(speedups(freeze_default, "dask-warm"))
    lines += [f"* (not a target: a second run on the same LocalCluster, its workers warm, *dask-warm*: median "
              f"{warm:.2f}× without start-up, {_med(speedups(freeze_default, 'dask-warm', True)):.2f}× with start-up "
              "and warm-up.)", ""]

    # speedup table
    lines += [
        "## Speedup: independent cells of 0.6–1.5 s",
        "",
        f"`pendulum` × `rk4` at {speed_cells} steps h = {', '.join(f'{h:g}' for h in speed_matrix(quick).steps)} "
        "(most expensive first); each cell an accuracy run, a warm-up and one timing run (`repeats=1`, "
        "`time_budget=60`: the same work whatever the load). *Run wall*: `run_matrix` from call to return (the "
        "cluster already started, so **without** its start-up); *start-up*: creating the `LocalCluster` and its "
        "client up to the first task's answer, measured apart; *speedup* = serial run wall / parallel run wall "
        "(dask: without start-up, then with it added). *Solve*: the cells' own solve seconds (accuracy + warm-up + "
        "timing runs) summed; *ideal*: the wall time of the serial run's per-cell times (its cells' end-to-end "
        "times, overhead included) handed out in order to 2 workers with nothing lost; *CPUs busy*: the machine's "
        f"busy CPU time during the run over its wall time (/proc/stat, every process, of {os.cpu_count()}): a serial "
        "run alone keeps about 1 busy, a parallel one about 2, and more than that means other work shared the CPUs.",
        "",
        "| gc.freeze | config | run wall [s] (median) | per repeat [s] | speedup (median) | per repeat | "
        "with start-up (median) | start-up [s] (dask-warm: + warm-up) | solve Σ [s] (median) | solve Σ / serial's | "
        "ideal [s] | CPUs busy, all processes (per repeat) | load before → after (1-min, per repeat) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for freeze in (True, False):
        serial_solve = _med([by[(k, freeze, "serial")]["speed"]["solve"] for k in repeats
                             if (k, freeze, "serial") in by])
        for config in CONFIGS:
            rows = [by[(k, freeze, config)] for k in repeats if (k, freeze, config) in by]
            walls = [r["speed"]["wall"] for r in rows]
            solve = _med([r["speed"]["solve"] for r in rows])
            ideal = []
            for k in repeats:
                s = by.get((k, freeze, "serial"))
                if s:
                    ends = s["speed"]["ends"]
                    durations = [b - a for a, b in zip([0.0] + ends[:-1], ends)]
                    ideal.append(greedy_makespan(durations, 1 if config == "serial" else JOBS))
            if config == "serial":
                ratio, per, with_start, startup = "1", "", "", ""
            else:
                ratios = speedups(freeze, config)
                ratio, per = f"{_med(ratios):.2f}×", ", ".join(f"{x:.2f}" for x in ratios)
                dask = config.startswith("dask")
                with_start = f"{_med(speedups(freeze, config, True)):.2f}×" if dask else ""
                startup = f"{_med([r['startup'] + r.get('warmup', 0.0) for r in rows]):.2f}" if dask else ""
            loads_text = "; ".join(f"{r['load_before'][0]:.2f}→{r['load_after'][0]:.2f}" for r in rows)
            busy_text = ", ".join(f"{r['speed']['cpus_busy']:.2f}" for r in rows)
            lines.append(
                f"| {'on' if freeze else 'off'} | {config} | {_med(walls):.2f} | "
                f"{', '.join(f'{w:.2f}' for w in walls)} "
                f"| {ratio} | {per} | {with_start} | {startup} | {solve:.2f} | {solve / serial_solve:.2f} | "
                f"{_med(ideal):.2f} | {busy_text} | {loads_text} |")
    lines.append("")

    # overhead table
    lines += [
        "## Overhead per cell: a trivial problem",
        "",
        f"{trivial_cells} cells of `dahlquist` (y' = −y on [0, 1]) × `rk4` at steps 0.05 … 0.1 (10–20 steps: a solve "
        "of microseconds), `repeats=1`, `time_budget=0.01`. Everything is overhead: forking the cell's child, "
        "building the problem, the accuracy run's metrics, sending the row, the claim and the commit in SQLite. "
        "*ms per cell* = run wall / cells (for 2 workers: the throughput's cost per cell, not one cell's latency); "
        "*ms of work per cell* = workers × run wall / cells. The dask runs exclude the cluster's start-up.",
        "",
        "| gc.freeze | config | cells/s (median) | ms per cell (median) | ms of work per cell | per repeat [cells/s] |",
        "|---|---|---|---|---|---|",
    ]
    for freeze in (True, False):
        for config in CONFIGS:
            rows = [by[(k, freeze, config)] for k in repeats if (k, freeze, config) in by]
            rates = [r["trivial"]["cells"] / r["trivial"]["wall"] for r in rows]
            ms = [1000 * r["trivial"]["wall"] / r["trivial"]["cells"] for r in rows]
            workers = 1 if config == "serial" else JOBS
            lines.append(f"| {'on' if freeze else 'off'} | {config} | {_med(rates):.1f} | {_med(ms):.1f} | "
                         f"{workers * _med(ms):.1f} | {', '.join(f'{x:.1f}' for x in rates)} |")
    lines += [
        "",
        f"The bare fork (`sandbox.run_in_child` with an empty child, from this benchmark's process, which has NumPy, "
        f"SciPy, pandas and dask.distributed loaded), median of {FORKS if not quick else 10}: "
        f"{1000 * forks[True]:.1f} ms with `gc.freeze()`, {1000 * forks[False]:.1f} ms without.",
        "",
    ]

    # dask details
    warm_rows = {(r["repeat"], r["freeze"]): r for r in results if r["config"] == "dask-warm"}
    lines += [
        "## The LocalCluster's start-up and shut-down",
        "",
        "Start-up: from creating the `LocalCluster` to the first task's answer; warm-up: the `client.run` before "
        "*dask-warm* (modules in each worker after it: already imported by the first run); shut-down: closing the "
        "client and the cluster.",
        "",
        "| repeat | gc.freeze | start-up [s] | warm-up [s] | worker modules after warm-up | shut-down [s] | "
        "workers' FREEZE_BEFORE_FORK |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in (r for r in results if r["config"] == "dask"):
        w = warm_rows.get((r["repeat"], r["freeze"]), {})
        lines.append(f"| {r['repeat'] + 1} | {'on' if r['freeze'] else 'off'} | {r['startup']:.2f} | "
                     f"{w.get('warmup', float('nan')):.2f} | {', '.join(str(x) for x in w.get('modules', []))} | "
                     f"{r['shutdown']:.2f} | {', '.join(str(x) for x in r['workers_freeze'])} |")
    lines.append("")

    # gc.freeze summary
    lines += ["## gc.freeze() before fork: on vs off (ratios of medians; > 1: faster with it)", ""]
    for config in CONFIGS:
        on = _med([by[(k, True, config)]["speed"]["wall"] for k in repeats if (k, True, config) in by])
        off = _med([by[(k, False, config)]["speed"]["wall"] for k in repeats if (k, False, config) in by])
        t_on = _med([by[(k, True, config)]["trivial"]["wall"] for k in repeats if (k, True, config) in by])
        t_off = _med([by[(k, False, config)]["trivial"]["wall"] for k in repeats if (k, False, config) in by])
        lines.append(f"* {config}: speedup matrix {off:.2f} s off / {on:.2f} s on = {off / on:.3f}; trivial cells "
                     f"{t_off:.2f} s off / {t_on:.2f} s on = {t_off / t_on:.3f}.")
    lines += [f"* bare fork: {1000 * forks[False]:.1f} ms off / {1000 * forks[True]:.1f} ms on = "
              f"{forks[False] / forks[True]:.3f}.", ""]
    return "\n".join(lines) + "\n"


def runner_default_freeze() -> bool:
    """What FREEZE_BEFORE_FORK is by default (without the environment variable)."""
    return os.environ.get("_EXECUTOR_BENCH_DEFAULT_FREEZE", "1") != "0"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: small matrices, one repeat")
    parser.add_argument("--repeats", type=int, default=None, help="interleaved repeats (default 3; --quick: 1)")
    parser.add_argument("--out", type=Path, default=OUT, help=f"the markdown written (default {OUT})")
    args = parser.parse_args(argv)
    args.repeats = args.repeats or (1 if args.quick else 3)
    given_env = os.environ.get(sandbox.FREEZE_ENV)
    os.environ["_EXECUTOR_BENCH_DEFAULT_FREEZE"] = "1" if sandbox.FREEZE_BEFORE_FORK else "0"
    load_start = _loadavg()
    started = time.perf_counter()
    results: list[dict] = []
    forks: dict[bool, float] = {}
    try:
        with tempfile.TemporaryDirectory(prefix="executor-bench-") as folder, \
                _cache(folder):
            # the rows' references are exact (no computed reference is resolved), and the methods are loaded once
            # here so that no configuration pays for the first import
            run_matrix(speed_matrix(True), db=Path(folder) / "warm.sqlite", options=TRIVIAL_OPTIONS, progress=False)
            for k in range(args.repeats):
                for freeze in ((True, False) if k % 2 == 0 else (False, True)):
                    for config in ("serial", "pool", "dask"):
                        for result in run_config(config, freeze, args.quick, folder):
                            result["repeat"] = k
                            results.append(result)
                            print(f"repeat {k + 1} freeze={'on' if freeze else 'off'} {result['config']}: "
                                  f"speed {result['speed']['wall']:.2f} s, trivial {result['trivial']['wall']:.2f} s"
                                  + (f", start-up {result['startup']:.2f} s" if "startup" in result else ""),
                                  file=sys.stderr, flush=True)
            gc.collect()
            n = 10 if args.quick else FORKS
            samples: dict[bool, list[float]] = {True: [], False: []}
            for freeze in (True, False, True, False):
                samples[freeze].append(fork_cost(freeze, n))
            forks = {freeze: statistics.median(values) for freeze, values in samples.items()}
    finally:
        sandbox.FREEZE_BEFORE_FORK = os.environ["_EXECUTOR_BENCH_DEFAULT_FREEZE"] == "1"
        if given_env is None:
            os.environ.pop(sandbox.FREEZE_ENV, None)
        else:
            os.environ[sandbox.FREEZE_ENV] = given_env
    wall = time.perf_counter() - started
    text = report(results, forks, args, wall, (load_start, _loadavg()))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(text)
    print(f"wrote {args.out} ({wall:.0f} s)", file=sys.stderr)
    return 0


@contextlib.contextmanager
def _cache(folder: str):
    """The references' cache in the temporary folder (none is computed: the problems' references are exact)."""
    from gear_harness import references

    before = os.environ.get(references.CACHE_ENV)
    os.environ[references.CACHE_ENV] = str(Path(folder) / "cache")
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(references.CACHE_ENV, None)
        else:
            os.environ[references.CACHE_ENV] = before


if __name__ == "__main__":
    sys.exit(main())

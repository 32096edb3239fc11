"""Issue 18, item 5: the time the harness adds to each backend's solve -> results/benchmarks/overhead.md.

Usage::

    python benchmarks/overhead_bench.py               # 21 interleaved rounds (about 10 minutes on 2 busy cores)
    python benchmarks/overhead_bench.py --rounds 41   # more rounds
    python benchmarks/overhead_bench.py --quick       # a smoke run: 3 rounds, nothing written

What is measured (reported, not asserted). Each backend solves a problem three ways, with the same problem
functions (the registered problem's own ``rhs`` and ``jac``), tolerances, span and step limit:

* **bare**: the backend called directly, as a user of it would: scikits.odes' ``ode('cvode', …)`` with an
  in-place right-hand side (``ydot[:] = rhs(t, y)``) and Jacobian, ``scipy.integrate.solve_ivp`` with the
  method's SciPy name, and :class:`~gear_harness.methods.gear.GearBDF` through ``solve_ivp``;
* **solve**: the registered method's ``solve(problem, Request(rtol, atol))``: what the runner times in an
  isolated cell (it times the problem itself there, not the counted one);
* **counted**: the same on the problem instrumented by :func:`gear_harness.instrument.instrument`, counting
  every call and checking the cell's deadline: the accuracy run, and what the runner times when a cell is not
  isolated.

The three run round-robin (the order rotates each round, so none always runs first), each with the BLAS and
OpenMP pools at one thread (``threadpoolctl``), after a ``gc.collect()`` and with the garbage collector off, as
the runner times; one warm-up round first. Reported per backend and problem: the median wall time of each
way, and the median and interquartile range over the rounds of the ratios solve / bare and counted / bare
(each ratio from one round, so a change of the machine's load falls on both of its terms), and the median
ratios of CPU time (``time.process_time``), which move less with the load of a shared machine. Target (issue
18): harness / bare ≤ :data:`TARGET` for every backend, judged on the wall times. Both ways must do the same
work: the steps and right-hand side calls of each are counted in an untimed solve and shown side by side.

The problems: ``vdpolm`` (van der Pol, μ = 1000, unscaled, on [0, 2000]) and ``rober`` (on [0, 1e11]), at
rtol :data:`RTOL` with each problem's suggested atol. The explicit RK45 is not run on them (they are stiff:
millions of steps); it is run on ``pendulum`` instead, where the harness's cost per call weighs most (a cheap
step does little besides calling the right-hand side).
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from threadpoolctl import threadpool_limits

try:
    from scikits.odes import ode as scikits_ode
except ImportError:  # the CVODE pairs cannot run; main() says so
    scikits_ode = None

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gear_harness.core import Problem, Request, Status  # noqa: E402
from gear_harness.instrument import CallCounter, instrument  # noqa: E402
from gear_harness.methods.gear import GearBDF  # noqa: E402
from gear_harness.provenance import commit_sentence, provenance  # noqa: E402
from gear_harness.registry import get_method, get_problem  # noqa: E402

OUT = ROOT / "results" / "benchmarks" / "overhead.md"
#: the issue's target for harness / bare
TARGET = 1.15
RTOL = 1e-6
#: the step limit the runner passes (RunOptions.max_steps), passed to the bare calls too
MAX_STEPS = 1_000_000
#: the time limit of the counted solves' deadline (never reached: it only arms the clock checks)
TIME_LIMIT = 600.0
ROUNDS = 21
QUICK_ROUNDS = 3
WAYS = ("bare", "solve", "counted")


@dataclass(frozen=True)
class Work:
    """What a solve did: its accepted steps and its right-hand side calls as the backend counts them."""

    nsteps: int
    nfev: int


def cvode_bare(problem: Problem, atol, lmm: str) -> Work:
    """scikits.odes called directly, with the options the harness's wrapper gives (``methods/cvode.py``)."""
    rhs, jac = problem.rhs, problem.jac

    def rhs_inplace(t, y, ydot):
        ydot[:] = rhs(t, y)
        return 0

    def jacfn(t, y, fy, J):
        J[:, :] = jac(t, y)
        return 0

    options = dict(lmm_type=lmm, rtol=RTOL, atol=atol, max_steps=MAX_STEPS, old_api=False,
                   err_handler=lambda *args: None)
    if lmm == "ADAMS":
        options["nonlinsolver"] = "fixedpoint"
    elif jac is not None:
        options["jacfn"] = jacfn
    solver = scikits_ode("cvode", rhs_inplace, **options)
    out = solver.solve(np.array(problem.t_span), np.array(problem.y0))
    if out.flag < 0:
        raise RuntimeError(f"bare CVODE failed on {problem.name}: {out.message}")
    info = solver.get_info()
    return Work(nsteps=int(info["NumSteps"]), nfev=int(info["NumRhsEvals"]))


def solve_ivp_bare(problem: Problem, atol, method) -> Work:
    """``solve_ivp`` called directly with ``method`` (a SciPy name or an OdeSolver class) and, for an implicit
    method, the problem's Jacobian."""
    jac = {} if method == "RK45" else {"jac": problem.jac}
    sol = solve_ivp(problem.rhs, problem.t_span, np.array(problem.y0), method=method, rtol=RTOL, atol=atol, **jac)
    if sol.status != 0:
        raise RuntimeError(f"bare solve_ivp({method}) failed on {problem.name}: {sol.message}")
    return Work(nsteps=sol.t.size - 1, nfev=int(sol.nfev))


@dataclass(frozen=True)
class Pair:
    """A registered method and the bare call of its backend (``bare(problem, atol)``) on ``problem``."""

    method: str
    problem: str
    backend: str
    bare: Callable[[Problem, object], Work]


def _cvode(lmm: str) -> Callable[[Problem, object], Work]:
    return lambda problem, atol: cvode_bare(problem, atol, lmm)


def _ivp(method) -> Callable[[Problem, object], Work]:
    return lambda problem, atol: solve_ivp_bare(problem, atol, method)


PAIRS = tuple(
    Pair(method, problem, backend, bare)
    for problem in ("vdpolm", "rober")
    for method, backend, bare in (
        ("cvode-bdf", "scikits.odes `ode('cvode', …)`, BDF", _cvode("BDF")),
        ("scipy-bdf", "`solve_ivp(method='BDF')`", _ivp("BDF")),
        ("scipy-lsoda", "`solve_ivp(method='LSODA')`", _ivp("LSODA")),
        ("scipy-radau", "`solve_ivp(method='Radau')`", _ivp("Radau")),
        ("gear", "`solve_ivp(method=GearBDF)`", _ivp(GearBDF)),
    )
) + (
    Pair("cvode-adams", "pendulum", "scikits.odes `ode('cvode', …)`, Adams", _cvode("ADAMS")),
    Pair("scipy-rk45", "pendulum", "`solve_ivp(method='RK45')`", _ivp("RK45")),
)


@dataclass(frozen=True)
class Ways:
    """The three ways of one pair as callables of no argument, and the work each did (untimed solves)."""

    run: dict[str, Callable[[], object]]
    work: dict[str, Work]
    counted_nfev: int


def ways_of(pair: Pair) -> Ways:
    problem = get_problem(pair.problem)
    method = get_method(pair.method)
    atol = problem.suggested_atol(RTOL)
    request = Request(rtol=RTOL, atol=atol, max_steps=MAX_STEPS)
    counter = CallCounter()
    counted = instrument(problem, counter)

    def harness(target: Problem) -> Work:
        solution = method.solve(target, request)
        if solution.status is not Status.OK:
            raise RuntimeError(f"{pair.method} failed on {pair.problem}: {solution.message}")
        return Work(nsteps=solution.counters.nsteps, nfev=solution.counters.nfev_backend)

    def counted_solve() -> Work:
        counter.reset(deadline=time.perf_counter() + TIME_LIMIT)  # as the runner arms it before each solve
        return harness(counted)

    run = {"bare": lambda: pair.bare(problem, atol), "solve": lambda: harness(problem), "counted": counted_solve}
    work = {way: fn() for way, fn in run.items()}
    return Ways(run=run, work=work, counted_nfev=counter.nfev)


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """The wall and CPU time of ``fn()``, after a collection and with the garbage collector off (as the runner
    times)."""
    gc.collect()
    gc.disable()
    try:
        cpu, wall = time.process_time(), time.perf_counter()
        fn()
        return time.perf_counter() - wall, time.process_time() - cpu
    finally:
        gc.enable()


def measure(pairs: tuple[Pair, ...], rounds: int) -> list[dict]:
    """Per pair, the wall and CPU times of each way over ``rounds`` round-robin rounds (after one warm-up)."""
    results = []
    for pair in pairs:
        ways = ways_of(pair)
        walls: dict[str, list[float]] = {way: [] for way in WAYS}
        cpus: dict[str, list[float]] = {way: [] for way in WAYS}
        for index in range(rounds + 1):
            order = WAYS[index % len(WAYS):] + WAYS[: index % len(WAYS)]
            for way in order:
                wall, cpu = timed(ways.run[way])
                if index:  # round 0 warms up
                    walls[way].append(wall)
                    cpus[way].append(cpu)
        results.append({"pair": pair, "walls": walls, "cpus": cpus, "work": ways.work,
                        "counted_nfev": ways.counted_nfev})
        ratio = statistics.median(np.divide(walls["counted"], walls["bare"]))
        print(f"{pair.method:12s} {pair.problem:9s} bare {1e3 * statistics.median(walls['bare']):8.2f} ms  "
              f"counted/bare {ratio:.3f}", flush=True)
    return results


def quartiles(values) -> tuple[float, float, float]:
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return float(q1), float(median), float(q3)


def report(results: list[dict], command: str, rounds: int, wall: float, loads: tuple) -> str:
    prov = provenance()
    lines = [
        "# The harness's overhead per solve, against each backend called bare (issue 18, item 5)",
        "",
        f"Written by `{command}` on {time.strftime('%Y-%m-%d %H:%M %Z')} in {wall / 60:.1f} min. "
        f"{commit_sentence(prov.get('git_commit'))}",
        "",
        f"Machine: {prov.get('cpu')}, {prov.get('cores')} CPUs, **shared with other work**; load average (1 min) "
        f"{loads[0]:.2f} at the start and {loads[1]:.2f} at the end. Python {prov.get('python')}, NumPy "
        f"{prov.get('numpy')}, SciPy {prov.get('scipy')}, scikits.odes {prov.get('scikits_odes')}, SUNDIALS "
        f"{prov.get('sundials')}; BLAS and OpenMP pools at one thread.",
        "",
        f"rtol {RTOL:g}, each problem's suggested atol, max_steps {MAX_STEPS}. *bare*: the backend called "
        "directly; *solve*: the registered method's `solve(problem, Request(rtol, atol))`, what the runner times "
        "in an isolated cell; *counted*: the same on the instrumented problem (every call counted, the deadline "
        "checked), the accuracy run and a non-isolated cell's timing. The three ways run round-robin, "
        f"{rounds} rounds after a warm-up, the order rotating; each ratio is taken within a round, and its median "
        "and interquartile range over the rounds are shown. Work: accepted steps / right-hand side calls as the "
        "backend counts them, bare and through the harness (the harness's own count of rhs calls, *counted*, "
        "includes the calls a backend does not count: scikits.odes' check call, a difference-quotient Jacobian's). "
        "The target is judged on the wall-time ratios; the CPU-time ratios (`time.process_time`, medians over the "
        "rounds) are shown beside them because on a shared machine they move less with the load.",
        "",
        f"Target: harness / bare ≤ {TARGET} for every backend.",
        "",
        "| backend (bare) | method | problem | bare [ms] | solve [ms] | counted [ms] | solve / bare (IQR) | "
        "counted / bare (IQR) | CPU: solve / bare, counted / bare | steps bare / harness | rhs calls bare / harness / "
        "counted | target |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|:--|",
    ]
    verdicts = []
    for result in results:
        pair, walls, work = result["pair"], result["walls"], result["work"]
        medians = {way: 1e3 * statistics.median(walls[way]) for way in WAYS}
        ratios = {way: quartiles(np.divide(walls[way], walls["bare"])) for way in ("solve", "counted")}
        cpu_ratios = [statistics.median(np.divide(result["cpus"][way], result["cpus"]["bare"]))
                      for way in ("solve", "counted")]
        met = max(ratios["solve"][1], ratios["counted"][1]) <= TARGET
        verdicts.append(met)
        same = work["bare"] == work["solve"] == work["counted"]
        cells = [
            pair.backend, f"`{pair.method}`", pair.problem,
            *(f"{medians[way]:.2f}" for way in WAYS),
            *(f"{r[1]:.3f} ({r[0]:.3f}–{r[2]:.3f})" for r in ratios.values()),
            ", ".join(f"{r:.3f}" for r in cpu_ratios),
            f"{work['bare'].nsteps} / {work['counted'].nsteps}",
            f"{work['bare'].nfev} / {work['counted'].nfev} / {result['counted_nfev']}" + ("" if same else " (differ)"),
            "met" if met else "**not met**",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        f"**Target {'met' if all(verdicts) else 'not met'}**: {sum(verdicts)} of {len(verdicts)} backend × problem "
        f"pairs have both median ratios ≤ {TARGET}.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=ROUNDS, help=f"interleaved rounds per pair ({ROUNDS})")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_ROUNDS} rounds, the report not written")
    args = parser.parse_args(argv)
    if scikits_ode is None:
        parser.error("scikits.odes is not importable: the CVODE pairs cannot run (see methods/cvode.py)")
    rounds = QUICK_ROUNDS if args.quick else args.rounds
    command = "python benchmarks/overhead_bench.py" + (" --quick" if args.quick else
                                                        f" --rounds {rounds}" if rounds != ROUNDS else "")
    start_load = os.getloadavg()[0]
    started = time.perf_counter()
    with threadpool_limits(1):
        results = measure(PAIRS, rounds)
    text = report(results, command, rounds, time.perf_counter() - started, (start_load, os.getloadavg()[0]))
    if args.quick:
        print(text)
    else:
        OUT.write_text(text)
        print(f"wrote {OUT.relative_to(ROOT)} (Python {platform.python_version()})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

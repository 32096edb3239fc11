"""Binding fidelity: ``cvode-bdf`` through scikits.odes must be CVODE itself, to the last bit.

A small C program (``tests/cvode_driver/cvode_driver.c``) drives the same libsundials directly, with the
options the binding sets. It is compiled here with the system compiler; where no compiler or no SUNDIALS
headers exist the tests are skipped with the reason, except in CI (CI=true), where that is a failure.

This is the test that would have caught scikits.odes 2.7.0's ``ctypedef float sunrealtype``: with it, every
Jacobian entry and scalar tolerance reached CVODE rounded to float32, and E5's final state was off by a factor
of up to 1e8 against the C driver (issue 7). It guards every future upgrade of either side.

Compared: the state at every output time bit for bit (both sides do the same arithmetic in the same order;
the driver is compiled without fused multiply-adds and calls libm's pow as NumPy does), the last CVode flag,
and the counters nsteps, nfe, nlu, netf exactly; the harness's own count of right-hand side calls is CVODE's
nfe plus the difference-quotient calls (nfeLS) plus the binding's one check call before solving.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sysconfig
from pathlib import Path

import numpy as np
import pytest
from conftest import IN_CI, method_or_skip

from gear_harness.core import Request
from gear_harness.instrument import CallCounter, instrument
from gear_harness.metrics import trajectory_grid
from gear_harness.registry import get_problem

DRIVER_SOURCE = Path(__file__).parent / "cvode_driver" / "cvode_driver.c"
SUNDIALS_HEADER = Path(os.environ.get("SUNDIALS_HEADER", "/usr/include/cvode/cvode.h"))
LIBRARIES = ["-lsundials_cvode", "-lsundials_nvecserial", "-lsundials_sunmatrixdense", "-lsundials_sunlinsoldense",
             "-lm"]
MAX_STEPS = 500_000
#: (problem, rtol): E5 with its scalar atol (the path that rounded), ROBER with its per-component atol
CASES = [("e5", 1e-6), ("e5", 1e-9), ("rober", 1e-6), ("rober", 1e-9)]


def _unavailable(reason: str):
    if IN_CI:
        pytest.fail(f"the CVODE fidelity test must run in CI: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def driver(tmp_path_factory) -> Path:
    compiler = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    compiler = compiler.split()[0]
    if shutil.which(compiler) is None:
        _unavailable(f"no C compiler ({compiler!r}) to build the CVODE driver")
    if not SUNDIALS_HEADER.is_file():
        _unavailable(f"no SUNDIALS headers ({SUNDIALS_HEADER}): install libsundials-dev")
    binary = tmp_path_factory.mktemp("cvode-driver") / "cvode_driver"
    # rounding as Python's: -ffp-contract=off, no fused multiply-adds; -fno-builtin, so that pow(y, 2.0)
    # calls libm's pow as NumPy's y**2 does, instead of being folded to y*y (they differ in the last bit)
    command = [compiler, "-O2", "-ffp-contract=off", "-fno-builtin", "-o", str(binary), str(DRIVER_SOURCE), *LIBRARIES]
    built = subprocess.run(command, capture_output=True, text=True)
    if built.returncode != 0:
        _unavailable(f"the CVODE driver does not build: {' '.join(command)}\n{built.stderr}")
    return binary


@dataclasses.dataclass(frozen=True)
class DriverRun:
    t: np.ndarray
    y: np.ndarray
    flag: int
    nsteps: int
    nfe: int
    nlu: int
    netf: int
    nje: int
    nfels: int


def run_driver(binary: Path, problem: str, rtol: float, atol, use_jac: bool, times: np.ndarray) -> DriverRun:
    atol_arg = ",".join(f"{a:.17g}" for a in np.atleast_1d(atol)) if np.ndim(atol) else f"{atol:.17g}"
    args = [str(binary), problem, f"{rtol:.17g}", atol_arg, "1" if use_jac else "0", str(MAX_STEPS)]
    done = subprocess.run(args, input="\n".join(f"{t:.17g}" for t in times), capture_output=True, text=True,
                          check=True, timeout=120)
    rows, flag, stats = [], None, None
    for line in done.stdout.splitlines():
        word, *numbers = line.split()
        if word == "out":
            rows.append([float(v) for v in numbers])
        elif word == "flag":
            flag = int(numbers[0])
        elif word == "stats":
            stats = [int(v) for v in numbers]
    table = np.array(rows) if rows else np.empty((0, 1))  # no row: CVODE failed before the first output time
    return DriverRun(table[:, 0], table[:, 1:], flag, *stats)


def run_binding(name: str, rtol: float, use_jac: bool):
    method = method_or_skip("cvode-bdf")
    problem = get_problem(name)
    if not use_jac:
        problem = dataclasses.replace(problem, jac=None)
    atol = problem.suggested_atol(rtol)
    counter = CallCounter()
    grid = trajectory_grid(problem)
    request = Request(rtol=rtol, atol=atol, t_eval=grid, max_steps=MAX_STEPS)
    return problem, atol, grid, method.solve(instrument(problem, counter), request), counter


@pytest.mark.parametrize("use_jac", [True, False], ids=["analytic-jacobian", "difference-quotients"])
@pytest.mark.parametrize(("name", "rtol"), CASES, ids=[f"{n}-{r:g}" for n, r in CASES])
def test_binding_reproduces_the_c_driver(driver, name, rtol, use_jac):
    problem, atol, grid, solution, counter = run_binding(name, rtol, use_jac)
    direct = run_driver(driver, name, rtol, atol, use_jac, grid)
    assert direct.flag == 0, f"the C driver failed (flag {direct.flag}) on {name} at rtol {rtol}"
    assert solution.status == "ok", solution.message
    c = solution.counters
    assert (c.nsteps, c.nfev_backend, c.nlu, c.nreject) == (direct.nsteps, direct.nfe, direct.nlu, direct.netf)
    assert counter.nfev == direct.nfe + direct.nfels + 1  # + the binding's check call before solving
    if use_jac:
        assert counter.njev == direct.nje + 1  # + the binding's check call of the Jacobian
    np.testing.assert_array_equal(direct.t, grid[1:])
    np.testing.assert_array_equal(solution.y_eval[1:], direct.y)  # bit for bit
    np.testing.assert_array_equal(solution.y_final, direct.y[-1])


def test_the_comparison_sees_a_float32_rounding(driver):
    """The comparison is sharp enough to catch the old bug: two runs of the driver itself whose tolerances
    differ only by a rounding to float32 (what the unpatched binding did) differ in their counters or state."""
    problem = get_problem("e5")
    grid = trajectory_grid(problem)
    rtol = 1e-6
    exact = run_driver(driver, "e5", rtol, problem.suggested_atol(rtol), True, grid)
    rounded = run_driver(driver, "e5", float(np.float32(rtol)), float(np.float32(problem.suggested_atol(rtol))),
                         True, grid)
    assert (exact.nsteps, exact.nfe) != (rounded.nsteps, rounded.nfe) or not np.array_equal(exact.y, rounded.y)


def test_binding_fails_where_cvode_fails(driver):
    """OREGO at rtol 1e-4 with a single output time: CVODE itself gives up (flag -3, repeated error-test
    failures), and the binding reports that failure with CVODE's own counters, not a made-up success."""
    method = method_or_skip("cvode-bdf")
    problem = get_problem("orego")
    rtol = 1e-4
    atol = problem.suggested_atol(rtol)
    solution = method.solve(problem, Request(rtol=rtol, atol=atol, max_steps=MAX_STEPS))
    direct = run_driver(driver, "orego", rtol, atol, True, np.array([problem.t0, problem.t_end]))
    assert direct.flag == -3
    assert solution.status == "failed" and "flag -3" in solution.message
    c = solution.counters
    assert (c.nsteps, c.nfev_backend, c.nlu, c.nreject) == (direct.nsteps, direct.nfe, direct.nlu, direct.netf)

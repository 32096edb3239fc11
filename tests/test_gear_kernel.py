"""The two kernels of the handwritten Gear method take the same steps.

The compiled step loop (methods/gear_kernel.pyx) is the Python one (methods/gear.py) in C, operation for operation;
here both run side by side, cell by cell, on the stiff test set, the pendulum (BDF and Adams), the gear pair and
the sparse Brusselator, and must agree step for step: the same accepted steps (t, h, order after each), the same
rejected attempts, counters and final state, bit for bit (the issue's bound is 1e-13 relative; the loops do the
same floating-point operations in the same order, so any difference is a bug). Then what the compiled kernel
adds at its edges: how it is chosen, what it refuses, what it says when it is missing or stale, its fingerprint.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gear_harness.methods import gear as gear_module
from gear_harness.methods.gear import GearAdams, GearBDF, compiled_kernel_status, kernel_identity
from gear_harness.registry import get_method, get_problem

COMPILED = compiled_kernel_status() is None
needs_compiled = pytest.mark.skipif(not COMPILED, reason=f"compiled kernel unavailable: {compiled_kernel_status()}")

#: (problem, rtol) cells the kernels are compared on: the stiff set, the pendulum, the gear pair of eq. 9
CELLS = [(name, rtol) for name in ("vdpol", "rober", "hires", "orego", "e5", "pollu", "pendulum", "gear-pair")
         for rtol in (1e-4, 1e-7)]
#: a step-by-step run stops here (every cell above takes fewer steps; the Python kernel is the slow side)
MAX_STEPS = 20_000


def run(solver_class, problem, rtol, kernel, *, use_jac=True, **options):
    """Every step of one solve: the solver and, after each step, (t, h, order, nsteps, nreject)."""
    y0 = np.array(problem.y0, dtype=float)
    jac = problem.jac if use_jac and solver_class is GearBDF else None
    solver = solver_class(problem.rhs, problem.t0, y0, problem.t_end, rtol=rtol, atol=problem.suggested_atol(rtol),
                          jac=jac, kernel=kernel, **options)
    assert solver.kernel == kernel, solver.kernel_note
    trace = []
    message = None
    while solver.status == "running" and len(trace) < MAX_STEPS:
        message = solver.step()
        trace.append((solver.t, solver.h, solver.order, solver.nsteps, solver.nreject))
    return solver, trace, message


def assert_same_steps(a, b):
    (sa, ta, ma), (sb, tb, mb) = a, b
    assert len(ta) == len(tb)
    first = next((i for i, (x, y) in enumerate(zip(ta, tb)) if x != y), None)
    assert first is None, f"the kernels part at step {first}: python {ta[first]}, compiled {tb[first]}"
    assert (sa.status, ma) == (sb.status, mb)
    assert (sa.nfev, sa.njev, sa.nlu, sa.nsteps, sa.nreject) == (sb.nfev, sb.njev, sb.nlu, sb.nsteps, sb.nreject)
    np.testing.assert_array_equal(sa.y, sb.y)  # bit for bit: the same operations in the same order
    np.testing.assert_array_equal(sa.zn[: sa.order + 1], sb.zn[: sb.order + 1])
    state_a, state_b = sa.kernel_state(), sb.kernel_state()
    np.testing.assert_array_equal(state_a.pop("acor"), state_b.pop("acor"))
    saved_a, saved_b = state_a.pop("acor_saved"), state_b.pop("acor_saved")
    assert (saved_a is None) == (saved_b is None)
    if saved_a is not None:
        np.testing.assert_array_equal(saved_a, saved_b)
    assert state_a == state_b


@needs_compiled
@pytest.mark.parametrize(("name", "rtol"), CELLS)
def test_the_kernels_take_the_same_steps_with_bdf(name, rtol):
    problem = get_problem(name)
    python = run(GearBDF, problem, rtol, "python")
    compiled = run(GearBDF, problem, rtol, "compiled")
    assert python[0].status == "finished"
    assert_same_steps(python, compiled)


@needs_compiled
@pytest.mark.parametrize("rtol", [1e-3, 1e-6, 1e-10])
def test_the_kernels_take_the_same_steps_with_adams(rtol):
    problem = get_problem("pendulum")
    python = run(GearAdams, problem, rtol, "python")
    compiled = run(GearAdams, problem, rtol, "compiled")
    assert python[0].status == "finished" and python[0].nsteps > 50
    assert_same_steps(python, compiled)


@needs_compiled
@pytest.mark.parametrize("options", [
    {"use_jac": False},                     # finite differences (dense)
    {"max_order": 2},
    {"max_step": 0.5},
    {"first_step": 1e-3},
])
def test_the_kernels_agree_under_each_option(options):
    problem = get_problem("vdpol")
    python = run(GearBDF, problem, 1e-5, "python", **options)
    compiled = run(GearBDF, problem, 1e-5, "compiled", **options)
    assert_same_steps(python, compiled)


@needs_compiled
def test_the_kernels_agree_on_a_sparse_jacobian_and_on_differences_over_its_pattern():
    problem = get_problem("brusselator-2d", N=8)
    python = run(GearBDF, problem, 1e-5, "python")
    compiled = run(GearBDF, problem, 1e-5, "compiled")
    assert python[0].linsys.sparse
    assert_same_steps(python, compiled)
    # no Jacobian: differences grouped on the sparsity pattern
    pattern = problem.jac_sparsity
    y0 = np.array(problem.y0)
    runs = []
    for kernel in ("python", "compiled"):
        solver = GearBDF(problem.rhs, problem.t0, y0, problem.t_end, rtol=1e-5, atol=1e-8, jac_sparsity=pattern,
                         kernel=kernel)
        while solver.status == "running":
            solver.step()
        runs.append(solver)
    assert runs[0].nsteps == runs[1].nsteps and runs[0].njev == runs[1].njev > 0
    np.testing.assert_array_equal(runs[0].y, runs[1].y)


@needs_compiled
@pytest.mark.parametrize("t_span", [(5.0, 9.0), (5.0, 1.0)])
def test_the_kernels_agree_backwards_and_on_solve_ivp_outputs(t_span):
    """SciPy's rational problem both ways through solve_ivp, dense output and events included."""
    def fun(t, y):
        return [y[1] / t, y[1] * (y[0] + 2 * y[1] - 1) / (t * (y[0] - 1))]

    def event(t, y):
        return y[0] - y[1] ** 0.7

    results = []
    for kernel in ("python", "compiled"):
        class Solver(GearBDF):
            def __init__(self, *args, _kernel=kernel, **kwargs):
                super().__init__(*args, kernel=_kernel, **kwargs)

        results.append(solve_ivp(fun, t_span, [1 / 3, 2 / 9], method=Solver, rtol=1e-6, atol=1e-9,
                                 dense_output=True, events=event))
    a, b = results
    assert a.status == b.status == 0
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.y, b.y)
    tc = np.linspace(*t_span, 17)
    np.testing.assert_array_equal(a.sol(tc), b.sol(tc))
    np.testing.assert_array_equal(a.t_events[0], b.t_events[0])


@needs_compiled
@pytest.mark.parametrize("failure", ["nan_after_1", "error_test", "singular"])
def test_the_kernels_fail_alike(failure):
    """The failure paths: f not finite past t = 1, an error test that cannot pass (a finite-time blow-up), and a
    singular iteration matrix (a Jacobian that makes I − gamma J singular at the first gamma)."""
    if failure == "nan_after_1":
        def fun(t, y):
            return -y if t < 1.0 else np.full_like(y, np.nan)
        jac, y0, span = None, [1.0, 2.0], (0.0, 2.0)
    elif failure == "error_test":
        def fun(t, y):
            return y ** 2
        jac, y0, span = None, [1.0], (0.0, 2.0)
    else:
        def fun(t, y):
            return -y

        def jac(t, y):
            return np.full((2, 2), np.inf)
        y0, span = [1.0, 2.0], (0.0, 1.0)
    outcomes = []
    for kernel in ("python", "compiled"):
        solver = GearBDF(fun, span[0], np.array(y0), span[1], rtol=1e-6, atol=1e-9, jac=jac, kernel=kernel)
        message = None
        while solver.status == "running":
            message = solver.step()
        outcomes.append((solver.status, message, solver.t, solver.nsteps, solver.nreject, solver.nfev, solver.nlu))
    assert outcomes[0] == outcomes[1]
    assert outcomes[0][0] == "failed" and outcomes[0][1]


# -- what the compiled kernel adds at its edges ----------------------------------------------------------


def test_ci_builds_the_compiled_kernel():
    if os.environ.get("CI") != "true":
        pytest.skip("only CI insists on the compiled kernel (a developer's checkout may lack a compiler)")
    assert compiled_kernel_status() is None


def test_a_bad_kernel_name_is_named_with_the_allowed_ones():
    with pytest.raises(ValueError, match=r"kernel must be one of auto, compiled, python; got 'fast'"):
        GearBDF(lambda t, y: -y, 0.0, [1.0], 1.0, kernel="fast")
    with pytest.raises(ValueError, match="kernel must be one of"):
        gear_module.GearMethod("x", GearBDF, gear_module.GEAR_CAPABILITIES, "x", kernel="C")


@needs_compiled
def test_auto_runs_the_compiled_kernel_on_real_states_and_python_on_complex_ones():
    assert GearBDF(lambda t, y: -y, 0.0, [1.0], 1.0).kernel == "compiled"
    solver = GearBDF(lambda t, y: -1j * y, 0.0, np.array([1.0 + 0j]), 1.0)
    assert solver.kernel == "python" and "complex" in solver.kernel_note
    with pytest.raises(ValueError, match="kernel='compiled' cannot run here: .*complex"):
        GearBDF(lambda t, y: -1j * y, 0.0, np.array([1.0 + 0j]), 1.0, kernel="compiled")


@needs_compiled
def test_the_compiled_kernel_names_a_right_hand_side_of_the_wrong_shape():
    armed = []
    solver = GearBDF(lambda t, y: np.zeros((2, 1)) if armed else np.zeros(2), 0.0, [1.0, 1.0], 1.0,
                     jac=np.zeros((2, 2)), kernel="compiled")
    armed.append(True)
    with pytest.raises(ValueError, match=r"right-hand side returned an array of shape \(2, 1\); expected \(2,\)"):
        solver.step()


@needs_compiled
def test_an_exception_of_the_right_hand_side_passes_through_the_compiled_loop():
    class Boom(RuntimeError):
        pass

    armed = []

    def fun(t, y):
        if armed:
            raise Boom("from the user's rhs")
        return -y

    solver = GearBDF(fun, 0.0, [1.0], 1.0, kernel="compiled")
    armed.append(True)
    with pytest.raises(Boom, match="from the user's rhs"):
        solver.step()


@needs_compiled
def test_a_stale_or_missing_build_is_refused_and_said(monkeypatch, tmp_path):
    """A build older than gear_kernel.pyx is not trusted: gear runs the Python kernel, its description says why,
    its fingerprint changes (rows of the two kernels never mix), and kernel='compiled' is refused."""
    fingerprint = get_method("gear").fingerprint
    changed = tmp_path / "gear_kernel.pyx"
    changed.write_text(gear_module.KERNEL_SOURCE.read_text() + "\n# edited\n")
    monkeypatch.setattr(gear_module, "KERNEL_SOURCE", changed)
    gear_module._kernel_source_sha256.cache_clear()
    gear_module._compiled_kernel.cache_clear()
    try:
        status = compiled_kernel_status()
        assert status is not None and "stale" in status and "make venv" in status
        assert kernel_identity() == "python"
        method = get_method("gear")
        assert "the Python step loop, because the compiled kernel is stale" in method.description
        assert method.fingerprint != fingerprint
        assert GearBDF(lambda t, y: -y, 0.0, [1.0], 1.0).kernel == "python"
        with pytest.raises(ValueError, match="stale"):
            GearBDF(lambda t, y: -y, 0.0, [1.0], 1.0, kernel="compiled")
        monkeypatch.setattr(gear_module, "KERNEL_MODULE", "gear_harness.methods.no_such_kernel")
        gear_module._compiled_kernel.cache_clear()
        assert "not built" in compiled_kernel_status()
    finally:
        monkeypatch.undo()
        gear_module._kernel_source_sha256.cache_clear()
        gear_module._compiled_kernel.cache_clear()
    assert compiled_kernel_status() is None and get_method("gear").fingerprint == fingerprint


def test_the_kernel_is_in_the_fingerprint_and_the_description():
    gear, python = get_method("gear"), get_method("gear-python")
    assert gear.fingerprint != python.fingerprint
    assert python.kernel_in_use == "python" and "the Python step loop (the reference kernel)" in python.description
    if COMPILED:
        assert gear.kernel_in_use == kernel_identity() == f"compiled {gear_module._compiled_kernel()[0].SOURCE_SHA256}"
        assert "the compiled step loop" in gear.description
        # the identity is the sha256 of the source the build was made from, which is the source in the checkout
        import hashlib
        assert kernel_identity().split()[1] == hashlib.sha256(gear_module.KERNEL_SOURCE.read_bytes()).hexdigest()


@needs_compiled
@pytest.mark.parametrize("name", ["gear", "gear-adams"])
def test_the_registry_methods_give_the_same_rows_on_either_kernel(name):
    """``gear`` and ``gear-python`` (and the Adams pair) are one method on two kernels: the same Solution."""
    from gear_harness.core import Request
    problem = get_problem("pendulum")
    request = Request(rtol=1e-6, atol=1e-9, t_eval=np.linspace(problem.t0, problem.t_end, 7))
    a = get_method(name).solve(problem, request)
    b = get_method(f"{name}-python").solve(problem, request)
    assert a.status == b.status
    assert a.counters == b.counters
    np.testing.assert_array_equal(a.y_final, b.y_final)
    np.testing.assert_array_equal(a.y_eval, b.y_eval)

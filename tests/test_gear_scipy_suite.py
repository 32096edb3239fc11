"""SciPy's own ``solve_ivp`` tests for BDF, run unchanged with :class:`GearBDF` in BDF's place.

The cases are the test functions of ``scipy/integrate/_ivp/tests/test_ivp.py`` (installed with SciPy),
called with ``solve_ivp(method="BDF")`` and the module's ``BDF`` class both resolving to GearBDF (each case twice:
on the compiled step loop and on the Python one), so
their own assertions (error bounds in tolerance units, counter budgets, messages, edge cases) judge
GearBDF as they judge SciPy's BDF. Their loops also run SciPy's other solvers, which are left as they
are. Every test function of that module is listed below, included, known to fail (run as a strict xfail,
with the measurement) or excluded with the reason; a
function SciPy adds later fails :func:`test_every_scipy_case_is_classified` until it is listed.
"""

from __future__ import annotations

import importlib
import inspect

import pytest
import scipy.integrate._ivp.ivp as scipy_ivp

from gear_harness.methods.gear import GearBDF, compiled_kernel_status

SCIPY_CASES = "scipy.integrate._ivp.tests.test_ivp"
#: markers SciPy's test module applies that our configuration does not know (registered before the import,
#: since --strict-markers refuses unknown ones)
SCIPY_MARKERS = ("thread_unsafe", "fail_slow")

#: the cases that run BDF, with what they check
INCLUDED = {
    "test_integration": "rational problem forwards and backwards, rtol 1e-3: error < 5 tolerance units at the "
                        "steps and on the dense output, nfev < 40, 0 < njev < 3, 0 < nlu < 10, every Jacobian form",
    "test_integration_complex": "complex y: error < 5, nfev < 25, njev == 1, nlu < 6",
    "test_integration_sparse_difference": "differences on a sparsity pattern (medazko, n = 400)",
    "test_integration_stiff": "Robertson to 1e8: nfev < 5000, njev < 200",
    "test_events": "events forwards and backwards, directions, terminal events, interpolants after termination",
    "test_max_step": "max_step respected with error < 5; max_step = 1e-20: the first step succeeds, the second "
                     "fails with 'step size is less'",
    "test_first_step": "first_step taken exactly, error < 5",
    "test_t_eval_early_event": "a terminal event before the first t_eval point",
    "test_no_integration": "t0 == t_bound through solve_ivp",
    "test_no_integration_class": "t0 == t_bound and an empty y through the class",
    "test_empty": "an empty system, without warnings",
    "test_classes": "the OdeSolver attributes and counters before and after one step",
    "test_integration_zero_rhs": "f = 0 keeps y exactly",
    "test_zero_interval": "t_span of length zero",
    "test_tbound_respected_small_interval": "f is never called beyond t_bound",
}

#: the cases GearBDF fails today, with the measurement: run and expected to fail (strict, so a fix shows)
KNOWN_FAILURES = {
    "test_integration_const_jac":
        "accuracy at rtol 1e-3 on the linear oscillator y' = [[-1, -5], [1, 1]] y: GearBDF's dense output reaches "
        "52 tolerance units (SciPy's bound 15; SciPy's BDF 11) where the second component crosses zero "
        "(|y| = 0.014 against an amplitude of 2.2). Against each component's amplitude it is within the bound "
        "(tests/test_gear_scipy.py::test_integration_const_jac). The y2 error there is the phase error of the "
        "oscillation (5.1e-4 rad, from the order-4 steps), not the interpolant (the exact flow from the step's "
        "y gives 53); SciPy's BDF passes because its phase error, -4.9e-4 rad after its order 1-3 steps, crosses "
        "zero at t = 0.956 just before the crossing (its error against the amplitude is 2.2 rtol, GearBDF's 0.7). "
        "On 35 neighbours of the case (rtol 5e-4..2e-3, start phase 0..pi/2) SciPy's BDF passes 6, GearBDF 5; "
        "no setting passes the case and its neighbours without giving up order 4 or the error calibration "
        "(results/benchmarks/const-jac.md, benchmarks/const_jac_study.py)",
}

#: the cases left out, with the reason
EXCLUDED = {
    "test_tbound_respected_larger_interval":
        "takes a method parameter but calls solve_ivp without it (RK45); run with GearBDF in test_gear_scipy.py",
    "test_tbound_respected_oscillator":
        "takes a method parameter but calls solve_ivp without it (RK45); run with GearBDF in test_gear_scipy.py",
    "test_duplicate_timestamps": "runs RK45 only; run with GearBDF in test_gear_scipy.py",
    "test_event_terminal_integer": "runs RK45 only; run with GearBDF in test_gear_scipy.py",
    "test_t_eval": "runs RK45 only; run with GearBDF in test_gear_scipy.py",
    "test_t_eval_dense_output": "runs RK45 only; run with GearBDF in test_gear_scipy.py",
    "test_array_rtol": "runs RK45 only; run with GearBDF in test_gear_scipy.py",
    "test_event_terminal_iv": "RK45 only: validation of the `terminal` attribute, in solve_ivp",
    "test_args": "Radau only: passing args, in solve_ivp",
    "test_args_single_value": "RK45 only: validation of args, in solve_ivp",
    "test_initial_state_finiteness": "validation of y0 in solve_ivp, before any solver",
    "test_event_dense_output_LSODA": "LSODA only",
    "test_ConstantDenseOutput": "a SciPy helper class, no solver",
    "test_OdeSolution": "a SciPy helper class, no solver",
    "test_num_jac": "SciPy's finite-difference Jacobian (GearBDF has its own, tested in test_gear.py)",
    "test_num_jac_sparse": "SciPy's finite-difference Jacobian (GearBDF has its own, tested in test_gear.py)",
    "test_inital_maxstep": "SciPy's select_initial_step (GearBDF uses CVODE's rule, tested in test_gear.py)",
}

#: values for the parameters SciPy's cases take from pytest (parametrize and fixtures)
CASE_ARGUMENTS = {"method": "BDF", "num_parallel_threads": 1}


class CountingGearBDF(GearBDF):
    """GearBDF that counts its instances, so a case can show that it ran GearBDF at all, and that runs the
    ``kernel`` the fixture sets (each case runs on both: the compiled step loop where it can, and the Python one)."""

    created = 0
    kernel_default = "auto"
    kernels_run: set[str] = set()

    def __init__(self, *args, **kwargs):
        type(self).created += 1
        kwargs.setdefault("kernel", type(self).kernel_default)
        super().__init__(*args, **kwargs)
        type(self).kernels_run.add(self.kernel)


@pytest.fixture(scope="module")
def scipy_cases(pytestconfig):
    """SciPy's test module, imported once its markers are known."""
    for marker in SCIPY_MARKERS:
        pytestconfig.addinivalue_line("markers", f"{marker}: applied by SciPy's {SCIPY_CASES}")
    try:
        return importlib.import_module(SCIPY_CASES)
    except ImportError as exc:
        pytest.skip(f"SciPy's tests are not installed: {exc}")


@pytest.fixture(params=["auto", "python"])
def gear_as_bdf(request, monkeypatch, scipy_cases):
    """``method="BDF"`` and the test module's ``BDF`` both mean GearBDF while a case runs, on the kernel of the
    parameter (``auto``: the compiled one, but for complex states)."""
    monkeypatch.setattr(CountingGearBDF, "created", 0)
    monkeypatch.setattr(CountingGearBDF, "kernel_default", request.param)
    monkeypatch.setattr(CountingGearBDF, "kernels_run", set())
    monkeypatch.setitem(scipy_ivp.METHODS, "BDF", CountingGearBDF)
    monkeypatch.setattr(scipy_cases, "BDF", CountingGearBDF)
    return CountingGearBDF


@pytest.mark.parametrize("name", sorted(INCLUDED) + [
    pytest.param(name, marks=pytest.mark.xfail(reason=reason, strict=True)) for name, reason in KNOWN_FAILURES.items()
])
def test_scipy_case_with_gear_as_bdf(name, scipy_cases, gear_as_bdf):
    case = getattr(scipy_cases, name, None)
    if case is None:
        pytest.skip(f"{name} is not among this SciPy's tests")
    parameters = inspect.signature(case).parameters
    case(**{p: CASE_ARGUMENTS[p] for p in parameters})
    assert gear_as_bdf.created > 0, f"{name} did not run GearBDF"
    if gear_as_bdf.kernel_default == "python":
        assert gear_as_bdf.kernels_run == {"python"}
    elif compiled_kernel_status() is None and name not in ("test_integration_complex", "test_empty",
                                                             "test_no_integration_class"):
        assert "compiled" in gear_as_bdf.kernels_run, f"{name} did not run the compiled kernel"


def test_every_scipy_case_is_classified(scipy_cases):
    assert not set(INCLUDED) & set(EXCLUDED) and not set(KNOWN_FAILURES) & (set(INCLUDED) | set(EXCLUDED))
    names = {name for name, obj in vars(scipy_cases).items() if name.startswith("test_") and callable(obj)}
    unclassified = names - set(INCLUDED) - set(EXCLUDED) - set(KNOWN_FAILURES)
    assert not unclassified, f"SciPy test cases neither included nor excluded here: {sorted(unclassified)}"


def test_the_substitution_reaches_solve_ivp(gear_as_bdf):
    """The fixture really swaps the solver: solve_ivp(method="BDF") builds a GearBDF."""
    result = scipy_ivp.solve_ivp(lambda t, y: -y, (0.0, 1.0), [1.0], method="BDF")
    assert result.success and gear_as_bdf.created == 1

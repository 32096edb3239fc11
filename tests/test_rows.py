"""What a row records beyond the metrics: warnings, reference accuracy, a missing SUNDIALS."""

import dataclasses
import warnings

import numpy as np

import gear_harness
from gear_harness.core import PublishedReference, Setting
from gear_harness.runner import Cell, RunOptions, run_cell
from gear_harness.testing import registered

FAST = RunOptions(repeats=1, time_budget=0.05, time_limit=30.0)


def test_warnings_of_the_accuracy_run_are_kept_in_the_row():
    problem = gear_harness.get_problem("pendulum")
    rhs = problem.rhs

    def noisy(t, y):
        if t > 5.0:
            warnings.warn("left the fit interval", RuntimeWarning, stacklevel=1)
        return rhs(t, y)

    with registered(dataclasses.replace(problem, name="noisy", rhs=noisy)):
        row = run_cell(Cell("noisy", (), "scipy-rk45", Setting(rtol=1e-6)), FAST)
    assert row["status"] == "ok" and row["warnings"] == "RuntimeWarning: left the fit interval"


def test_an_error_below_the_references_own_is_flagged_not_called_exact():
    problem = gear_harness.get_problem("pendulum")
    end = problem.reference.final()
    rough = PublishedReference(tuple(end * (1 + 1e-6)), source="the exact end value, off by 1e-6", published_error=1e-6)
    with registered(dataclasses.replace(problem, name="rough-ref", reference=rough)):
        row = run_cell(Cell("rough-ref", (), "scipy-dop853", Setting(rtol=1e-12)), FAST)
    assert row["err_final"] <= 1.1e-6 and row["at_reference_accuracy"] is True and row["ref_kind"] == "published"


def test_without_sundials_cvode_is_unavailable_with_the_install_hint(monkeypatch):
    import gear_harness.methods.cvode as cvode

    monkeypatch.setattr(cvode, "_ode", None)
    monkeypatch.setattr(cvode, "_IMPORT_ERROR", ImportError("libsundials_cvode.so.6: cannot open shared object"))
    reason = cvode.cvode_bdf.availability()
    assert "apt-get install libsundials-dev" in reason and "make install-cvode" in reason
    row = run_cell(Cell("pendulum", tuple(sorted(gear_harness.get_problem("pendulum").params.items())), "cvode-bdf",
                        Setting(rtol=1e-6)), dataclasses.replace(FAST, isolate=False))
    assert row["status"] == "unavailable" and "libsundials-dev" in row["message"]
    rk4 = run_cell(Cell("pendulum", (), "rk4", Setting(h=0.01)), FAST)
    assert rk4["status"] == "ok" and np.isfinite(rk4["err_final"])  # everything else still works

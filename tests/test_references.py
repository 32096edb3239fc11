"""Computed references: solving through the registry, fallback, the error estimate, and the disk cache.

Test methods wrap ``solve_ivp`` and count their solves, so that the cache's behaviour is observed, not
assumed; the cheap problem is Dahlquist's y' = -y on [0, 1] (exact e^-t) with a computed reference.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gear_harness import references
from gear_harness.core import Capabilities, Method, Reference, Solution, Status
from gear_harness.metrics import err_final, trajectory_grid
from gear_harness.problems.linear import dahlquist
from gear_harness.problems.testset import rober
from gear_harness.references import ComputedReference, ComputedReferenceSpec, ReferenceUnavailable, resolve
from gear_harness.registry import register_method, unregister


class CountingSolver(Method):
    """``solve_ivp`` with SciPy method ``solver``; counts its solves; can be told to fail or be unavailable."""

    capabilities = Capabilities(adaptive=True)

    def __init__(self, name, solver, fail=False, unavailable=False):
        self.name, self.solver, self.fail, self.unavailable = name, solver, fail, unavailable
        self.solves = 0

    def availability(self):
        return "not installed here (a test double)" if self.unavailable else None

    def solve(self, problem, request):
        self.solves += 1
        if self.fail:
            return Solution.failure(Status.FAILED, "step size too small (a test double)")
        sol = solve_ivp(
            problem.rhs, problem.t_span, problem.y0, method=self.solver, rtol=request.rtol, atol=request.atol,
            t_eval=request.t_eval,
        )  # fmt: skip
        return Solution(status=Status.OK, t_final=sol.t[-1], y_final=sol.y[:, -1], y_eval=sol.y.T)


@pytest.fixture
def solvers(tmp_path, monkeypatch):
    """Four registered test methods, and a fresh cache directory."""
    monkeypatch.setenv(references.CACHE_ENV, str(tmp_path))
    made = {
        "radau": CountingSolver("test-ref-radau", "Radau"),
        "dop853": CountingSolver("test-ref-dop853", "DOP853"),
        "broken": CountingSolver("test-ref-broken", "RK45", fail=True),
        "missing": CountingSolver("test-ref-missing", "RK45", unavailable=True),
    }
    for method in made.values():
        register_method(method, replace=True)
    yield made
    for method in made.values():
        unregister("method", method.name)


def _with_spec(problem, *names, rtol=1e-10):
    spec = ComputedReferenceSpec(solvers=tuple((f"test-ref-{name}", rtol) for name in names))
    return dataclasses.replace(problem, reference=spec)


def _cache_files(tmp_path):
    return sorted((tmp_path / "references").glob("*.npz"))


def test_exact_published_and_missing_references_pass_through():
    assert resolve(rober) is rober.reference
    exact = dahlquist()
    assert resolve(exact) is exact.reference
    assert resolve(dataclasses.replace(exact, reference=None)) is None


def test_computed_reference_values_error_and_source(solvers):
    problem = _with_spec(dahlquist(), "radau", "dop853")
    ref = resolve(problem)
    assert isinstance(ref, ComputedReference) and isinstance(ref, Reference) and ref.kind == "computed"
    grid = trajectory_grid(problem)
    exact = np.exp(-grid)[:, None]
    assert ref.final() == pytest.approx([math.exp(-1.0)], rel=1e-9)
    assert np.allclose(ref.values(grid), exact, rtol=1e-8)
    assert ref.values(grid[:-1]) is None and ref.values(grid + 1e-3) is None
    # the error is the two solvers' disagreement at t_end: recompute it from the two solutions
    both = [
        solve_ivp(problem.rhs, problem.t_span, problem.y0, method=m, rtol=1e-10, atol=1e-10)
        for m in ("Radau", "DOP853")
    ]
    assert ref.error == pytest.approx(err_final(both[1].y[:, -1], both[0].y[:, -1]), rel=1e-6)
    assert 0 < ref.error < 1e-8 and 0 < ref.grid_error < 1e-7
    assert ref.solvers == (("test-ref-radau", 1e-10), ("test-ref-dop853", 1e-10))
    assert "test-ref-radau at rtol 1e-10 (values)" in ref.source
    assert "test-ref-dop853 at rtol 1e-10 (error estimate)" in ref.source


def test_second_resolve_reads_the_cache(solvers, tmp_path):
    problem = _with_spec(dahlquist(), "radau", "dop853")
    first = resolve(problem)
    assert (solvers["radau"].solves, solvers["dop853"].solves) == (1, 1)
    (path,) = _cache_files(tmp_path)
    with np.load(path, allow_pickle=False) as data:  # plain arrays, no pickle
        assert set(data.files) == set(references.STORED_FIELDS)
    second = resolve(problem)
    assert (solvers["radau"].solves, solvers["dop853"].solves) == (1, 1)
    assert np.array_equal(second.values(trajectory_grid(problem)), first.values(trajectory_grid(problem)))
    assert second.error == first.error and second.source == first.source


def test_a_changed_parameter_or_spec_is_computed_afresh(solvers, tmp_path):
    resolve(_with_spec(dahlquist(), "radau", "dop853"))
    other_lambda = resolve(_with_spec(dahlquist(lam="-2"), "radau", "dop853"))
    assert solvers["radau"].solves == 2 and len(_cache_files(tmp_path)) == 2
    assert other_lambda.final() == pytest.approx([math.exp(-2.0)], rel=1e-9)
    resolve(_with_spec(dahlquist(), "radau", "dop853", rtol=1e-9))
    assert solvers["radau"].solves == 3 and len(_cache_files(tmp_path)) == 3


def test_an_unreadable_cache_file_is_recomputed(solvers, tmp_path):
    problem = _with_spec(dahlquist(), "radau", "dop853")
    resolve(problem)
    (path,) = _cache_files(tmp_path)
    path.write_bytes(b"not a zip file")
    assert resolve(problem).final() == pytest.approx([math.exp(-1.0)], rel=1e-9)
    assert solvers["radau"].solves == 2
    with np.load(path, allow_pickle=False) as data:
        assert data["y"].shape == (101, 1)


def test_unavailable_and_failing_solvers_are_skipped_and_named(solvers):
    ref = resolve(_with_spec(dahlquist(), "missing", "broken", "radau", "dop853"))
    assert ref.solvers[0][0] == "test-ref-radau" and ref.solvers[1][0] == "test-ref-dop853"
    assert "test-ref-missing skipped: unavailable (not installed here" in ref.source
    assert "test-ref-broken at rtol 1e-10 failed (status failed): step size too small" in ref.source
    assert solvers["missing"].solves == 0 and solvers["broken"].solves == 1


def test_one_usable_solver_gives_values_with_unknown_error(solvers):
    ref = resolve(_with_spec(dahlquist(), "radau", "missing"))
    assert math.isnan(ref.error) and math.isnan(ref.grid_error)
    assert "no second solver succeeded: the error is unknown" in ref.source
    assert ref.final() == pytest.approx([math.exp(-1.0)], rel=1e-9)


def test_an_unregistered_name_is_skipped_and_named(solvers):
    problem = dataclasses.replace(
        dahlquist(),
        reference=ComputedReferenceSpec(solvers=(("no-such-method", 1e-10), ("test-ref-radau", 1e-10))),
    )
    assert "no-such-method skipped: not registered" in resolve(problem).source


def test_no_usable_solver_raises_naming_why(solvers):
    with pytest.raises(ReferenceUnavailable, match=r"'dahlquist'.*test-ref-missing skipped.*test-ref-broken .*failed"):
        resolve(_with_spec(dahlquist(), "missing", "broken"))


def test_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(references.CACHE_ENV, str(tmp_path / "elsewhere"))
    assert references.cache_dir() == tmp_path / "elsewhere" / "references"
    monkeypatch.delenv(references.CACHE_ENV)
    assert references.cache_dir() == references.DEFAULT_CACHE_ROOT / "references"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"solvers": ()}, "at least one"),
        ({"solvers": (("scipy-radau", 0.0),)}, "rtol > 0"),
        ({"solvers": (("scipy-radau",),)}, "expected"),
        ({"atol_scale": 0.0}, "atol_scale=0.0 must be > 0"),
    ],
)
def test_spec_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ComputedReferenceSpec(**kwargs)


def test_default_spec_through_the_registry(tmp_path, monkeypatch):
    """The default solvers (scipy-radau, then cvode-bdf or a note why not) reproduce e^-1 to ~12 digits."""
    monkeypatch.setenv(references.CACHE_ENV, str(tmp_path))
    ref = resolve(dataclasses.replace(dahlquist(), reference=ComputedReferenceSpec()))
    assert ref.solvers[0] == ("scipy-radau", 1e-13)
    assert ref.final() == pytest.approx([math.exp(-1.0)], rel=1e-11)
    assert "cvode-bdf" in ref.source
    if len(ref.solvers) == 2:
        assert ref.error < 1e-9


def test_a_reference_restarts_at_switches(tmp_path, monkeypatch):
    """An oscillator whose spring stiffens beyond |x| = 0.5 (f continuous, with a kink): at tight
    tolerance the restarted reference conserves the energy far better than a solve across the kinks."""
    import gear_harness
    from gear_harness.core import Event
    from gear_harness.references import ComputedReferenceSpec, resolve

    monkeypatch.setenv("GEAR_HARNESS_CACHE", str(tmp_path))

    def rhs(t, y):
        x, v = y
        return np.array([v, -x - 3.0 * np.sign(x) * max(abs(x) - 0.5, 0.0)])

    def energy(y):
        x, v = y
        return 0.5 * v * v + 0.5 * x * x + 1.5 * max(abs(x) - 0.5, 0.0) ** 2

    def kinked(switches):
        return gear_harness.Problem(
            name="kinked", rhs=rhs, y0=[0.0, 1.0], t_span=(0.0, 20.0), description="kink", citation="test",
            reference=ComputedReferenceSpec(solvers=(("scipy-dop853", 1e-13), ("scipy-lsoda", 1e-12))),
            switches=switches, atol_for=lambda r: 1e-2 * r,
        )

    kinks = (Event("x=0.5", lambda t, y: y[0] - 0.5), Event("x=-0.5", lambda t, y: y[0] + 0.5))
    restarted, plain = resolve(kinked(kinks)), resolve(kinked(()))
    assert "restart" in restarted.source or "scipy-lsoda" in restarted.source
    drift_restarted = abs(energy(restarted.final()) - 0.5)
    drift_plain = abs(energy(plain.final()) - 0.5)
    assert drift_restarted < 1e-12 and drift_restarted < 0.25 * drift_plain


def test_a_reference_stopped_by_the_callers_limits_is_neither_used_nor_cached(solvers, tmp_path):
    """A time-out of one of its solves (the run's limit, not the problem's) must not leave a one-solver
    reference in the cache for later runs with larger limits."""
    problem = _with_spec(dahlquist(), "radau", "dop853")

    calls = []

    def time_out_radau(solve):  # the first solve (Radau's) is stopped by the caller's time limit
        calls.append(solve)
        if len(calls) == 1:
            return Solution.failure(Status.TIMEOUT, "time limit of 2 s reached")
        return solve()

    with pytest.raises(references.ReferenceLimited, match="test-ref-radau.*time limit of 2 s"):
        resolve(problem, guard=time_out_radau)
    assert (solvers["radau"].solves, solvers["dop853"].solves) == (0, 1)
    assert not references.is_cached(problem) and _cache_files(tmp_path) == []
    assert resolve(problem).solvers == (("test-ref-radau", 1e-10), ("test-ref-dop853", 1e-10))


def test_a_reference_no_solver_can_compute_is_recorded_and_not_tried_again(solvers, tmp_path):
    problem = _with_spec(dahlquist(), "broken")
    with pytest.raises(ReferenceUnavailable, match="test-ref-broken .*failed"):
        resolve(problem)
    assert solvers["broken"].solves == 1 and references.is_cached(problem)
    with pytest.raises(ReferenceUnavailable, match="recorded in"):
        resolve(problem)
    assert solvers["broken"].solves == 1
    changed = _with_spec(dahlquist(lam=-2.0), "broken")  # another problem: tried afresh
    with pytest.raises(ReferenceUnavailable):
        resolve(changed)
    assert solvers["broken"].solves == 2

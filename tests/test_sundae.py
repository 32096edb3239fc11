"""The scikit-sundae methods (methods/sundae.py): the kit, agreement with scikits.odes' CVODE, the band and sparse
solvers, events, unsupported problems. Skipped when scikit-sundae is not importable."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse

pytest.importorskip("sksundae")

import gear_harness.methods.sundae as sundae  # noqa: E402
from gear_harness.core import Event, Problem, Request, Setting, Status  # noqa: E402
from gear_harness.instrument import CallCounter, instrument  # noqa: E402
from gear_harness.metrics import err_final, trajectory_grid  # noqa: E402
from gear_harness.problems.brusselator import brusselator_2d  # noqa: E402
from gear_harness.problems.testset import vdpol  # noqa: E402
from gear_harness.registry import methods  # noqa: E402
from gear_harness.runner import Cell, RunOptions, run_cell  # noqa: E402
from gear_harness.testing import check_method, registered  # noqa: E402

ALL = [sundae.sundae_cvode_bdf, sundae.sundae_cvode_adams, sundae.sundae_cvode_bdf_band, sundae.sundae_cvode_bdf_sparse]


def counted(method, problem, **kw):
    counter = CallCounter()
    return method.solve(instrument(problem, counter), Request(**kw)), counter


def heat(n: int = 40) -> Problem:
    """u' = D u + (1 − u²) on a Dirichlet grid: tridiagonal Jacobian, declared by jac_sparsity."""
    D = scipy.sparse.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n), format="csr") * (n + 1) ** 2 * 0.01

    return Problem(name="sundae-heat", rhs=lambda t, u: D @ u + (1.0 - u * u),
                   jac=lambda t, u: (D + scipy.sparse.diags(-2.0 * u)).tocsr(), jac_sparsity=(D != 0),
                   y0=np.sin(np.linspace(0, np.pi, n)), t_span=(0.0, 5.0), stiff=True)


class AnyPattern(sundae.SundaeCVODE):
    """The band or sparse method without its refusal of pattern-less problems, for the kit's oscillator."""

    def unsupported_reason(self, problem):
        return None


@pytest.mark.parametrize("method", ALL, ids=lambda m: m.name)
def test_the_kit(method):
    assert method.availability() is None
    if method.linsolver in ("band", "sparse"):
        method = AnyPattern(method.name, method.lmm, method.linsolver, method.capabilities, method.description)
    check_method(method)


def test_the_installed_wheel_is_double_precision_sundials_7():
    check = sundae.binding_check()
    assert check.rounded == () and check.declared == "double" and check.refusal() is None
    assert "SUNDIALS 7." in sundae.sundae_build() and "sunrealtype double" in sundae.sundae_build()
    assert sundae.sundae_build() in sundae.sundae_cvode_bdf.version


def test_a_rounding_binding_is_unavailable():
    real = sundae._SundaeSolver

    def rounding(rhs, **options):
        options["rtol"] = float(np.float32(options["rtol"]))
        return real(rhs, **options)

    check = sundae.check_binding(rounding, "double")
    assert check.rounded == ("scalar rtol",) and "scalar rtol" in check.refusal()
    assert "float" in sundae.BindingCheck(declared="float").refusal()


def test_vdpol_agrees_with_scikits_odes_cvode_and_the_counters_are_of_its_order():
    theirs_method = methods().get("cvode-bdf")
    if theirs_method is None or theirs_method.availability() is not None:
        pytest.skip("cvode-bdf (scikits.odes) is not usable here")
    atol = vdpol.suggested_atol(1e-6)
    kw = dict(rtol=1e-6, atol=atol, t_eval=trajectory_grid(vdpol))
    ours, counter = counted(sundae.sundae_cvode_bdf, vdpol, **kw)
    theirs, _ = counted(theirs_method, vdpol, **kw)
    assert ours.status is Status.OK and theirs.status is Status.OK
    # measured: |dy| = (7.7e-7, 1.3e-6) with y = (1.7, -0.89), rtol 1e-6, atol 1e-9: about one tolerance
    assert np.all(np.abs(ours.y_final - theirs.y_final) <= 10 * (1e-6 * np.abs(theirs.y_final) + atol))
    assert err_final(ours.y_final, vdpol.reference.final()) < 1e-4
    c, k = ours.counters, theirs.counters
    assert 0.7 < c.nsteps / k.nsteps < 1.3 and 0.7 < c.nfev_backend / k.nfev_backend < 1.3  # 1555/1605, 2306/2459
    assert c.njev == counter.njev > 0 and c.nlu is None and c.nreject is None
    assert counter.nfev == c.nfev_backend  # no difference-quotient Jacobian: the harness sees CVODE's nfe


def test_without_t_eval_the_same_steps_are_taken_in_one_call():
    kw = dict(rtol=1e-6, atol=vdpol.suggested_atol(1e-6))
    stepped, _ = counted(sundae.sundae_cvode_bdf, vdpol, t_eval=np.array([0.0, 1.0, 2.0]), **kw)
    timed, _ = counted(sundae.sundae_cvode_bdf, vdpol, **kw)
    assert np.array_equal(stepped.y_final, timed.y_final)
    assert stepped.counters.nfev_backend == timed.counters.nfev_backend
    assert timed.counters.nsteps is None and stepped.counters.nsteps > 1000


def test_adams_and_bdf_are_what_they_say_on_a_stiff_problem():
    kw = dict(rtol=1e-6, atol=vdpol.suggested_atol(1e-6), t_eval=np.array([0.0, 2.0]))
    bdf, _ = counted(sundae.sundae_cvode_bdf, vdpol, **kw)
    adams, _ = counted(sundae.sundae_cvode_adams, vdpol, **kw)
    assert bdf.status is adams.status is Status.OK and adams.counters.nsteps > 1.5 * bdf.counters.nsteps


def test_atol_is_passed_on():
    loose, _ = counted(sundae.sundae_cvode_bdf, vdpol, rtol=1e-6, atol=1e-1, t_eval=np.array([0.0, 2.0]))
    tight, _ = counted(sundae.sundae_cvode_bdf, vdpol, rtol=1e-6, atol=1e-9, t_eval=np.array([0.0, 2.0]))
    assert tight.counters.nsteps > 1.3 * loose.counters.nsteps


def test_the_sparse_solver_agrees_with_the_dense_one_on_the_brusselator():
    problem = brusselator_2d(N=16)
    kw = dict(rtol=1e-6, atol=problem.atol_for(1e-6), t_eval=np.array([0.0, problem.t_end]))
    dense, _ = counted(sundae.sundae_cvode_bdf, problem, **kw)
    sparse, counter = counted(sundae.sundae_cvode_bdf_sparse, problem, **kw)
    assert sparse.status is Status.OK and err_final(sparse.y_final, dense.y_final) < 1e-4
    assert sparse.counters.njev == counter.njev > 0 and counter.nfev == sparse.counters.nfev_backend
    assert 0.8 < sparse.counters.nsteps / dense.counters.nsteps < 1.25


def test_the_band_solver_agrees_with_the_dense_one_and_reads_the_bandwidths():
    problem = heat()
    assert sundae.bandwidths(sundae.pattern_of(problem)) == (1, 1)
    kw = dict(rtol=1e-8, atol=1e-10, t_eval=np.array([0.0, 5.0]))
    dense, _ = counted(sundae.sundae_cvode_bdf, problem, **kw)
    band, _ = counted(sundae.sundae_cvode_bdf_band, problem, **kw)
    assert band.status is Status.OK and err_final(band.y_final, dense.y_final) < 1e-7
    no_jac, counter = counted(sundae.sundae_cvode_bdf_band, dataclasses.replace(problem, jac=None), **kw)
    assert err_final(no_jac.y_final, dense.y_final) < 1e-6 and counter.nfev > no_jac.counters.nfev_backend


def test_a_terminal_event_stops_where_scikits_odes_cvode_stops():
    problem = dataclasses.replace(vdpol, t_span=(0.0, 2.0))
    stop = Event("y1_zero", lambda t, y: y[0], direction=-1.0, terminal=True)
    turn = Event("y2_zero", lambda t, y: y[1])
    kw = dict(rtol=1e-8, atol=1e-8, events=(turn, stop), t_eval=trajectory_grid(problem))
    ours, _ = counted(sundae.sundae_cvode_bdf, problem, **kw)
    assert ours.status is Status.OK and ours.t_final == ours.t_events[1][-1] < 2.0
    assert abs(ours.y_final[0]) < 1e-6 and np.isnan(ours.y_eval[-1]).all()
    theirs_method = methods().get("cvode-bdf")
    if theirs_method is not None and theirs_method.availability() is None:
        theirs, _ = counted(theirs_method, problem, **kw)
        assert abs(ours.t_final - theirs.t_final) < 1e-6 and len(ours.t_events[0]) == len(theirs.t_events[0])


def test_a_sparse_method_on_a_problem_without_a_pattern_is_an_unsupported_row():
    for method in (sundae.sundae_cvode_bdf_sparse, sundae.sundae_cvode_bdf_band):
        with registered(method):
            row = run_cell(Cell("vdpol", (), method.name, Setting(rtol=1e-6)),
                           RunOptions(repeats=1, time_budget=0.1, time_limit=30.0, isolate=False))
        assert row["status"] == "unsupported" and "jac_sparsity" in row["message"] and "vdpol" in row["message"]
    assert "not affordable" in sundae.sundae_cvode_bdf_band.unsupported_reason(brusselator_2d(N=64))
    assert "8192 x 8192" in sundae.sundae_cvode_bdf.unsupported_reason(brusselator_2d(N=64))
    assert sundae.sundae_cvode_bdf_sparse.unsupported_reason(brusselator_2d(N=64)) is None


def test_a_step_limit_and_an_exception_are_failures_with_messages():
    limited, _ = counted(sundae.sundae_cvode_bdf, vdpol, rtol=1e-6, atol=1e-9, max_steps=50)
    assert limited.status is Status.FAILED and "flag -1" in limited.message and limited.t_final < 2.0
    stepped, _ = counted(sundae.sundae_cvode_bdf, vdpol, rtol=1e-6, atol=1e-9, max_steps=50, t_eval=[0.0, 2.0])
    assert stepped.status is Status.FAILED and "max_steps=50" in stepped.message


def test_a_non_finite_slope_is_diverged():
    problem = Problem(name="bad", rhs=lambda t, y: np.full(1, np.nan) if t > 0.5 else -y, y0=[1.0], t_span=(0, 2))
    solution, counter = counted(sundae.sundae_cvode_bdf, problem, rtol=1e-6, atol=1e-8)
    assert solution.status is Status.DIVERGED and counter.nfev < 2000


def test_nsteps_is_cvodes_count_of_steps_and_t_eval_its_interpolant():
    """Counted against the binding's own one-step solve, whose output has one row per CVODE step."""
    atol = vdpol.suggested_atol(1e-6)
    stepped, _ = counted(sundae.sundae_cvode_bdf, vdpol, rtol=1e-6, atol=atol, t_eval=trajectory_grid(vdpol))

    def rhs(t, y, yp):
        yp[:] = vdpol.rhs(t, y)

    def jacfn(t, y, yp, J):
        J[:, :] = vdpol.jac(t, y)

    steps = sundae._SundaeSolver(rhs, jacfn=jacfn, rtol=1e-6, atol=atol).solve([0.0, 2.0], vdpol.y0)
    assert stepped.counters.nsteps == len(steps.t) - 1 and np.array_equal(stepped.y_final, steps.y[-1])
    from gear_harness.testing import oscillator

    problem = oscillator()
    grid = np.linspace(0.0, 2.0, 37)
    solution, _ = counted(sundae.sundae_cvode_bdf, problem, rtol=1e-10, atol=1e-12, t_eval=grid)
    assert np.max(np.abs(solution.y_eval - problem.reference.values(grid))) < 1e-8

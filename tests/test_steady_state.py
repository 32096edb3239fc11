"""Figure 3 of the paper: the gear pair's steady response, its units, mesh force, periodicity and reference."""

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from gear_harness.core import Request
from gear_harness.problems.gear_pair import PAPER, PAPER_GEAR
from gear_harness.registry import get_problem
from gear_harness.studies.steady_state import (
    BACKLASH_MODELS,
    DEFAULT_RTOL,
    POINTS_PER_PERIOD,
    SteadyResponse,
    mesh_force,
    period_drift,
    poly7_vs_exact,
    steady_response,
    steady_responses,
    steady_state_figure,
)

#: the largest period-to-period change of the reference, over its peak-to-peak, after the default 40 settling
#: periods (measured: 4.1e-4 exact, 9.5e-9 poly7; the exact model's transient contracts by only 0.81 a period)
PERIODIC_TOLERANCE = {"exact": 1e-3, "poly7": 1e-7}
#: the method's error in tolerance units: |x − x_ref| ≤ this × rtol × max |x_ref| (measured: 7 poly7, 2 exact)
ERROR_TOLERANCE_UNITS = 50.0


@pytest.fixture(scope="module")
def responses():
    return steady_responses()


@pytest.fixture(scope="module")
def unsettled():
    return steady_response("poly7", settle_periods=0, compare_cached=False)


@pytest.fixture(params=BACKLASH_MODELS)
def response(request, responses):
    return responses[request.param]


def tau_of(response, index):
    """τ at ``response.t_ms[index]``."""
    problem = problem_of(response)
    return problem.settle_time + response.t_ms[index] * 1e-3 * PAPER.omega_n


def problem_of(response):
    return get_problem("gear-pair", **dict(response.params))


def test_the_solve_is_ok_and_counted(response):
    assert response.status == "ok", response.message
    assert response.method == "gear" and response.rtol == DEFAULT_RTOL
    assert response.nsteps > 0 and response.nfev >= response.nsteps
    assert response.reference_solver.startswith("scipy-dop853@")


def test_time_is_in_ms_from_the_start_of_the_measured_periods(response):
    assert response.mesh_period_ms == pytest.approx(0.4, rel=1e-9)  # sec. 4.2: 0.0004 s
    assert response.t_ms[0] == 0.0
    assert response.t_ms[-1] == pytest.approx(response.periods * response.mesh_period_ms, rel=1e-12)
    assert response.t_ms.size == response.periods * POINTS_PER_PERIOD + 1


def test_dte_is_x_times_the_half_backlash_in_micrometres(response):
    assert PAPER.half_backlash == pytest.approx(75e-6)
    k = 137
    assert response.dte_um[k] == pytest.approx(response.x[k] * 75e-6 * 1e6, rel=1e-12)
    assert response.dte_ref_um[k] == pytest.approx(response.x_ref[k] * 75.0, rel=1e-12)


def test_the_mesh_force_is_the_load_minus_the_inertia_force(response):
    """Eq. 8 solved for the mesh force: F = k_m b [F_m + F_ah Ω² cos(Ω τ + φ_h) − x''], x'' from the rhs."""
    problem = problem_of(response)
    p = problem.params
    for k in (0, 77, 450):
        tau = tau_of(response, k)
        y = np.array([response.x_ref[k], response.v_ref[k]])
        acceleration = problem.rhs(tau, y)[1]
        load = p["Fm"] + p["Fah"] * p["Omega"] ** 2 * math.cos(p["Omega"] * tau + p["phih"])
        expected = PAPER.mesh_stiffness * PAPER.half_backlash * (load - acceleration)
        assert response.force_ref_n[k] == pytest.approx(expected, rel=1e-10, abs=1e-9 * abs(expected) + 1e-9)


def test_the_mesh_force_by_hand_at_a_point():
    """k(τ) = 1 + Σ B_j cos(jΩτ + φ_j), f the fitted polynomial, c_e x̃' = k_m b 2ζ x'."""
    problem = get_problem("gear-pair", backlash="poly7")
    tau, x, v = 3.7, 0.8, -0.3
    omega, zeta = problem.params["Omega"], problem.params["zeta"]
    k = 1 + sum(b * math.cos(j * omega * tau + phi)
                for j, (b, phi) in enumerate(zip(problem.stiffness_B, problem.stiffness_phi), start=1))
    a1, a3, a5, a7 = problem.poly7.coefficients
    f = a1 * x + a3 * x**3 + a5 * x**5 + a7 * x**7
    expected = PAPER.mesh_stiffness * PAPER.half_backlash * (k * f + 2 * zeta * v)
    assert float(mesh_force(problem, tau, x, v)) == pytest.approx(expected, rel=1e-13)
    exact = get_problem("gear-pair", backlash="exact")
    assert float(mesh_force(exact, tau, 0.5, 0.0)) == 0.0  # inside the backlash, at rest: no force
    assert float(mesh_force(exact, tau, 1.5, 0.0)) == pytest.approx(
        PAPER.mesh_stiffness * PAPER.half_backlash * k * 0.5, rel=1e-13)


def test_the_mean_mesh_force_is_the_mean_load(response):
    """Over whole periods of a periodic response the inertia and the excitation average out: ⟨F⟩ = k_m b F_m."""
    mean_load = PAPER.mesh_stiffness * PAPER.half_backlash * response.params["Fm"]
    assert response.force_mean_n == pytest.approx(mean_load, rel=1e-5)
    assert mean_load == pytest.approx(PAPER_GEAR.torque / PAPER_GEAR.base_radius(PAPER_GEAR.teeth_pinion), rel=1e-12)


def test_the_response_repeats_after_settling(response):
    tolerance = PERIODIC_TOLERANCE[response.backlash]
    assert response.periodicity_ref < tolerance
    assert response.settle_drift_ref < 2 * tolerance
    assert response.periodicity < tolerance + 2 * ERROR_TOLERANCE_UNITS * response.rtol


def test_without_settling_the_response_does_not_repeat(unsettled):
    assert unsettled.periodicity_ref > 0.1
    assert math.isnan(unsettled.settle_drift_ref)  # no settled period before the window


def test_gear_agrees_with_the_reference_to_its_tolerance(response):
    error = np.max(np.abs(response.x - response.x_ref))
    bound = ERROR_TOLERANCE_UNITS * response.rtol * np.max(np.abs(response.x_ref))
    assert 0 < error < bound
    assert response.max_error_um == pytest.approx(PAPER.micrometres(error))
    assert response.max_error_rel == pytest.approx(error / np.ptp(response.x_ref))


def test_the_reference_trajectory_is_the_cached_reference(response):
    """The trajectory drawn as the reference gives the cached ComputedReference's values on its grid."""
    assert response.reference_check < 1e-12


def test_the_method_error_shrinks_with_rtol():
    loose = steady_response("poly7", rtol=1e-5, settle_periods=4, periods=1, compare_cached=False)
    tight = steady_response("poly7", rtol=1e-9, settle_periods=4, periods=1, compare_cached=False)
    assert tight.max_error_um < loose.max_error_um / 100


def test_poly7_is_not_the_exact_dead_zone(responses):
    comparison = poly7_vs_exact(responses["poly7"], responses["exact"])
    assert comparison.max_difference_um > 0
    assert comparison.max_difference_rel == pytest.approx(comparison.max_difference_um / comparison.ptp_exact_um)
    assert comparison.ptp_poly7_um == pytest.approx(responses["poly7"].ptp_um)
    assert comparison.x_range_exact[0] <= comparison.x_range_exact[1]
    # with the defaults the two models differ by more than the exact response's own swing
    assert comparison.max_difference_rel > 1
    with pytest.raises(ValueError, match="poly7 and an exact"):
        poly7_vs_exact(responses["exact"], responses["poly7"])


def test_poly7_vs_exact_refuses_different_settings(responses, unsettled):
    exact_unsettled = steady_response("exact", settle_periods=0, periods=2, compare_cached=False)
    with pytest.raises(ValueError, match="more than the backlash"):
        poly7_vs_exact(unsettled, exact_unsettled)


def test_period_drift_kernel():
    t = np.linspace(0, 3, 3 * 8 + 1)
    assert period_drift(np.sin(2 * np.pi * t), 8) == pytest.approx(0, abs=1e-12)
    assert period_drift(t, 8) == pytest.approx(1.0)
    assert math.isnan(period_drift(t[:8], 8))


def test_the_figure_is_a_png(responses, tmp_path):
    target = steady_state_figure(list(responses.values()), tmp_path / "fig3.png")
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob("*.tmp"))


def test_the_figure_refuses_empty_input(tmp_path):
    with pytest.raises(ValueError, match="at least one SteadyResponse"):
        steady_state_figure([], tmp_path / "empty.png")
    with pytest.raises(TypeError, match="SteadyResponse"):
        steady_state_figure([Request()], tmp_path / "wrong.png")
    assert not (tmp_path / "empty.png").exists()


def test_a_response_is_frozen(responses):
    with pytest.raises(AttributeError):
        responses["poly7"].rtol = 1.0
    assert isinstance(responses["poly7"], SteadyResponse)

"""The gear pair of Wang & Wen (2006): the equation against eq. 8–9 written out, the poly7 fit against the
published table, the stiffness harmonics against an FFT, the dimensional builder against hand values."""

import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gear_harness.problems.gear_pair import (
    PAPER,
    PAPER_GEAR,
    FitIntervalWarning,
    GearData,
    dimensionless,
    fit_poly7,
    stiffness_harmonics,
)
from gear_harness.references import CACHE_ENV
from gear_harness.registry import get_problem
from gear_harness.testing import check_problem

#: the only published degree-7 table we know of, with the digits it prints
PUBLISHED_POLY7 = {"a1": (-0.15549, 5), "a3": (0.283301, 6), "a5": (-0.036636, 6), "a7": (0.001712, 6)}

#: every term of the equation switched on, with phases that are not 0
ALL_TERMS = dict(Omega=0.83, zeta=0.07, Fm=0.12, Fah=0.2, FaT=0.15, OmegaT=0.31, phiT=0.4, phih=-1.1,
                 contact_ratio=1.62, stiffness_ratio=1.9)


def eq9_acceleration(tau, x, v, p, backlash):
    """x'' from eq. 8 (exact dead zone) or eq. 9 (poly7), transcribed term by term from the paper."""
    if backlash == "exact":
        if x > 1:
            f = x - 1
        elif x < -1:
            f = x + 1
        else:
            f = 0.0
    else:
        a1, a3, a5, a7 = p.poly7.coefficients
        f = a1 * x + a3 * x**3 + a5 * x**5 + a7 * x**7
    P = p.params
    stiffness = 1 + sum(
        B_j * math.cos(j * P["Omega"] * tau + phi_j)
        for j, B_j, phi_j in zip(range(1, 6), p.stiffness_B, p.stiffness_phi, strict=True)
    )
    rhs = (P["Fm"] + P["FaT"] * math.cos(P["OmegaT"] * tau + P["phiT"])
           + P["Fah"] * P["Omega"] ** 2 * math.cos(P["Omega"] * tau + P["phih"]))
    return rhs - 2 * P["zeta"] * v - stiffness * f


@pytest.mark.parametrize("backlash", ["poly7", "exact"])
def test_rhs_is_the_papers_equation_at_random_points(backlash):
    problem = get_problem("gear-pair", backlash=backlash, **ALL_TERMS)
    rng = np.random.default_rng(2006)
    for tau, x, v in zip(rng.uniform(0, 200, 50), rng.uniform(-2.9, 2.9, 50), rng.uniform(-1, 1, 50),
                         strict=True):
        dy = problem.rhs(tau, np.array([x, v]))
        assert dy[0] == v
        assert dy[1] == pytest.approx(eq9_acceleration(tau, x, v, problem, backlash), rel=1e-13, abs=1e-13)


@pytest.mark.parametrize("backlash", ["poly7", "exact"])
def test_problem_meets_the_contract(backlash, tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))  # check_problem computes the reference
    check_problem(get_problem("gear-pair", backlash=backlash, **ALL_TERMS, settle_periods=10))


@pytest.mark.parametrize("backlash", ["poly7", "exact"])
def test_analytic_jacobian_matches_finite_differences_off_the_kinks(backlash):
    problem = get_problem("gear-pair", backlash=backlash, **ALL_TERMS)
    rng = np.random.default_rng(48)
    for tau, x, v in zip(rng.uniform(0, 200, 20), rng.choice([-1.0, 1.0], 20) * rng.uniform(0.1, 2.9, 20),
                         rng.uniform(-1, 1, 20), strict=True):
        if abs(abs(x) - 1) < 1e-3:
            continue
        y = np.array([x, v])
        fd = np.column_stack([(problem.rhs(tau, y + dy) - problem.rhs(tau, y - dy)) / 2e-7
                              for dy in np.eye(2) * 1e-7])
        assert np.allclose(problem.jac(tau, y), fd, rtol=1e-6, atol=1e-7)


def test_fit_reproduces_the_published_table():
    fit = fit_poly7()
    for name, (published, digits) in PUBLISHED_POLY7.items():
        assert round(getattr(fit, name), digits) == published, name
    assert fit.a1 < 0  # the polynomial is not a small perturbation of the dead zone


def test_fit_error_is_the_error_at_the_kinks_and_the_fit_interval_is_a_parameter():
    fit = fit_poly7()
    assert fit.max_error == pytest.approx(abs(fit.value(1.0)), rel=1e-12)
    assert 0.09 < fit.max_error < 0.095
    narrow = get_problem("gear-pair", fit_half_width=2.0).poly7
    assert narrow.half_width == 2.0 and abs(narrow.a1 - fit.a1) > 1e-2
    assert "a1=-0.15549" in get_problem("gear-pair").description


def test_leaving_the_fit_interval_warns():
    problem = get_problem("gear-pair", backlash="poly7")
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitIntervalWarning)
        problem.rhs(0.0, np.array([2.9, 0.0]))
    with pytest.warns(FitIntervalWarning, match="outside the interval"):
        problem.rhs(0.0, np.array([-3.2, 0.0]))


def rectangular_wave(theta, contact_ratio, stiffness_ratio):
    """Mesh stiffness over the single-pair stiffness: r while two pairs mesh (the first ε − 1 of a period)."""
    phase = np.mod(theta, 2 * np.pi) / (2 * np.pi)
    return np.where(phase < contact_ratio - 1, stiffness_ratio, 1.0)


@pytest.mark.parametrize("contact_ratio, stiffness_ratio", [(1.754673, 1.75), (1.3, 2.0), (1.5, 1.2), (2.0, 1.75)])
def test_stiffness_harmonics_match_an_fft_of_the_rectangular_wave(contact_ratio, stiffness_ratio):
    n = 2**18
    theta = 2 * np.pi * (np.arange(n) + 0.5) / n
    wave = rectangular_wave(theta, contact_ratio, stiffness_ratio)
    mean = 1 + (stiffness_ratio - 1) * (contact_ratio - 1)
    assert wave.mean() == pytest.approx(mean, rel=1e-4)
    # sampled at midpoints: undo the half-sample shift of each harmonic's phase
    c = np.fft.rfft(wave / mean)[1:6] / n * np.exp(-1j * np.pi * np.arange(1, 6) / n)
    B, phi = stiffness_harmonics(contact_ratio, stiffness_ratio)
    assert np.all(np.array(B) >= 0)
    assert np.allclose(np.array(B) * np.exp(1j * np.array(phi)), 2 * c, atol=2e-5)


def test_builder_gives_the_hand_computed_values_of_the_papers_example():
    # both gears: r = 75 mm, r_a = 78 mm, r_b = 75 cos 20° = 70.477 mm; a = 150 mm
    # ε = (2 sqrt(78² − 70.477²) − 150 sin 20°) / (π 3 cos 20°) = (66.843 − 51.303) / 8.8564 = 1.7547
    # I = ½ 7850 π 0.075⁴ 0.02 = 7.8031e-3 kg m²; m_e = I / (2 r_b²) = 0.78549 kg
    # k_m = 14 N/(mm µm) × 20 mm × (0.75 ε + 0.25) = 4.3848e8 N/m; ω_n = sqrt(k_m / m_e) = 23627 rad/s
    # ω_mesh = 2π 50 × 3000 / 60 = 15708 rad/s, Ω = 0.66484; b = ½ (2/3)(0.06 + 0.075 + 0.09) mm = 75 µm
    # torque for F_m = 0.1: 0.1 k_m b r_b = 231.77 N m; F_ah = 2 µm / 75 µm = 0.026667
    assert PAPER.mesh_period == pytest.approx(0.0004, rel=1e-12)  # printed in the paper
    assert PAPER.contact_ratio == pytest.approx(1.7547, rel=1e-4)
    assert PAPER_GEAR.disc_inertia(50) == pytest.approx(7.8031e-3, rel=1e-4)
    assert PAPER.equivalent_mass == pytest.approx(0.78549, rel=1e-4)
    assert PAPER.mesh_stiffness == pytest.approx(4.3848e8, rel=1e-4)
    assert PAPER.omega_n == pytest.approx(23627, rel=1e-4)
    assert PAPER.Omega == pytest.approx(0.66484, rel=1e-4)
    assert PAPER.half_backlash == pytest.approx(75e-6, rel=1e-12)
    assert PAPER_GEAR.torque == pytest.approx(231.77, rel=1e-4)
    assert (PAPER.Fm, PAPER.zeta) == (pytest.approx(0.1, rel=1e-12), 0.05)
    assert PAPER.Fah == pytest.approx(0.026667, rel=1e-4)
    assert PAPER.seconds(2 * math.pi / PAPER.Omega) == pytest.approx(PAPER.mesh_period, rel=1e-12)
    assert PAPER.micrometres(1.1) == pytest.approx(82.5, rel=1e-12)


def test_builder_uses_given_inertias_and_stiffness():
    # I_p = 0.01, I_g = 0.04 kg m², R_p = R_g = 0.1 m: m_e = 4e-4 / (0.01·0.01 + 0.04·0.01) = 0.8 kg
    gear = GearData(teeth_pinion=20, teeth_gear=20, module=0.01, face_width=0.01, pressure_angle=0.0, speed=600.0,
                    torque=50.0, half_backlash=1e-4, te_amplitude=1e-5, inertia_pinion=0.01, inertia_gear=0.04,
                    mesh_stiffness=8e7)
    values = dimensionless(gear)
    assert values.equivalent_mass == pytest.approx(0.8, rel=1e-12)
    assert values.omega_n == pytest.approx(1e4, rel=1e-12)
    assert values.Omega == pytest.approx(2 * math.pi * 200 / 1e4, rel=1e-12)
    assert values.Fm == pytest.approx(500.0 / (8e7 * 1e-4), rel=1e-12)
    assert values.Fah == pytest.approx(0.1, rel=1e-12)


def test_defaults_are_the_papers_example_and_builder_values_are_parameters():
    problem = get_problem("gear-pair")
    assert problem.params["Omega"] == PAPER.Omega and problem.params["Fah"] == PAPER.Fah
    assert problem.params["backlash"] == "poly7" and {"paper", "nonstiff", "computed-reference"} <= problem.tags
    assert problem.reference.solvers[0] == ("scipy-dop853", 1e-13)
    for name, value in PAPER.as_params().items():  # the builder's values are the defaults (to rounding)
        assert problem.params[name] == pytest.approx(value, rel=1e-14), name
    assert get_problem("gear-pair", **PAPER.as_params()).params["contact_ratio"] == PAPER.contact_ratio


def test_static_equilibria_without_excitation():
    quiet = dict(harmonics=0, Fah=0.0, FaT=0.0)
    exact = get_problem("gear-pair", backlash="exact", **quiet)
    assert np.allclose(exact.rhs(3.0, np.array([1.1, 0.0])), 0.0, atol=1e-15)
    poly7 = get_problem("gear-pair", **quiet)
    x_static = next(r.real for r in np.roots([poly7.poly7.a7, 0, poly7.poly7.a5, 0, poly7.poly7.a3, 0,
                                              poly7.poly7.a1, -0.1]) if abs(r.imag) < 1e-12 and 0.5 < r.real < 1.5)
    assert np.allclose(poly7.rhs(3.0, np.array([x_static, 0.0])), 0.0, atol=1e-14)


def test_poly7_and_the_dead_zone_give_different_steady_states():
    # with the defaults the dead-zone gear pair stays in contact (x > 1) while the polynomial, whose stiffness
    # near x = 1 is about half the dead zone's, is near resonance and swings far into the backlash
    steady = {}
    for backlash in ("poly7", "exact"):
        problem = get_problem("gear-pair", backlash=backlash)
        t = np.linspace(problem.settle_time, problem.t_end, 401)
        sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="DOP853", rtol=1e-8, atol=1e-10, t_eval=t)
        steady[backlash] = sol.y[0]
    assert steady["exact"].min() > 1.0 > steady["poly7"].min()
    assert np.max(np.abs(steady["poly7"] - steady["exact"])) > 0.5


def test_span_is_settling_plus_measured_mesh_periods():
    problem = get_problem("gear-pair:Omega=0.8,settle_periods=10,periods=4")
    period = 2 * math.pi / 0.8
    assert problem.t_span == (0.0, pytest.approx(14 * period))
    assert problem.settle_time == pytest.approx(10 * period)


def test_switching_events_are_the_kinks_of_the_exact_dead_zone():
    exact = get_problem("gear-pair", backlash="exact")
    assert [e.name for e in exact.switches] == ["drive_contact", "back_contact"]
    drive, back = exact.switches
    assert drive.fun(0.0, np.array([1.0, 0.3])) == 0 and back.fun(0.0, np.array([-1.0, 0.3])) == 0
    assert drive.fun(0.0, np.array([0.9, 0.0])) < 0 < drive.fun(0.0, np.array([1.1, 0.0]))
    assert get_problem("gear-pair", backlash="exact", locate_switches=False).switches == ()
    assert get_problem("gear-pair", backlash="poly7").switches == ()


def test_parameters_from_the_command_line_and_keywords_agree_and_bad_ones_are_named():
    by_spec = get_problem("gear-pair:backlash=poly7,Omega=0.8")
    by_keyword = get_problem("gear-pair", backlash="poly7", Omega=0.8)
    assert by_spec.fingerprint == by_keyword.fingerprint and by_spec.params["Omega"] == 0.8
    for bad, words in (({"backlash": "cubic"}, "allowed: poly7, exact"), ({"omega": 1.0}, "allowed: backlash"),
                       ({"contact_ratio": 2.5}, "must be in [1, 2]"), ({"Omega": 0.0}, "must be > 0"),
                       ({"fit_half_width": 0.8}, "kinks")):
        with pytest.raises(ValueError) as info:
            get_problem("gear-pair", **bad)
        assert words in str(info.value)
    assert all(isinstance(v, (float, int, str, bool)) for v in by_spec.params.values())

"""The spur gear pair of Wang & Wen (2006), eq. 8–9: one torsional degree of freedom with backlash,
time-varying mesh stiffness and transmission-error excitation.

    x'' + 2ζ x' + [1 + Σ_{j=1..5} B_j cos(j Ω_e τ + φ_j)] f(x)
        = F_m + F_aT cos(Ω_eT τ + φ_T) + F_ah Ω_eh² cos(Ω_eh τ + φ_h)

State ``y = [x, x']`` (``'`` is d/dτ). The backlash function ``f`` is either the exact dead zone of
eq. 8 (``backlash="exact"``) or the paper's odd polynomial of degree 7 (``backlash="poly7"``, eq. 9),
fitted here by least squares. The polynomial's linear coefficient is negative (a1 ≈ −0.155): it is not a
small perturbation of the dead zone, and the two models give visibly different responses.

Glossary (the paper's symbols; dimensional ones carry units)
------------------------------------------------------------
``τ = ω_n t``          dimensionless time; t in s.
``x = x̃ / b``          dynamic transmission error x̃ (m, along the line of action, eq. 3) over b.
``b``                  the half backlash (m). The paper calls b "tooth face width", but its dead zone
                       switches at x = ±1 (eq. 8), which holds only if b is half the backlash, as in
                       Kahraman & Singh (1990). We take b to be the half backlash.
``f(x)``               dimensionless backlash function: x − 1 (x > 1), 0 (|x| ≤ 1), x + 1 (x < −1).
``a1, a3, a5, a7``     the degree-7 odd polynomial standing in for f (eq. 9).
``I_p, I_g``           polar moments of inertia of pinion and gear (kg m²).
``R_p, R_g``           base radii (m).
``m_e``                equivalent mass I_p I_g / (I_p R_g² + I_g R_p²) (kg).
``k_m``                mean mesh stiffness (N/m); ``k_e(t) = k_m + Σ A_j cos(j ω_e t + φ_j)``.
``ω_n``                natural frequency sqrt(k_m / m_e) (rad/s).
``ζ``                  damping ratio c_e / (2 m_e ω_n).
``B_j, φ_j``           j-th mesh-stiffness harmonic A_j / k_m and its phase (rad).
``ε``                  involute contact ratio; one tooth pair is in contact for a fraction 2 − ε of
                       each mesh period, two pairs for ε − 1.
``r``                  stiffness ratio: double-contact over single-contact mesh stiffness.
``Ω = Ω_e = Ω_eh``     mesh frequency ω_mesh / ω_n (stiffness and transmission error vary at it).
``F_m``                mean load F / (k_m b), F = torque / R_p the mean mesh force (N).
``F_aT, Ω_eT, φ_T``    external load fluctuation F̃_aT / (k_m b), its frequency over ω_n, its phase.
``F_ah, φ_h``          transmission-error amplitude ẽ / b (ẽ in m) and its phase: e(t) = ẽ cos(ω_eh t + φ_h).

References: Y. X. Wang, J. M. Wen, "Gear method for solving differential equations of gear systems",
J. Phys.: Conf. Ser. 48 (2006) 143–148, eq. 1–9 and sec. 4.2; A. Kahraman, R. Singh, "Non-linear
dynamics of a spur gear pair", J. Sound Vib. 142 (1990) 49–75, and "Interactions between time-varying
mesh stiffness and clearance non-linearities in a geared system", J. Sound Vib. 146 (1991) 135–156;
ISO 6336-1 (mesh stiffness c', c_γα); ISO/TR 10064-2 (minimum backlash).

What the paper leaves open, and what we assume for its example (sec. 4.2: 50 teeth, module 3 mm, face
width 20 mm, 3000 rpm, mesh period 0.0004 s), each in :data:`PAPER_GEAR`:

* both gears have 50 teeth (a unit ratio, the paper names one tooth count), a 20° pressure angle and
  standard full-depth teeth (addendum = one module, no profile shift), so ε follows from the geometry;
* the inertias are those of solid steel discs of the pitch diameter and the face width (ρ = 7850 kg/m³);
* the mesh stiffness is ISO 6336-1's rule of thumb k_m = c' (0.75 ε + 0.25) × face width, with
  c' = 14 N/(mm µm); the rectangular stiffness wave has r = 1.75, the ratio for which its mean is
  exactly that rule (mean = k_single (1 + (r − 1)(ε − 1)));
* the half backlash is half of ISO/TR 10064-2's minimum normal backlash (2/3)(0.06 + 0.0005 a + 0.03 m) mm
  for the centre distance a = 150 mm: b = 75 µm;
* ζ = 0.05 and F_m = 0.1, the values of the literature that follows Kahraman & Singh; the torque is the
  one that gives F_m = 0.1 (≈ 232 N m on the pinion);
* the transmission-error amplitude is ẽ = 2 µm (an engineering estimate for ground gears of ISO 1328
  grade 5–6), F_aT = 0, and all phases are 0;
* the response starts at rest in the middle of the backlash, x(0) = x'(0) = 0, and is settled for
  ``settle_periods`` mesh periods before the ``periods`` (the paper's Figure 3 shows four) that are
  measured.

The reference is computed (:data:`REFERENCE_SOLVERS`). The problem is nonstiff: at rtol 1e-6 SciPy's
RK45 needs fewer right-hand side calls than its BDF, which takes about five times as many steps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gear_harness.core import Event, Parameter, Problem, ProblemFactory, SecondOrderForm
from gear_harness.references import ComputedReferenceSpec
from gear_harness.validate import bounded

#: the number of mesh-stiffness harmonics in eq. 9
PAPER_HARMONICS = 5
#: the literature's damping ratio and mean load (Kahraman & Singh 1990, 1991 and the work that follows)
ZETA_LITERATURE = 0.05
FM_LITERATURE = 0.1
#: the grid x = −3 : 0.01 : 3 on which the degree-7 polynomial is fitted to the dead zone
FIT_HALF_WIDTH = 3.0
FIT_STEP = 0.01
#: ISO 6336-1 rule of thumb: single-pair stiffness c' = 14 N/(mm µm), here in N/m per m of face width
ISO_SINGLE_STIFFNESS = 14.0e9
#: ISO 6336-1: c_γα = c' (CGAMMA_SLOPE ε_α + CGAMMA_OFFSET)
CGAMMA_SLOPE = 0.75
CGAMMA_OFFSET = 0.25
#: the double/single stiffness ratio whose rectangular wave has ISO 6336-1's mean c_γα (see the module doc)
ISO_STIFFNESS_RATIO = 1.0 + CGAMMA_SLOPE
STEEL_DENSITY = 7850.0  # kg/m³
#: the addendum of standard full-depth teeth, in modules
ADDENDUM_COEFFICIENT = 1.0
#: mesh periods of settling before the measured ones: with the defaults, the response is then within
#: 3e-5 (exact dead zone) and 1e-8 (poly7) of its periodic steady state
SETTLE_PERIODS = 40
#: mesh periods measured, as in the paper's Figure 3
MEASURED_PERIODS = 4
#: the computed reference: the problem is smooth (poly7) or piecewise smooth (exact) and nonstiff, so an
#: explicit Runge-Kutta pair and an Adams code, with Radau IIA in case CVODE is not installed
REFERENCE_SOLVERS = (("scipy-dop853", 1e-13), ("cvode-adams", 1e-12), ("scipy-lsoda", 1e-12), ("scipy-radau", 1e-12))
#: the paper's example (sec. 4.2): tooth count (both gears, and the mesh periods per shaft turn), module (m),
#: face width (m), speed (rpm)
PAPER_TEETH = 50
PAPER_MODULE = 3e-3
PAPER_FACE_WIDTH = 20e-3
PAPER_SPEED = 3000.0
#: our assumptions for it: pressure angle (degrees), transmission-error amplitude ẽ (m)
PAPER_PRESSURE_ANGLE = 20.0
PAPER_TE_AMPLITUDE = 2e-6


class FitIntervalWarning(RuntimeWarning):
    """The poly7 backlash was evaluated outside the interval its polynomial was fitted on."""


# ---------------------------------------------------------------------------------------------
# Backlash: the dead zone and its degree-7 polynomial fit
# ---------------------------------------------------------------------------------------------


def dead_zone(x):
    """The exact backlash function of eq. 8, f(x) = x − clip(x, −1, 1), for a scalar or an array."""
    return x - np.clip(x, -1.0, 1.0)


@dataclass(frozen=True)
class Poly7Fit:
    """f(x) ≈ a1 x + a3 x³ + a5 x⁵ + a7 x⁷, fitted to the dead zone on x = −half_width : step : half_width.

    ``max_error`` is max |poly − dead zone| on the fit grid (it sits at the kinks x = ±1).
    """

    a1: float
    a3: float
    a5: float
    a7: float
    half_width: float
    step: float
    max_error: float

    @property
    def coefficients(self) -> tuple[float, float, float, float]:
        return (self.a1, self.a3, self.a5, self.a7)

    def value(self, x):
        """The polynomial at ``x`` (scalar or array), by Horner's rule in x²."""
        s = x * x
        return x * (self.a1 + s * (self.a3 + s * (self.a5 + s * self.a7)))

    def slope(self, x):
        """The polynomial's derivative at ``x``."""
        s = x * x
        return self.a1 + s * (3.0 * self.a3 + s * (5.0 * self.a5 + s * 7.0 * self.a7))


def fit_grid(half_width: float, step: float) -> np.ndarray:
    """The points −half_width, −half_width + step, … up to half_width (MATLAB's colon ``−L:step:L``)."""
    count = math.floor(2.0 * half_width / step + 1e-9) + 1
    return -half_width + step * np.arange(count)


@functools.cache
def fit_poly7(half_width: float = FIT_HALF_WIDTH, step: float = FIT_STEP) -> Poly7Fit:
    """The unweighted discrete least-squares fit of a1 x + a3 x³ + a5 x⁵ + a7 x⁷ to the dead zone.

    On the default grid x = −3 : 0.01 : 3 it reproduces the published degree-7 table
    a1 = −0.15549, a3 = 0.283301, a5 = −0.036636, a7 = 0.001712 to its printed digits.
    """
    x = fit_grid(half_width, step)
    basis = np.column_stack([x, x**3, x**5, x**7])
    target = dead_zone(x)
    coefficients, *_ = np.linalg.lstsq(basis, target, rcond=None)
    a1, a3, a5, a7 = (float(c) for c in coefficients)
    max_error = float(np.max(np.abs(basis @ coefficients - target)))
    return Poly7Fit(a1, a3, a5, a7, half_width=half_width, step=step, max_error=max_error)


# ---------------------------------------------------------------------------------------------
# Mesh stiffness: the rectangular single/double contact wave and its Fourier harmonics
# ---------------------------------------------------------------------------------------------


def stiffness_harmonics(
    contact_ratio: float, stiffness_ratio: float, count: int = PAPER_HARMONICS
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``(B, φ)``: the first ``count`` harmonics of the rectangular mesh-stiffness wave, over its mean.

    Over one mesh period θ = Ω_e τ ∈ [0, 2π), which starts as a new tooth pair comes into contact, the
    stiffness is r k_s (two pairs in contact) for θ < 2π(ε − 1) and k_s (one pair) after.
    Its mean is k_m = k_s (1 + (r − 1)(ε − 1)), and
    k(θ) / k_m = 1 + Σ_j B_j cos(j θ + φ_j) with B_j ≥ 0 and φ_j in (−π, π]:
    the complex coefficient of e^{ijθ} is c_j = κ e^{−iπjd} sin(πjd) / (πj), d = ε − 1,
    κ = (r − 1) / (1 + (r − 1) d), and B_j = 2 |c_j|, φ_j = arg c_j.
    """
    d = contact_ratio - 1.0
    kappa = (stiffness_ratio - 1.0) / (1.0 + (stiffness_ratio - 1.0) * d)
    amplitudes, phases = [], []
    for j in range(1, count + 1):
        c = kappa * np.exp(-1j * math.pi * j * d) * math.sin(math.pi * j * d) / (math.pi * j)
        amplitudes.append(2.0 * abs(c))
        phases.append(float(np.angle(c)) if c != 0 else 0.0)
    return tuple(amplitudes), tuple(phases)


# ---------------------------------------------------------------------------------------------
# From dimensional gear data to the dimensionless parameters
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GearData:
    """A spur gear pair in SI units (angles in degrees, speed in rpm of the pinion).

    ``inertia_pinion``/``inertia_gear`` ``None``: solid discs of the pitch diameter and the face width
    of density ``density``. ``mesh_stiffness`` ``None``: ISO 6336-1's rule of thumb
    c' (0.75 ε + 0.25) × face width. ``torque`` acts on the pinion; ``te_amplitude`` is ẽ of
    e(t) = ẽ cos(ω_mesh t + φ_h); ``half_backlash`` is b.
    """

    teeth_pinion: int
    teeth_gear: int
    module: float
    face_width: float
    pressure_angle: float
    speed: float
    torque: float
    half_backlash: float
    te_amplitude: float
    damping_ratio: float = ZETA_LITERATURE
    stiffness_ratio: float = ISO_STIFFNESS_RATIO
    inertia_pinion: float | None = None
    inertia_gear: float | None = None
    density: float = STEEL_DENSITY
    mesh_stiffness: float | None = None

    @property
    def centre_distance(self) -> float:
        return self.module * (self.teeth_pinion + self.teeth_gear) / 2.0

    def pitch_radius(self, teeth: int) -> float:
        return self.module * teeth / 2.0

    def base_radius(self, teeth: int) -> float:
        return self.pitch_radius(teeth) * math.cos(math.radians(self.pressure_angle))

    @property
    def contact_ratio(self) -> float:
        """The involute contact ratio of standard full-depth teeth on the standard centre distance."""
        alpha = math.radians(self.pressure_angle)
        # the length of the path of contact over the base pitch; each tip circle contributes the tangent
        # length from its base circle
        tangent_lengths = 0.0
        for teeth in (self.teeth_pinion, self.teeth_gear):
            tip = self.pitch_radius(teeth) + ADDENDUM_COEFFICIENT * self.module
            tangent_lengths += math.sqrt(tip**2 - self.base_radius(teeth) ** 2)
        base_pitch = math.pi * self.module * math.cos(alpha)
        return (tangent_lengths - self.centre_distance * math.sin(alpha)) / base_pitch

    def disc_inertia(self, teeth: int) -> float:
        """The polar moment of inertia ½ ρ π r⁴ w of a solid disc of the pitch radius r and face width w."""
        return 0.5 * self.density * math.pi * self.pitch_radius(teeth) ** 4 * self.face_width


@dataclass(frozen=True)
class Dimensionless:
    """The dimensionless parameters of a :class:`GearData`, with the scales that convert back.

    ``omega_n`` (rad/s) and ``half_backlash`` (m) turn τ and x into seconds and micrometres.
    """

    Omega: float
    zeta: float
    Fm: float
    Fah: float
    contact_ratio: float
    stiffness_ratio: float
    omega_n: float
    half_backlash: float
    equivalent_mass: float
    mesh_stiffness: float
    mesh_period: float

    def seconds(self, tau):
        """Dimensional time t = τ / ω_n (s)."""
        return tau / self.omega_n

    def micrometres(self, x):
        """Dimensional transmission error x b (µm)."""
        return x * self.half_backlash * 1e6

    def as_params(self) -> dict[str, float]:
        """The parameters of the ``gear-pair`` factory that these values set."""
        return {
            "Omega": self.Omega,
            "zeta": self.zeta,
            "Fm": self.Fm,
            "Fah": self.Fah,
            "contact_ratio": self.contact_ratio,
            "stiffness_ratio": self.stiffness_ratio,
        }


def dimensionless(gear: GearData) -> Dimensionless:
    """Wang & Wen's nondimensionalization (eq. 4 → 8) of ``gear``.

    m_e = I_p I_g / (I_p R_g² + I_g R_p²) with base radii, ω_n = sqrt(k_m / m_e), Ω = ω_mesh / ω_n
    with ω_mesh = 2π z_p n / 60, F_m = (torque / R_p) / (k_m b), F_ah = ẽ / b.
    """
    epsilon = gear.contact_ratio
    r_p = gear.base_radius(gear.teeth_pinion)
    r_g = gear.base_radius(gear.teeth_gear)
    i_p = gear.inertia_pinion if gear.inertia_pinion is not None else gear.disc_inertia(gear.teeth_pinion)
    i_g = gear.inertia_gear if gear.inertia_gear is not None else gear.disc_inertia(gear.teeth_gear)
    k_m = (
        gear.mesh_stiffness
        if gear.mesh_stiffness is not None
        else ISO_SINGLE_STIFFNESS * (CGAMMA_SLOPE * epsilon + CGAMMA_OFFSET) * gear.face_width
    )
    m_e = i_p * i_g / (i_p * r_g**2 + i_g * r_p**2)
    omega_n = math.sqrt(k_m / m_e)
    omega_mesh = 2.0 * math.pi * gear.teeth_pinion * gear.speed / 60.0
    return Dimensionless(
        Omega=omega_mesh / omega_n,
        zeta=gear.damping_ratio,
        Fm=gear.torque / r_p / (k_m * gear.half_backlash),
        Fah=gear.te_amplitude / gear.half_backlash,
        contact_ratio=epsilon,
        stiffness_ratio=gear.stiffness_ratio,
        omega_n=omega_n,
        half_backlash=gear.half_backlash,
        equivalent_mass=m_e,
        mesh_stiffness=k_m,
        mesh_period=2.0 * math.pi / omega_mesh,
    )


def iso_minimum_backlash(centre_distance: float, module: float) -> float:
    """ISO/TR 10064-2's minimum normal backlash (2/3)(0.06 + 0.0005 a + 0.03 m) mm, in m (a, m in m)."""
    return (2.0 / 3.0) * (0.06 + 0.0005 * centre_distance * 1e3 + 0.03 * module * 1e3) * 1e-3


def _paper_gear() -> GearData:
    """The example of Wang & Wen sec. 4.2 with the assumptions of the module docstring."""
    gear = GearData(
        teeth_pinion=PAPER_TEETH,
        teeth_gear=PAPER_TEETH,
        module=PAPER_MODULE,
        face_width=PAPER_FACE_WIDTH,
        pressure_angle=PAPER_PRESSURE_ANGLE,
        speed=PAPER_SPEED,
        torque=1.0,
        half_backlash=0.5 * iso_minimum_backlash(PAPER_MODULE * PAPER_TEETH, PAPER_MODULE),
        te_amplitude=PAPER_TE_AMPLITUDE,
    )
    # F_m is proportional to the torque: scale the unit torque to the literature's F_m
    return dataclasses.replace(gear, torque=FM_LITERATURE / dimensionless(gear).Fm)


#: the paper's example (sec. 4.2) with our assumptions, and its dimensionless values and scales
PAPER_GEAR = _paper_gear()
PAPER = dimensionless(PAPER_GEAR)


# ---------------------------------------------------------------------------------------------
# The problem
# ---------------------------------------------------------------------------------------------


def switching_events() -> tuple[Event, Event]:
    """The kinks of the exact dead zone: x = 1 (drive-side contact) and x = −1 (back-side contact)."""
    return (
        Event("drive_contact", lambda t, y: y[0] - 1.0),
        Event("back_contact", lambda t, y: y[0] + 1.0),
    )


@dataclass(frozen=True, eq=False)
class GearPairProblem(Problem):
    """A :class:`~gear_harness.core.Problem` that also carries what the gear pair is built from.

    ``switches`` (a field of every Problem): with ``backlash="exact"`` and ``locate_switches``, the zeros
    x = ±1 where f has a kink; the computed reference stops at each and restarts from the state there,
    so that no step carries the kink in its history. Empty otherwise.
    ``poly7``: the fit used with ``backlash="poly7"`` (``None`` with the exact dead zone).
    ``stiffness_B``/``stiffness_phi``: the mesh-stiffness harmonics B_j, φ_j.
    ``settle_time``: τ where the measured mesh periods begin.
    """

    poly7: Poly7Fit | None = None
    stiffness_B: tuple[float, ...] = ()
    stiffness_phi: tuple[float, ...] = ()
    settle_time: float = 0.0


def _backlash_functions(fit: Poly7Fit | None) -> tuple[Callable[[float], float], Callable[[float], float]]:
    """``(f, f')`` as fast scalar functions: the exact dead zone (``fit`` None) or the polynomial ``fit``,
    which warns (:class:`FitIntervalWarning`) when evaluated outside its fit interval."""
    if fit is None:
        # min/max rather than dead_zone(): np.clip costs more than the rest of a scalar rhs call
        return (lambda x: x - min(max(x, -1.0), 1.0)), (lambda x: 1.0 if abs(x) > 1.0 else 0.0)
    limit = fit.half_width
    message = (
        f"gear-pair (backlash=poly7): |x| > {limit:g}, outside the interval the polynomial was fitted on; "
        "it does not model the backlash there"
    )

    def value(x: float) -> float:
        if abs(x) > limit:
            warnings.warn(message, FitIntervalWarning, stacklevel=2)
        return fit.value(x)

    return value, fit.slope


def build(
    backlash: str,
    locate_switches: bool,
    Omega: float,
    zeta: float,
    Fm: float,
    Fah: float,
    FaT: float,
    OmegaT: float,
    phiT: float,
    phih: float,
    contact_ratio: float,
    stiffness_ratio: float,
    harmonics: int,
    fit_half_width: float,
    fit_step: float,
    settle_periods: int,
    periods: int,
    x0: float,
    v0: float,
) -> GearPairProblem:
    """The gear pair of eq. 9 (``backlash="poly7"``) or eq. 8 (``"exact"``), on settling plus measured
    mesh periods; the parameters are those of :data:`gear_pair`."""
    fit = fit_poly7(fit_half_width, fit_step) if backlash == "poly7" else None
    f, f_slope = _backlash_functions(fit)
    B, phi = stiffness_harmonics(contact_ratio, stiffness_ratio, harmonics)
    stiffness_terms = tuple(zip([j * Omega for j in range(1, harmonics + 1)], B, phi, strict=True))
    two_zeta = 2.0 * zeta
    te_force = Fah * Omega * Omega

    def stiffness(tau: float) -> float:
        return 1.0 + sum(b_j * math.cos(w_j * tau + p_j) for w_j, b_j, p_j in stiffness_terms)

    def acceleration(tau: float, x: float, v: float) -> float:
        load = Fm + FaT * math.cos(OmegaT * tau + phiT) + te_force * math.cos(Omega * tau + phih)
        return load - two_zeta * v - stiffness(tau) * f(x)

    def rhs(t, y):
        return np.array([y[1], acceleration(t, y[0], y[1])])

    def jac(t, y):
        return np.array([[0.0, 1.0], [-stiffness(t) * f_slope(y[0]), -two_zeta]])

    def accel(t, x, v):
        return np.array([acceleration(t, x[0], v[0])])

    def symbolic(ops, t, y):
        # the rhs of the poly7 model term by term (the exact dead zone has none: its kinks need events)
        x, v = y[0], y[1]
        s = x * x
        backlash = x * (fit.a1 + s * (fit.a3 + s * (fit.a5 + s * fit.a7)))
        stiffness = 1.0 + sum(b_j * ops.cos(w_j * t + p_j) for w_j, b_j, p_j in stiffness_terms)
        load = Fm + FaT * ops.cos(OmegaT * t + phiT) + te_force * ops.cos(Omega * t + phih)
        return [v, load - two_zeta * v - stiffness * backlash]

    period = 2.0 * math.pi / Omega
    settle_time = settle_periods * period
    if fit is None:
        model = "exact dead zone (eq. 8)"
    else:
        model = (
            f"poly7 (eq. 9) a1={fit.a1:.6g}, a3={fit.a3:.6g}, a5={fit.a5:.6g}, a7={fit.a7:.6g} "
            f"(least squares on x = ±{fit.half_width:g} step {fit.step:g}, max error {fit.max_error:.4g})"
        )
    harmonics_text = ", ".join(f"{b:.4g}∠{p:.4g}" for b, p in zip(B, phi, strict=True)) or "none"
    params = {
        "backlash": backlash,
        "locate_switches": locate_switches,
        "Omega": Omega,
        "zeta": zeta,
        "Fm": Fm,
        "Fah": Fah,
        "FaT": FaT,
        "OmegaT": OmegaT,
        "phiT": phiT,
        "phih": phih,
        "contact_ratio": contact_ratio,
        "stiffness_ratio": stiffness_ratio,
        "harmonics": harmonics,
        "fit_half_width": fit_half_width,
        "fit_step": fit_step,
        "settle_periods": settle_periods,
        "periods": periods,
        "x0": x0,
        "v0": v0,
    }
    return GearPairProblem(
        name="gear-pair",
        rhs=rhs,
        jac=jac,
        y0=np.array([x0, v0]),
        t_span=(0.0, settle_time + periods * period),
        stiff=False,
        tags=frozenset({"nonstiff", "paper", "computed-reference"}),
        reference=ComputedReferenceSpec(
            solvers=REFERENCE_SOLVERS,
            source=(
                "nonstiff: explicit Runge-Kutta and Adams"
                if fit is not None
                else "restarted at every crossing of the kinks x = ±1" if locate_switches
                else "the solvers step across the kinks x = ±1 without restarting there"
            ),
        ),
        description=(
            f"spur gear pair with backlash, {model}; Ω={Omega:.6g}, ζ={zeta:g}, F_m={Fm:g}, F_ah={Fah:.6g}, "
            f"F_aT={FaT:g}; stiffness harmonics B_j∠φ_j = {harmonics_text} (ε={contact_ratio:.6g}, "
            f"r={stiffness_ratio:g}); {settle_periods} settling + {periods} measured mesh periods"
        ),
        citation="Wang & Wen (2006), eq. 8–9 and sec. 4.2; Kahraman & Singh, J. Sound Vib. 142 (1990), 146 (1991)",
        second_order=SecondOrderForm(accel=accel, n_dof=1),
        atol_for=lambda rtol: 1e-2 * rtol,
        params=params,
        component_names=("x", "x_dot"),
        switches=switching_events() if fit is None and locate_switches else (),
        symbolic=symbolic if fit is not None else None,
        poly7=fit,
        stiffness_B=B,
        stiffness_phi=phi,
        settle_time=settle_time,
    )


#: the most cycles of the problem's fastest term (the natural frequency 1, the top stiffness harmonic
#: harmonics × Ω, or Ω_T) a span may hold: at 2000 (the worst case, Ω = 0.05 undamped) SciPy's RK45 at rtol
#: 1e-10 takes 2.2e5 steps and the reference (DOP853 at 1e-13) 8e4 steps, about ten seconds each, well inside
#: RunOptions.max_steps
MAX_CYCLES = 2000
#: the range of Ω: from a quasi-static mesh (0.05: the response follows the load) to a mesh frequency a
#: hundred times the natural one; the literature's sweeps (Kahraman & Singh) lie well inside
OMEGA_RANGE = (0.05, 100.0)
#: |x0|, |v0|, |F_m| at most a few half backlashes: the poly7 fit covers |x| ≤ 3 by default, and beyond it the
#: degree-7 term makes the oscillation ever faster
STATE_LIMIT = 3.0
TWO_PI = 2.0 * math.pi


def _single_double_contact(value: float) -> str | None:
    return None if 1.0 <= value <= 2.0 else "must be in [1, 2] (one or two tooth pairs in contact)"


def _feasible_span(values: dict) -> str | None:
    """The factory's check: the settling and measured mesh periods at Ω hold at most :data:`MAX_CYCLES`
    cycles of the fastest term."""
    omega, settle, periods = values["Omega"], values["settle_periods"], values["periods"]
    harmonics = values["harmonics"]
    terms = {"the natural frequency 1": 1.0,
             f"the top stiffness harmonic, harmonics={harmonics} × Omega": omega * max(1, harmonics),
             f"OmegaT={values['OmegaT']!r}": values["OmegaT"]}
    fastest_name, fastest = max(terms.items(), key=lambda item: item[1])
    cycles = (settle + periods) * fastest / omega
    if cycles <= MAX_CYCLES:
        return None
    most = max(1, math.floor(MAX_CYCLES * omega / fastest))
    return (f"settle_periods={settle} + periods={periods} mesh periods at Omega={omega!r} span "
            f"{(settle + periods) * TWO_PI / omega:.4g} time units, {cycles:.0f} cycles of the fastest term "
            f"({fastest_name}), more than a solve can take; allowed: at most {MAX_CYCLES} cycles, here "
            f"settle_periods + periods ≤ {most} (or a larger Omega, or fewer harmonics)")


gear_pair = ProblemFactory(
    name="gear-pair",
    build=build,
    parameters=(
        Parameter("backlash", "poly7", str, "backlash model: poly7 (the paper's eq. 9) or the exact dead zone",
                  choices=("poly7", "exact")),
        Parameter("locate_switches", True, bool,
                  "backlash=exact: give the kinks x = ±1 as switches, where the reference restarts (not with poly7)"),
        Parameter("Omega", PAPER.Omega, float,
                  "mesh frequency over natural frequency, Ω = Ω_e = Ω_eh (default: the paper's example)",
                  check=bounded("Omega", *OMEGA_RANGE, why="from a quasi-static mesh to 100 times the natural "
                                "frequency")),
        Parameter("zeta", ZETA_LITERATURE, float, "damping ratio ζ",
                  check=bounded("zeta", 0.0, 10.0, why="undamped to heavily overdamped")),
        Parameter("Fm", FM_LITERATURE, float, "mean load F_m = F / (k_m b)",
                  check=bounded("Fm", -STATE_LIMIT, STATE_LIMIT, why="a static deflection of a few half backlashes")),
        Parameter("Fah", PAPER.Fah, float, "transmission-error amplitude F_ah = ẽ / b (default: the paper's example)",
                  check=bounded("Fah", 0.0, 1.0, why="an amplitude, at most the half backlash")),
        Parameter("FaT", 0.0, float, "external load fluctuation F_aT",
                  check=bounded("FaT", 0.0, STATE_LIMIT, why="an amplitude of a few half backlashes")),
        Parameter("OmegaT", PAPER.Omega / PAPER_TEETH, float,
                  "frequency Ω_eT of the external load (default: the pinion's shaft frequency Ω / 50)",
                  check=bounded("OmegaT", 0.0, OMEGA_RANGE[1], why="at most 100 times the natural frequency")),
        Parameter("phiT", 0.0, float, "phase φ_T of the external load, rad",
                  check=bounded("phiT", -TWO_PI, TWO_PI, labels=("-2π", "2π"),
                                why="a phase in rad; add or subtract 2π")),
        Parameter("phih", 0.0, float, "phase φ_h of the transmission error, rad",
                  check=bounded("phih", -TWO_PI, TWO_PI, labels=("-2π", "2π"),
                                why="a phase in rad; add or subtract 2π")),
        Parameter("contact_ratio", PAPER.contact_ratio, float,
                  "contact ratio ε of the rectangular stiffness wave (default: the paper's example)",
                  check=_single_double_contact),
        Parameter("stiffness_ratio", ISO_STIFFNESS_RATIO, float,
                  "double- over single-contact stiffness r (1.75 matches ISO 6336-1's mean)",
                  check=bounded("stiffness_ratio", 1.0, 3.0, why="two pairs in contact are at least as stiff as "
                                "one and at most three times; the truncated stiffness series then stays positive")),
        Parameter("harmonics", PAPER_HARMONICS, int, "number of stiffness harmonics (0: constant stiffness)",
                  check=bounded("harmonics", 0, 50)),
        Parameter("fit_half_width", FIT_HALF_WIDTH, float, "poly7 is fitted on [-fit_half_width, fit_half_width]",
                  check=bounded("fit_half_width", 1.0, 10.0, low_open=True,
                                why="the fit interval must contain the kinks x = ±1")),
        Parameter("fit_step", FIT_STEP, float, "spacing of the poly7 fit grid",
                  check=bounded("fit_step", 1e-4, 0.5, why="a grid of at least 5 points on [-1, 1] and at most "
                                "2e5 in all")),
        Parameter("settle_periods", SETTLE_PERIODS, int, "mesh periods before the measured ones",
                  check=bounded("settle_periods", 0, 1000)),
        Parameter("periods", MEASURED_PERIODS, int, "mesh periods measured (the paper's Figure 3 shows 4)",
                  check=bounded("periods", 1, 1000)),
        Parameter("x0", 0.0, float, "x(0); 0 is the middle of the backlash",
                  check=bounded("x0", -STATE_LIMIT, STATE_LIMIT, why="in half backlashes")),
        Parameter("v0", 0.0, float, "x'(0)",
                  check=bounded("v0", -STATE_LIMIT, STATE_LIMIT, why="in half backlashes per time unit")),
    ),
    summary="the paper's spur gear pair with backlash and time-varying mesh stiffness (Wang & Wen 2006, eq. 9)",
    check=_feasible_span,
)

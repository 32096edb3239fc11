"""Seven stiff problems of the IVP Test Set, exactly as its Fortran problem files define them.

Source: F. Mazzia and C. Magherini, *Test Set for Initial Value Problem Solvers*, release 2.4,
Department of Mathematics, University of Bari and INdAM, Research Unit of Bari, February 2008,
http://www.dm.uniba.it/~testset/. Every right-hand side (``feval``), Jacobian (``jeval``), initial
value (``init``), end time (``prob``) and reference value (``solut``) below is copied from the
problem's Fortran file, named in its ``citation``; the test set's symbol names are kept (``y(i)``
becomes ``y[i-1]`` or ``yi``, rate constants keep their names; POLLU's Jacobian keeps the Fortran's
1-based indices so that it reads line by line against ``jeval``). The files were read from the
public copies in ``volpatto/pside`` (``problems/HIRES/hires.f``, ``problems/VdPol/vdpol.f``,
``problems/VdPol/vdpolm.f``, ``problems/Pollution/pollu.f``) and ``liuqx315/Multiscale-pattern``
(``sundials_extensions/regression/{rober,orego,e5}.f``, whose ``feval``, ``jeval`` and ``solut`` are
marked untouched by that copy's editor).

The published reference values were computed by the test set's authors with RADAU or RADAU5 at
rtol = atol = h0 = 1.1e-18 and uround 1.01e-19 (atol = 1.1e-40 for OREGO and E5); each reference's
``source`` quotes the machine and precision its ``solut`` names.

Suggested absolute tolerances (``atol_for``) are ``rtol`` times a per-component floor (named
``*_ATOL_FLOOR``): the magnitude below which a component is not controlled relatively. They were
chosen so that SciPy's Radau at rtol 1e-10 agrees with the published values to 9 or more significant
digits on every problem except E5 (whose y2, y3 end near 1e-22, where rounding errors made near 1e-10
dominate; see its description). The published values are given to 16 digits; their error is not stated by the
source, and is taken as 0 except for E5, where the values themselves violate a linear invariant.
"""

from __future__ import annotations

import numpy as np

from gear_harness.core import Problem, PublishedReference

TESTSET = "IVP Test Set (Mazzia & Magherini, release 2.4, 2008)"
TESTSET_CITATION = (
    "F. Mazzia and C. Magherini, Test Set for Initial Value Problem Solvers, release 2.4, University of Bari "
    "and INdAM, February 2008, http://www.dm.uniba.it/~testset/"
)
TESTSET_TAGS = frozenset({"stiff", "published-reference", "ivp-testset"})


def _testset_problem(
    *,
    name: str,
    fortran: str,
    rhs,
    jac,
    y0: list[float],
    t_end: float,
    y_end: tuple[float, ...],
    solut_note: str,
    atol_floor: np.ndarray | float,
    description: str,
    original: str,
    published_error: float = 0.0,
    symbolic=None,
) -> Problem:
    """A test-set problem on ``[0, t_end]`` whose ``solut`` gives ``y_end``; ``fortran`` names the file."""
    floor = np.array(atol_floor, dtype=float) if np.ndim(atol_floor) else float(atol_floor)
    return Problem(
        name=name,
        rhs=rhs,
        jac=jac,
        y0=np.array(y0, dtype=float),
        t_span=(0.0, t_end),
        stiff=True,
        tags=TESTSET_TAGS,
        reference=PublishedReference(
            y_end=tuple(float(v) for v in y_end),
            source=f"{TESTSET}, subroutine solut of {fortran} ({solut_note})",
            published_error=published_error,
        ),
        description=description,
        citation=f"{original}; definition, Jacobian and reference values: {TESTSET_CITATION}, problem file {fortran}",
        atol_for=lambda rtol: rtol * floor,
        symbolic=symbolic,
    )


_RADAU_ALPHA = "RADAU in double precision on an Alphaserver DS20E, uround 1.01e-19, rtol = atol = h0 = 1.1e-18"
_RADAU_ALPHA_TINY_ATOL = (
    "RADAU in double precision on an Alphaserver DS20E, uround 1.01e-19, rtol = h0 = 1.1e-18, atol = 1.1e-40"
)
_RADAU5_CRAY = "RADAU5 in true double precision on a Cray C90, uround 1.01e-19, rtol = atol = h0 = 1.1e-18"


# ---------------------------------------------------------------------------------------------
# ROBER: Robertson's chemical reaction (rober.f)
# ---------------------------------------------------------------------------------------------

ROBER_K1, ROBER_K2, ROBER_K3 = 0.04, 3.0e7, 1.0e4  # rates of A → B, 2B → B + C, B + C → A + C
#: y1 ends near 2e-8 and y2 (peak 3.6e-5) near 8e-14: each floor lies far below its component's end value
ROBER_ATOL_FLOOR = np.array([1e-14, 1e-20, 1e-10])


def _rober_rhs(t, y):
    y1, y2, y3 = y
    return np.array(
        [
            -ROBER_K1 * y1 + ROBER_K3 * y2 * y3,
            ROBER_K1 * y1 - ROBER_K3 * y2 * y3 - ROBER_K2 * y2**2,
            ROBER_K2 * y2**2,
        ]
    )


def _rober_symbolic(ops, t, y):
    y1, y2, y3 = y
    return [
        -ROBER_K1 * y1 + ROBER_K3 * y2 * y3,
        ROBER_K1 * y1 - ROBER_K3 * y2 * y3 - ROBER_K2 * y2**2,
        ROBER_K2 * y2**2,
    ]


def _rober_jac(t, y):
    _y1, y2, y3 = y
    return np.array(
        [
            [-ROBER_K1, ROBER_K3 * y3, ROBER_K3 * y2],
            [ROBER_K1, -ROBER_K3 * y3 - 2.0 * ROBER_K2 * y2, -ROBER_K3 * y2],
            [0.0, 2.0 * ROBER_K2 * y2, 0.0],
        ]
    )


rober = _testset_problem(
    name="rober",
    fortran="rober.f (rober.F,v 1.2 2006/10/02)",
    rhs=_rober_rhs,
    jac=_rober_jac,
    symbolic=_rober_symbolic,
    y0=[1.0, 0.0, 0.0],
    t_end=1.0e11,
    y_end=(0.2083340149701255e-07, 0.8333360770334713e-13, 0.9999999791665050e00),
    solut_note=_RADAU_ALPHA,
    atol_floor=ROBER_ATOL_FLOOR,
    description=(
        "Robertson's autocatalytic reaction, 3 species, on [0, 1e11]: a fast initial transient of y2 "
        "(peak 3.6e-5) and a long slow decay; y1 ends near 2e-8 and y2 near 8e-14, so the suggested atol "
        "is per component (rtol x [1e-14, 1e-20, 1e-10])"
    ),
    original=(
        "H. H. Robertson, The solution of a set of reaction rate equations, in J. Walsh (ed.), Numerical "
        "Analysis: An Introduction, Academic Press 1966, pp. 178-182"
    ),
)


# ---------------------------------------------------------------------------------------------
# HIRES: high irradiance responses of photomorphogenesis (hires.f)
# ---------------------------------------------------------------------------------------------

HIRES_K_PLUS = 280.0  # the only nonlinear rate, of y6 + y8 → y7 (the test set's k+)
#: the components end between 6e-5 and 6e-3
HIRES_ATOL_FLOOR = 1e-6


def _hires_rhs(t, y):
    y1, y2, y3, y4, y5, y6, y7, y8 = y
    f7 = HIRES_K_PLUS * y6 * y8 - 1.81 * y7
    return np.array(
        [
            -1.71 * y1 + 0.43 * y2 + 8.32 * y3 + 0.0007,
            1.71 * y1 - 8.75 * y2,
            -10.03 * y3 + 0.43 * y4 + 0.035 * y5,
            8.32 * y2 + 1.71 * y3 - 1.12 * y4,
            -1.745 * y5 + 0.43 * (y6 + y7),
            -HIRES_K_PLUS * y6 * y8 + 0.69 * y4 + 1.71 * y5 - 0.43 * y6 + 0.69 * y7,
            f7,
            -f7,
        ]
    )


def _hires_jac(t, y):
    y6, y8 = y[5], y[7]
    dfdy = np.zeros((8, 8))
    dfdy[0, :3] = -1.71, 0.43, 8.32
    dfdy[1, :2] = 1.71, -8.75
    dfdy[2, 2:5] = -10.03, 0.43, 0.035
    dfdy[3, 1:4] = 8.32, 1.71, -1.12
    dfdy[4, 4:7] = -1.745, 0.43, 0.43
    dfdy[5, 3:8] = 0.69, 1.71, -HIRES_K_PLUS * y8 - 0.43, 0.69, -HIRES_K_PLUS * y6
    dfdy[6, 5:8] = HIRES_K_PLUS * y8, -1.81, HIRES_K_PLUS * y6
    dfdy[7, 5:8] = -HIRES_K_PLUS * y8, 1.81, -HIRES_K_PLUS * y6
    return dfdy


hires = _testset_problem(
    name="hires",
    fortran="hires.f (hires.F,v 1.2 2006/10/02)",
    rhs=_hires_rhs,
    jac=_hires_jac,
    y0=[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0057],
    t_end=321.8122,
    y_end=(
        0.7371312573325668e-3,
        0.1442485726316185e-3,
        0.5888729740967575e-4,
        0.1175651343283149e-2,
        0.2386356198831331e-2,
        0.6238968252742796e-2,
        0.2849998395185769e-2,
        0.2850001604814231e-2,
    ),
    solut_note=_RADAU5_CRAY,
    atol_floor=HIRES_ATOL_FLOOR,
    description=(
        "HIRES: 8 species of a plant's response to light (phytochrome), linear but for y6 y8, on "
        "[0, 321.8122]; the components end between 6e-5 and 6e-3"
    ),
    original=(
        "E. Schäfer, A new approach to explain the 'high irradiance responses' of photomorphogenesis on the "
        "basis of phytochrome, J. Math. Biology 2 (1975) 41-56; Hairer & Wanner, Solving ODEs II, sec. IV.10"
    ),
)


# ---------------------------------------------------------------------------------------------
# VDPOL and VDPOLM: van der Pol's oscillator, scaled (vdpol.f) and unscaled (vdpolm.f)
# ---------------------------------------------------------------------------------------------

VDPOL_EPS = 1.0e-6  # ε of the scaled form y1' = y2, ε y2' = (1 − y1²) y2 − y1
VDPOLM_MU = 1.0e3  # μ of y1' = y2, y2' = μ (1 − y1²) y2 − y1
#: y1 and y2 are O(1) (vdpol) and y2 ends near 1e-3 (vdpolm); both pass through 0
VDPOL_ATOL_FLOOR = 1e-3


def _vdpol_rhs(t, y):
    y1, y2 = y
    return np.array([y2, ((1.0 - y1**2) * y2 - y1) / VDPOL_EPS])


def _vdpol_symbolic(ops, t, y):
    y1, y2 = y
    return [y2, ((1.0 - y1**2) * y2 - y1) / VDPOL_EPS]


def _vdpol_jac(t, y):
    y1, y2 = y
    return np.array([[0.0, 1.0], [(-2.0 * y1 * y2 - 1.0) / VDPOL_EPS, (1.0 - y1**2) / VDPOL_EPS]])


def _vdpolm_rhs(t, y):
    y1, y2 = y
    return np.array([y2, VDPOLM_MU * (1.0 - y1 * y1) * y2 - y1])


def _vdpolm_jac(t, y):
    y1, y2 = y
    return np.array([[0.0, 1.0], [-2.0 * VDPOLM_MU * y1 * y2 - 1.0, VDPOLM_MU * (1.0 - y1 * y1)]])


_VDPOL_ORIGINAL = (
    "B. van der Pol, On relaxation-oscillations, Phil. Mag. 2 (1926) 978-992; Hairer & Wanner, Solving ODEs II, "
    "sec. IV.1 and IV.10"
)

vdpol = _testset_problem(
    name="vdpol",
    fortran="vdpol.f (vdpol.F,v 1.2 2006/10/02)",
    rhs=_vdpol_rhs,
    jac=_vdpol_jac,
    symbolic=_vdpol_symbolic,
    y0=[2.0, 0.0],
    t_end=2.0,
    y_end=(0.1706167732170483e01, -0.8928097010247975e00),
    solut_note=_RADAU_ALPHA,
    atol_floor=VDPOL_ATOL_FLOOR,
    description=(
        "van der Pol's relaxation oscillator in the test set's scaled time, y1' = y2, "
        "1e-6 y2' = (1 - y1^2) y2 - y1, on [0, 2] (about one period, two sharp transitions)"
    ),
    original=_VDPOL_ORIGINAL,
)

vdpolm = _testset_problem(
    name="vdpolm",
    fortran="vdpolm.f (vdpolm.F,v 1.2 2006/10/02)",
    rhs=_vdpolm_rhs,
    jac=_vdpolm_jac,
    y0=[2.0, 0.0],
    t_end=2.0e3,
    y_end=(0.1706167732170469e01, -0.8928097010248125e-03),
    solut_note=_RADAU_ALPHA,
    atol_floor=np.array([VDPOL_ATOL_FLOOR, 1e-3 * VDPOL_ATOL_FLOOR]),
    description=(
        "van der Pol's relaxation oscillator, unscaled, y1' = y2, y2' = 1000 (1 - y1^2) y2 - y1, on "
        "[0, 2000] (the same orbit as vdpol, y2 1000 times smaller on the slow branches)"
    ),
    original=_VDPOL_ORIGINAL,
)


# ---------------------------------------------------------------------------------------------
# OREGO: the Oregonator, Field & Noyes' model of the Belousov-Zhabotinskii reaction (orego.f)
# ---------------------------------------------------------------------------------------------

OREGO_S = 77.27  # the test set's s
OREGO_W = 0.161  # w
OREGO_Q = 8.375e-6  # q
#: y1 swings between 1 and 1.2e5, y2 up to 1.8e3, y3 between 1 and 3.1e4
OREGO_ATOL_FLOOR = 1e-2


def _orego_rhs(t, y):
    y1, y2, y3 = y
    return np.array(
        [
            OREGO_S * (y2 + y1 * (1.0 - OREGO_Q * y1 - y2)),
            (y3 - (1.0 + y1) * y2) / OREGO_S,
            OREGO_W * (y1 - y3),
        ]
    )


def _orego_jac(t, y):
    y1, y2, y3 = y
    return np.array(
        [
            [OREGO_S * (1.0 - 2.0 * OREGO_Q * y1 - y2), OREGO_S * (1.0 - y1), 0.0],
            [-y2 / OREGO_S, -(1.0 + y1) / OREGO_S, 1.0 / OREGO_S],
            [OREGO_W, 0.0, -OREGO_W],
        ]
    )


orego = _testset_problem(
    name="orego",
    fortran="orego.f (orego.F,v 1.4 2006/10/06)",
    rhs=_orego_rhs,
    jac=_orego_jac,
    y0=[1.0, 2.0, 3.0],
    t_end=360.0,
    y_end=(0.1000814870318523e01, 0.1228178521549917e04, 0.1320554942846706e03),
    solut_note=_RADAU_ALPHA_TINY_ATOL,
    atol_floor=OREGO_ATOL_FLOOR,
    description=(
        "the Oregonator (Belousov-Zhabotinskii reaction), 3 species, on [0, 360]: about one period of "
        "an oscillation whose components swing over 4 to 5 orders of magnitude"
    ),
    original=(
        "R. J. Field and R. M. Noyes, Oscillations in chemical systems IV: limit cycle behavior in a model of "
        "a real chemical reaction, J. Chem. Phys. 60 (1974) 1877-1884; Hairer & Wanner, Solving ODEs II, "
        "sec. IV.10"
    ),
)


# ---------------------------------------------------------------------------------------------
# E5: the chemical pyrolysis problem E5 of stiff DETEST (e5.f)
# ---------------------------------------------------------------------------------------------

E5_A = 7.89e-10  # the test set's A, B, C and CM
E5_B = 1.1e7
E5_CM = 1.13e9
E5_C = 1.13e3
#: y2, y3 end near 9e-23 and decay as 1/(CM t): an atol above ~1e-24 lets them turn negative, and then
#: y2' = -CM y2 y3 blows up (Radau, BDF and LSODA do at rtol 1e-3 with rtol x 1e-14)
E5_ATOL_FLOOR = 1e-20
E5_Y_END = (0.1152903278711829e-290, 0.8867655517642120e-22, 0.8854814626268838e-22, 0.0)
#: f2 - f3 - f4 = 0 and y(0) = (y1, 0, 0, 0), so y2 - y3 - y4 = 0 for all t; the published values miss this
#: invariant by 1.3e-25, so one of y2, y3 is off by at least this much (relative) from any exact solution
E5_PUBLISHED_ERROR = abs(E5_Y_END[1] - E5_Y_END[2] - E5_Y_END[3]) / (E5_Y_END[1] + E5_Y_END[2])


def _e5_rhs(t, y):
    y1, y2, y3, y4 = y
    prod1 = E5_A * y1
    prod2 = E5_B * y1 * y3
    prod3 = E5_CM * y2 * y3
    prod4 = E5_C * y4
    f2 = prod1 - prod3
    f4 = prod2 - prod4
    return np.array([-prod1 - prod2, f2, f2 - f4, f4])


def _e5_jac(t, y):
    y1, y2, y3, _y4 = y
    return np.array(
        [
            [-E5_A - E5_B * y3, 0.0, -E5_B * y1, 0.0],
            [E5_A, -E5_CM * y3, -E5_CM * y2, 0.0],
            [E5_A - E5_B * y3, -E5_CM * y3, -E5_B * y1 - E5_CM * y2, E5_C],
            [E5_B * y3, 0.0, E5_B * y1, -E5_C],
        ]
    )


e5 = _testset_problem(
    name="e5",
    fortran="e5.f (e5.F,v 1.3 2006/10/03)",
    rhs=_e5_rhs,
    jac=_e5_jac,
    y0=[1.76e-3, 0.0, 0.0, 0.0],
    t_end=1.0e13,
    y_end=E5_Y_END,
    published_error=E5_PUBLISHED_ERROR,
    solut_note=_RADAU_ALPHA_TINY_ATOL,
    atol_floor=E5_ATOL_FLOOR,
    description=(
        "E5 of stiff DETEST, a chemical pyrolysis, 4 species, on [0, 1e13]. Hard in double precision: y1 "
        "ends near 1e-291 and y4 at 0 (both below the 1e-200 cut of the error norm); y2 and y3 end near "
        "9e-23, where their error is the drift of the invariant y2 - y3 - y4 = 0 by rounding while y2 "
        "and y4 were near 1e-10 (about 1e-25), so about 3 significant digits is all a double-precision solver "
        "reaches. The published y2, y3 carry the same drift (they miss the invariant by 1.3e-25): the "
        "reference's error is set to that, 7e-4. Suggested atol rtol x 1e-20 (the test set runs E5 "
        "with atol 1.7e-24)"
    ),
    original=(
        "W. H. Enright, T. E. Hull and B. Lindberg, Comparing numerical methods for stiff systems of O.D.E.s, "
        "BIT 15 (1975) 10-48 (problem E5); Hairer & Wanner, Solving ODEs II, sec. IV.10"
    ),
)


# ---------------------------------------------------------------------------------------------
# POLLU: the air pollution model of the Dutch National Institute of Public Health (pollu.f)
# ---------------------------------------------------------------------------------------------

# the rate constants k1 ... k25 of pollu.f
POLLU_K = np.array(
    [
        0.35, 0.266e2, 0.123e5, 0.86e-3, 0.82e-3, 0.15e5, 0.13e-3, 0.24e5, 0.165e5, 0.9e4,
        0.22e-1, 0.12e5, 0.188e1, 0.163e5, 0.48e7, 0.35e-3, 0.175e-1, 0.1e9, 0.444e12, 0.124e4,
        0.21e1, 0.578e1, 0.474e-1, 0.178e4, 0.312e1,
    ]
)  # fmt: skip
#: the smallest component (y16) ends near 4e-18, the others between 4e-9 and 0.33
POLLU_ATOL_FLOOR = 1e-10


def _pollu_rates(y):
    """The 25 reaction rates r(1) … r(25) of pollu.f (``r[j - 1]`` is r(j), ``y1`` … ``y20`` are y(1) … y(20))."""
    (k1, k2, k3, k4, k5, k6, k7, k8, k9, k10, k11, k12, k13,
     k14, k15, k16, k17, k18, k19, k20, k21, k22, k23, k24, k25) = POLLU_K  # fmt: skip
    y1, y2, y3, y4, y5, y6, y7, _y8, y9, y10, y11, _y12, y13, y14, _y15, y16, y17, _y18, y19, y20 = y
    return np.array(
        [
            k1 * y1,
            k2 * y2 * y4,
            k3 * y5 * y2,
            k4 * y7,
            k5 * y7,
            k6 * y7 * y6,
            k7 * y9,
            k8 * y9 * y6,
            k9 * y11 * y2,
            k10 * y11 * y1,
            k11 * y13,
            k12 * y10 * y2,
            k13 * y14,
            k14 * y1 * y6,
            k15 * y3,
            k16 * y4,
            k17 * y4,
            k18 * y16,
            k19 * y16,
            k20 * y17 * y6,
            k21 * y19,
            k22 * y19,
            k23 * y1 * y4,
            k24 * y19 * y1,
            k25 * y20,
        ]
    )


def _pollu_rhs(t, y):
    (r1, r2, r3, r4, r5, r6, r7, r8, r9, r10, r11, r12, r13,
     r14, r15, r16, r17, r18, r19, r20, r21, r22, r23, r24, r25) = _pollu_rates(y)  # fmt: skip
    return np.array(
        [
            -r1 - r10 - r14 - r23 - r24 + r2 + r3 + r9 + r11 + r12 + r22 + r25,
            -r2 - r3 - r9 - r12 + r1 + r21,
            -r15 + r1 + r17 + r19 + r22,
            -r2 - r16 - r17 - r23 + r15,
            -r3 + r4 + r4 + r6 + r7 + r13 + r20,
            -r6 - r8 - r14 - r20 + r3 + r18 + r18,
            -r4 - r5 - r6 + r13,
            r4 + r5 + r6 + r7,
            -r7 - r8,
            -r12 + r7 + r9,
            -r9 - r10 + r8 + r11,
            r9,
            -r11 + r10,
            -r13 + r12,
            r14,
            -r18 - r19 + r16,
            -r20,
            r20,
            -r21 - r22 - r24 + r23 + r25,
            -r25 + r24,
        ]
    )


def _pollu_jac(t, y):
    """``jeval`` of pollu.f line by line: ``J[i, j]`` is the Fortran's dfdy(i, j), 1-based (row and column 0
    are not used), so that each line can be checked against the Fortran."""
    (k1, k2, k3, k4, k5, k6, k7, k8, k9, k10, k11, k12, k13,
     k14, k15, k16, k17, k18, k19, k20, k21, k22, k23, k24, k25) = POLLU_K  # fmt: skip
    y = np.concatenate(([np.nan], y))  # y[i] is the Fortran's y(i)
    J = np.zeros((21, 21))
    J[1, 1] = -k1 - k10 * y[11] - k14 * y[6] - k23 * y[4] - k24 * y[19]
    J[1, 11] = -k10 * y[1] + k9 * y[2]
    J[1, 6] = -k14 * y[1]
    J[1, 4] = -k23 * y[1] + k2 * y[2]
    J[1, 19] = -k24 * y[1] + k22
    J[1, 2] = k2 * y[4] + k9 * y[11] + k3 * y[5] + k12 * y[10]
    J[1, 13] = k11
    J[1, 20] = k25
    J[1, 5] = k3 * y[2]
    J[1, 10] = k12 * y[2]

    J[2, 4] = -k2 * y[2]
    J[2, 5] = -k3 * y[2]
    J[2, 11] = -k9 * y[2]
    J[2, 10] = -k12 * y[2]
    J[2, 19] = k21
    J[2, 1] = k1
    J[2, 2] = -k2 * y[4] - k3 * y[5] - k9 * y[11] - k12 * y[10]

    J[3, 1] = k1
    J[3, 4] = k17
    J[3, 16] = k19
    J[3, 19] = k22
    J[3, 3] = -k15

    J[4, 4] = -k2 * y[2] - k16 - k17 - k23 * y[1]
    J[4, 2] = -k2 * y[4]
    J[4, 1] = -k23 * y[4]
    J[4, 3] = k15

    J[5, 5] = -k3 * y[2]
    J[5, 2] = -k3 * y[5]
    J[5, 7] = 2.0 * k4 + k6 * y[6]
    J[5, 6] = k6 * y[7] + k20 * y[17]
    J[5, 9] = k7
    J[5, 14] = k13
    J[5, 17] = k20 * y[6]

    J[6, 6] = -k6 * y[7] - k8 * y[9] - k14 * y[1] - k20 * y[17]
    J[6, 7] = -k6 * y[6]
    J[6, 9] = -k8 * y[6]
    J[6, 1] = -k14 * y[6]
    J[6, 17] = -k20 * y[6]
    J[6, 2] = k3 * y[5]
    J[6, 5] = k3 * y[2]
    J[6, 16] = 2.0 * k18

    J[7, 7] = -k4 - k5 - k6 * y[6]
    J[7, 6] = -k6 * y[7]
    J[7, 14] = k13

    J[8, 7] = k4 + k5 + k6 * y[6]
    J[8, 6] = k6 * y[7]
    J[8, 9] = k7

    J[9, 9] = -k7 - k8 * y[6]
    J[9, 6] = -k8 * y[9]

    J[10, 10] = -k12 * y[2]
    J[10, 2] = -k12 * y[10] + k9 * y[11]
    J[10, 9] = k7
    J[10, 11] = k9 * y[2]

    J[11, 11] = -k9 * y[2] - k10 * y[1]
    J[11, 2] = -k9 * y[11]
    J[11, 1] = -k10 * y[11]
    J[11, 9] = k8 * y[6]
    J[11, 6] = k8 * y[9]
    J[11, 13] = k11

    J[12, 11] = k9 * y[2]
    J[12, 2] = k9 * y[11]

    J[13, 13] = -k11
    J[13, 11] = k10 * y[1]
    J[13, 1] = k10 * y[11]

    J[14, 14] = -k13
    J[14, 10] = k12 * y[2]
    J[14, 2] = k12 * y[10]

    J[15, 1] = k14 * y[6]
    J[15, 6] = k14 * y[1]

    J[16, 16] = -k18 - k19
    J[16, 4] = k16

    J[17, 17] = -k20 * y[6]
    J[17, 6] = -k20 * y[17]

    J[18, 17] = k20 * y[6]
    J[18, 6] = k20 * y[17]

    J[19, 19] = -k21 - k22 - k24 * y[1]
    J[19, 1] = -k24 * y[19] + k23 * y[4]
    J[19, 4] = k23 * y[1]
    J[19, 20] = k25

    J[20, 20] = -k25
    J[20, 1] = k24 * y[19]
    J[20, 19] = k24 * y[1]
    return np.ascontiguousarray(J[1:, 1:])


_POLLU_Y0 = np.zeros(20)
_POLLU_Y0[[1, 3, 6, 7, 8, 16]] = 0.2, 0.04, 0.1, 0.3, 0.01, 0.007  # y(2), y(4), y(7), y(8), y(9), y(17)

pollu = _testset_problem(
    name="pollu",
    fortran="pollu.f (pollu.F,v 1.2 2006/10/02)",
    rhs=_pollu_rhs,
    jac=_pollu_jac,
    y0=_POLLU_Y0.tolist(),
    t_end=60.0,
    y_end=(
        0.5646255480022769e-01,
        0.1342484130422339e00,
        0.4139734331099427e-08,
        0.5523140207484359e-02,
        0.2018977262302196e-06,
        0.1464541863493966e-06,
        0.7784249118997964e-01,
        0.3245075353396018e00,
        0.7494013383880406e-02,
        0.1622293157301561e-07,
        0.1135863833257075e-07,
        0.2230505975721359e-02,
        0.2087162882798630e-03,
        0.1396921016840158e-04,
        0.8964884856898295e-02,
        0.4352846369330103e-17,
        0.6899219696263405e-02,
        0.1007803037365946e-03,
        0.1772146513969984e-05,
        0.5682943292316392e-04,
    ),
    solut_note=_RADAU5_CRAY,
    atol_floor=POLLU_ATOL_FLOOR,
    description=(
        "the air pollution model of the Dutch National Institute of Public Health (RIVM): 20 species, "
        "25 reactions, on [0, 60] minutes; the components end between 4e-18 (y16) and 0.3"
    ),
    original=(
        "J. G. Verwer, Gauss-Seidel iteration for stiff ODEs from chemical kinetics, SIAM J. Sci. Comput. 15 "
        "(1994) 1243-1250"
    ),
)

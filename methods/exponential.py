"""Exponential integrators for two rows of Wang & Wen (2006), Table 1, which the paper names but never defines.

The paper compares Gear's method with an "instantaneous linear algorithm" and a "state space method" on its
pendulum (section 4.1) without equations, orders or references; the only text on the second is "based on
physical space … state space model to calculate the implicit analytical solution numerically" (p. 144). We
read each name as the classic method it stands for:

``instantaneous-linear`` (:class:`InstantaneousLinear`) — piecewise (local) linearization, the exponential
Euler (exponential Rosenbrock–Euler) method. On each step the right-hand side is replaced by its linearization
at the step's start and the linear system is integrated exactly::

    y_{n+1} = y_n + h φ1(h J_n) f_n + h² φ2(h J_n) b_n,    J_n = ∂f/∂y (t_n, y_n),  b_n = ∂f/∂t (t_n, y_n).

``state-space`` (:class:`StateSpace`) — the state-space form ``y' = A y + g(t, y)`` with one constant matrix A
for the whole solve, the linear part integrated exactly by ``e^{hA}`` (the "precise time integration" of Zhong
Wanxie, 1994) and the remainder ``g = f − A y`` by the fourth-order exponential time-differencing Runge–Kutta
method ETDRK4 of Cox & Matthews (2002).

``state-space-etd2`` (``StateSpace("etd2rk")``) — the same split with the same A, the remainder by their
second-order ETD2RK (eq. 22)::

    a_n = e^{hA} y_n + h φ1(hA) g(t_n, y_n),    y_{n+1} = a_n + h φ2(hA) (g(t_n + h, a_n) − g(t_n, y_n)).

The paper gives neither row's order; the order-2 readings (this one and ``taylor-2``) come closer to the
magnitudes of its Table 1 than the order-4 ones.

Glossary
--------
``J``, ``J_n``   the Jacobian ∂f/∂y, at (t_n, y_n); ``problem.jac`` when given (a sparse one is made dense),
                 else forward differences of ``problem.rhs`` (:func:`jacobian`).
``b_n``          ∂f/∂t at (t_n, y_n), by one forward difference of ``problem.rhs`` in t (:func:`time_derivative`);
                 it is exactly 0 for an autonomous f, whatever the difference step.
``φ_k``          the φ-functions φ0(z) = e^z, φ_k(z) = ∫_0^1 e^{(1−s) z} s^{k−1}/(k−1)! ds, so that
                 φ1(z) = (e^z − 1)/z, φ2(z) = (e^z − 1 − z)/z², φ3(z) = (e^z − 1 − z − z²/2)/z³; of a matrix
                 argument they are computed by :func:`phi_matrices` (no series, no cancellation for small z).
``A``, ``g``     the linear part of the state-space form and the remainder g(t, y) = f(t, y) − A y.
``Z = hA``       the argument of the φ-functions of ETDRK4 and ETD2RK; they depend only on Z, so they are formed
                 once per solve (twice when the last step is shortened to end on t_end).
``E``, ``P1``, ``P2``  ETD2RK's matrices e^{hA}, h φ1(hA), h φ2(hA); ETDRK4's are in :class:`_Etdrk4Coefficients`.

φ-functions through one matrix exponential (Y. Saad, SIAM J. Numer. Anal. 29 (1992) 209-228; R. B. Sidje,
Expokit, ACM TOMS 24 (1998) 130-156; N. J. Higham, *Functions of Matrices*, SIAM 2008): for the block matrix
``W = [[Z, I, 0, …], [0, 0, I, …], …, [0, …, 0]]`` with p identity blocks on the superdiagonal, the first
block row of ``e^W`` is ``[e^Z, φ1(Z), …, φp(Z)]``. SciPy's ``expm`` (scaling and squaring with Padé
approximants, Al-Mohy & Higham 2009) evaluates it; for a vector action on a larger system ``expm_multiply``
(Al-Mohy & Higham 2011) does, without forming ``e^W``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse
from scipy.sparse.linalg import expm_multiply

from gear_harness.core import Capabilities, Problem
from gear_harness.methods.fixed_step import FixedStepMethod, StepHistory
from gear_harness.methods.nordsieck import fd_jacobian_dense

EPS = np.finfo(float).eps

#: the largest system the instantaneous-linear method takes: its Jacobian is dense and every step forms the
#: action of an (n+2)×(n+2) exponential (and n right-hand sides when the Jacobian is by differences)
MAX_N_INSTANTANEOUS_LINEAR = 2000
#: from this size on the instantaneous-linear step uses ``expm_multiply`` (the action on one vector) instead of
#: the full ``expm`` of the augmented matrix, whose cost grows like (n+2)³ with a large constant
EXPM_MULTIPLY_FROM = 64
#: the largest system the state-space methods take: they form ``expm`` of a dense 4n×4n (ETDRK4) or 3n×3n (ETD2RK)
#: matrix once per solve
MAX_N_STATE_SPACE = 500
#: steps of the grid that differ from the nominal step by at most this many ulps of the largest |t| are the
#: nominal step (their difference is the rounding of t0 + k h) and share its ETDRK4 or ETD2RK coefficients
GRID_ROUNDING_ULPS = 8


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------


def phi_matrices(Z: np.ndarray, p: int) -> list[np.ndarray]:
    """``[φ0(Z), φ1(Z), …, φp(Z)]`` for a square matrix Z, from one ``expm`` of the (p+1)n × (p+1)n block matrix
    whose first block row is ``[Z, I, 0, …]`` and whose other rows shift the identity one block to the right
    (see the module docstring). Exact in exact arithmetic; no series is summed and no z^{-k} is formed."""
    n = Z.shape[0]
    W = np.zeros(((p + 1) * n, (p + 1) * n), dtype=float)
    W[:n, :n] = Z
    for k in range(p):
        W[k * n:(k + 1) * n, (k + 1) * n:(k + 2) * n] = np.eye(n)
    top = scipy.linalg.expm(W)[:n]
    return [top[:, k * n:(k + 1) * n] for k in range(p + 1)]


def linearized_increment(J: np.ndarray, f: np.ndarray, b: np.ndarray, h: float) -> np.ndarray:
    """``u(h) = h φ1(hJ) f + h² φ2(hJ) b``: the exact solution at s = h of the linearized problem
    ``u' = J u + f + b s``, u(0) = 0 (the deviation y − y_n of the local linearization).

    Computed as the first n entries of the last column of ``exp(h M)`` for
    ``M = [[J, b, f], [0, 0, 1], [0, 0, 0]]``, the generator of the state (u, s, 1): ``expm`` for small n,
    ``expm_multiply`` on the unit vector for larger n.
    """
    n = f.size
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = J
    M[:n, n] = b
    M[:n, n + 1] = f
    M[n, n + 1] = 1.0
    if n < EXPM_MULTIPLY_FROM:
        return scipy.linalg.expm(h * M)[:n, n + 1]
    unit = np.zeros(n + 2)
    unit[n + 1] = 1.0
    return expm_multiply(h * M, unit)[:n]


def jacobian(problem: Problem, t: float, y: np.ndarray, f: np.ndarray) -> np.ndarray:
    """∂f/∂y at (t, y) as a dense array: ``problem.jac`` (a sparse result made dense), or forward differences of
    ``problem.rhs`` with increments ``sqrt(eps) · max(1, |y_j|)`` (one call per column; ``f = rhs(t, y)``)."""
    if problem.jac is not None:
        J = problem.jac(t, y)
        J = J.toarray() if scipy.sparse.issparse(J) else np.asarray(J, dtype=float)
    else:
        inc = math.sqrt(EPS) * np.maximum(1.0, np.abs(y))
        J = fd_jacobian_dense(problem.rhs, t, y, f, inc)
    if J.shape != (y.size, y.size):
        raise ValueError(f"the Jacobian has shape {J.shape}, expected {(y.size, y.size)}")
    return J


def time_derivative(problem: Problem, t: float, y: np.ndarray, f: np.ndarray) -> np.ndarray:
    """∂f/∂t at (t, y) by one forward difference of ``problem.rhs`` with step ``sqrt(eps) · max(1, |t|)``
    (``f = rhs(t, y)``). For an autonomous f the two calls return the same array and the result is exactly 0."""
    t_plus = t + math.sqrt(EPS) * max(1.0, abs(t))
    return (problem.rhs(t_plus, y) - f) / (t_plus - t)


def _too_large(name: str, problem: Problem, limit: int, why: str) -> str | None:
    if problem.n > limit:
        return (f"{name} works with dense matrices and takes at most n = {limit} unknowns ({why}); "
                f"problem {problem.name!r} has n = {problem.n}")
    return None


# ---------------------------------------------------------------------------------------------
# instantaneous-linear: local linearization (exponential Euler)
# ---------------------------------------------------------------------------------------------


class InstantaneousLinear(FixedStepMethod):
    """The paper's "instantaneous linear algorithm" read as piecewise (local) linearization: exponential Euler.

    On the step from t_n to t_n + h the problem is replaced by its linearization at (t_n, y_n) in y *and* t,
    ``u' = J_n u + f_n + b_n s`` with u = y − y_n, s = t − t_n, which is integrated exactly::

        y_{n+1} = y_n + h φ1(h J_n) f_n + h² φ2(h J_n) b_n

    (see :func:`linearized_increment`; the symbols are in the module glossary). This is the exponential Euler
    method applied to the autonomous system for (y, t), i.e. t is carried as a state whose Jacobian column is
    ``b_n = ∂f/∂t`` (by one forward difference, exactly 0 for an autonomous f). For the pendulum θ'' + ω0² sin θ
    = 0 it is the step of θ'' + ω0² cos θ_n (θ − θ_n) + ω0² sin θ_n = 0 solved in closed form.

    Order 2 (with the exact Jacobian). Writing F = (f, 1) for the autonomized field, the exact solution is
    ``y_n + h F + h²/2 F'F + h³/6 (F''(F, F) + F'F'F) + O(h⁴)`` and the scheme's expansion
    ``y_n + h F + h²/2 F'F + h³/6 F'F'F + O(h⁴)``: the local error is ``h³/6 F''(F, F) + O(h⁴)``, so the global
    error is O(h²), and it vanishes when f is affine in (t, y): on y' = A y the method gives e^{hA} y_n, exact to
    round-off at every h, and it is stable for every h on a stable linear problem (A-stable, indeed exact).

    Work per step: one Jacobian (counted in ``njev``; n extra right-hand sides when it is by differences), one
    extra right-hand side for ∂f/∂t, and one matrix exponential (its action on a vector from n =
    :data:`EXPM_MULTIPLY_FROM` on). Dense matrices: at most :data:`MAX_N_INSTANTANEOUS_LINEAR` unknowns.

    References: D. A. Pope, An exponential method of numerical integration of ordinary differential equations,
    Comm. ACM 6 (1963) 491-493; J. I. Ramos and C. M. García-López, Piecewise-linearized methods for
    initial-value problems, Appl. Math. Comput. 82 (1997) 273-302; J. C. Jimenez, R. Biscay, C. Mora and
    L. M. Rodriguez, Dynamic properties of the local linearization method for initial-value problems, Appl. Math.
    Comput. 126 (2002) 63-81; M. Hochbruck, C. Lubich and H. Selhofer, Exponential integrators for large systems
    of differential equations, SIAM J. Sci. Comput. 19 (1998) 1552-1574; M. Hochbruck and A. Ostermann,
    Exponential integrators, Acta Numerica 19 (2010) 209-286.
    """

    name = "instantaneous-linear"
    capabilities = Capabilities(fixed_step=True, order=2, uses_jacobian=True, events=True)
    description = ("instantaneous linear algorithm read as local linearization (exponential Euler): Jacobian "
                   "frozen at each step's start, linearized system integrated exactly by expm; fixed step h, order 2")
    citation = ("Pope (1963) Comm. ACM 6; Ramos & García-López (1997) Appl. Math. Comput. 82; Jimenez et al. (2002) "
                "Appl. Math. Comput. 126; Hochbruck & Ostermann (2010) Acta Numerica 19; Wang & Wen (2006) Table 1")

    def unsupported_reason(self, problem: Problem) -> str | None:
        return super().unsupported_reason(problem) or _too_large(
            self.name, problem, MAX_N_INSTANTANEOUS_LINEAR, "a dense Jacobian and an (n+2)-square exponential a step")

    def advance(self, problem, t, y, fy, h):
        J = jacobian(problem, t, y, fy)
        b = time_derivative(problem, t, y, fy)
        return y + linearized_increment(J, fy, b, h)

    def integrate(self, problem: Problem, ts: np.ndarray) -> StepHistory:
        history = super().integrate(problem, ts)
        # one Jacobian per advance(): the n accepted steps, plus the step whose result was not finite
        history.counters["njev"] = history.n + (history.n < ts.size - 1)
        return history


# ---------------------------------------------------------------------------------------------
# state-space: y' = A y + g(t, y), e^{hA} exact, g by ETDRK4 or ETD2RK
# ---------------------------------------------------------------------------------------------


class _Etdrk4Coefficients:
    """The matrices of one ETDRK4 step of size h for the constant A (Cox & Matthews 2002)::

        E = e^{hA},  E2 = e^{hA/2},  Q = (h/2) φ1(hA/2),
        F1 = h (φ1 − 3 φ2 + 4 φ3),  F2 = h (φ2 − 2 φ3),  F3 = h (−φ2 + 4 φ3)     (φ_k at Z = hA)

    Cox & Matthews' f1, f2, f3 (written there with powers of (hA)^{-1}) are these φ-combinations;
    here they come from :func:`phi_matrices`, free of the cancellation those powers suffer for small ‖hA‖."""

    def __init__(self, A: np.ndarray, h: float):
        E, phi1, phi2, phi3 = phi_matrices(h * A, 3)
        E2, phi1_half = phi_matrices(0.5 * h * A, 1)
        self.E, self.E2, self.Q = E, E2, 0.5 * h * phi1_half
        self.F1 = h * (phi1 - 3.0 * phi2 + 4.0 * phi3)
        self.F2 = h * (phi2 - 2.0 * phi3)
        self.F3 = h * (-phi2 + 4.0 * phi3)


def _etdrk4_step(c: _Etdrk4Coefficients, f: Callable, A: np.ndarray, t: float, y: np.ndarray, fy: np.ndarray,
                 h: float) -> np.ndarray:
    """One ETDRK4 step from (t, y), ``fy = f(t, y)`` (the stages of :class:`StateSpace`)."""
    g_y = fy - A @ y
    E2_y = c.E2 @ y
    a = E2_y + c.Q @ g_y
    g_a = f(t + 0.5 * h, a) - A @ a
    b = E2_y + c.Q @ g_a
    g_b = f(t + 0.5 * h, b) - A @ b
    cc = c.E2 @ a + c.Q @ (2.0 * g_b - g_y)
    g_c = f(t + h, cc) - A @ cc
    return c.E @ y + c.F1 @ g_y + 2.0 * (c.F2 @ (g_a + g_b)) + c.F3 @ g_c


class _Etd2rkCoefficients:
    """The matrices of one ETD2RK step of size h for the constant A (Cox & Matthews 2002, eq. 22)::

        E = e^{hA},  P1 = h φ1(hA),  P2 = h φ2(hA)

    Cox & Matthews write P1 = (e^{hA} − I) A^{-1} and P2 = (e^{hA} − I − hA) A^{-2} / h; from
    :func:`phi_matrices` they need no inverse of A (which may be singular) and do not cancel for small ‖hA‖."""

    def __init__(self, A: np.ndarray, h: float):
        E, phi1, phi2 = phi_matrices(h * A, 2)
        self.E, self.P1, self.P2 = E, h * phi1, h * phi2


def _etd2rk_step(c: _Etd2rkCoefficients, f: Callable, A: np.ndarray, t: float, y: np.ndarray, fy: np.ndarray,
                 h: float) -> np.ndarray:
    """One ETD2RK step from (t, y), ``fy = f(t, y)`` (the stages of :class:`StateSpace`)."""
    g_y = fy - A @ y
    a = c.E @ y + c.P1 @ g_y
    return a + c.P2 @ (f(t + h, a) - A @ a - g_y)


@dataclass(frozen=True)
class EtdScheme:
    """An exponential time-differencing Runge–Kutta scheme for the remainder g of the state-space form: its
    label and classical order, the name it gives :class:`StateSpace`, how the matrices of a step of size h
    are formed for the constant A (``coefficients(A, h)``, once per distinct step), and the step itself,
    ``step(coefficients, f, A, t, y, f(t, y), h) -> y_next``."""

    label: str
    order: int
    method_name: str
    coefficients: Callable[[np.ndarray, float], Any]
    step: Callable[..., np.ndarray]


#: the schemes of :class:`StateSpace`, by the name its constructor takes
ETD_SCHEMES = {
    "etdrk4": EtdScheme("ETDRK4", 4, "state-space", _Etdrk4Coefficients, _etdrk4_step),
    "etd2rk": EtdScheme("ETD2RK", 2, "state-space-etd2", _Etd2rkCoefficients, _etd2rk_step),
}
#: the scheme of the registered ``state-space``
DEFAULT_SCHEME = "etdrk4"


class _EtdStepper(FixedStepMethod):
    """The per-solve state of :class:`StateSpace`: the matrix A and its scheme's coefficients for the grid ``ts``.

    The steps of :func:`~gear_harness.methods.fixed_step.step_grid` are equal up to the rounding of the grid
    points (a few ulps of t_end): those share the coefficients of the nominal step ``ts[1] − ts[0]``; a last
    step shortened to end on t_end gets its own. Fresh for every solve."""

    def __init__(self, scheme: EtdScheme, A: np.ndarray, ts: np.ndarray):
        self.scheme = scheme
        self.A = A
        self.h = float(ts[1] - ts[0])
        self.slack = GRID_ROUNDING_ULPS * EPS * max(abs(ts[0]), abs(ts[-1]), self.h)
        self.nominal = scheme.coefficients(A, self.h)
        self.other: dict[float, Any] = {}

    def coefficients(self, h: float) -> Any:
        if abs(h - self.h) <= self.slack:
            return self.nominal
        if h not in self.other:
            self.other[h] = self.scheme.coefficients(self.A, h)
        return self.other[h]

    def advance(self, problem, t, y, fy, h):
        return self.scheme.step(self.coefficients(h), problem.rhs, self.A, t, y, fy, h)


class StateSpace(FixedStepMethod):
    """The paper's "state space method" read as precise integration of the state-space form, with ETDRK4
    (``scheme="etdrk4"``: ``state-space``, order 4) or ETD2RK (``scheme="etd2rk"``: ``state-space-etd2``,
    order 2); the paper does not say which order its row used.

    The first-order state-space form ``y' = A y + g(t, y)`` takes A = J(t0, y0), the Jacobian at the initial
    point (``problem.jac``, or forward differences of ``problem.rhs``: :func:`jacobian`), once per solve, and
    g(t, y) = f(t, y) − A y. The linear part is integrated exactly by the matrix exponential e^{hA} — the idea of
    Zhong's precise time-integration method, whose 2^N algorithm (scaling e^{hA} = (e^{hA/2^N})^{2^N} with
    N = 20 and a Taylor series for the small step, the increments kept apart from the identity) we replace by
    SciPy's scaling-and-squaring ``expm`` (Al-Mohy & Higham 2009), the same idea with the scaling chosen from
    the norm and Padé approximants. The remainder g is integrated by ETDRK4 (Cox & Matthews 2002)::

        a = E2 y_n + Q g(t_n, y_n)
        b = E2 y_n + Q g(t_n + h/2, a)
        c = E2 a + Q (2 g(t_n + h/2, b) − g(t_n, y_n))
        y_{n+1} = E y_n + F1 g(t_n, y_n) + 2 F2 (g(t_n + h/2, a) + g(t_n + h/2, b)) + F3 g(t_n + h, c)

    with E, E2, Q, F1–F3 as in :class:`_Etdrk4Coefficients`, or by ETD2RK (Cox & Matthews 2002, eq. 22)::

        a = E y_n + P1 g(t_n, y_n)
        y_{n+1} = a + P2 (g(t_n + h, a) − g(t_n, y_n))

    with E = e^{hA}, P1 = h φ1(hA), P2 = h φ2(hA) (:class:`_Etd2rkCoefficients`). t enters only through g, at
    the stage times, so a non-autonomous f needs nothing more.

    Orders 4 and 2: ETDRK4 satisfies the classical order conditions up to order 4 (it reduces to the classical
    RK4 as A → 0), ETD2RK those up to order 2 (it reduces to Heun's method as A → 0), which is what fixed A and
    the smooth problems here show (Hochbruck & Ostermann, SIAM J. Numer. Anal. 43 (2005) 1069-1090, show that
    for stiff semilinear parabolic problems the order of ETDRK4 can drop to 2 in the worst case). On an affine
    y' = A y + c, where A = J(t0, y0) is the problem's own matrix, g is constant and both schemes are exact
    (y_{n+1} = e^{hA} y_n + h φ1(hA) c) to round-off at every h; they are stable for every h when the stiffness
    sits in A.

    The φ-functions: Kassam & Trefethen (2005) evaluate them by a contour integral, a mean over points on a
    circle around each eigenvalue, which suits a diagonal A (Fourier spectral methods) but for a general matrix
    needs a contour around the whole spectrum and a complex linear solve per point. For the small dense A here
    one ``expm`` of an augmented matrix (:func:`phi_matrices`) gives e^{hA}, φ1, φ2 (, φ3) at once with the
    accuracy of ``expm`` and no contour to choose; it costs O((4n)³) (ETDRK4) or O((3n)³) (ETD2RK) once per
    solve, hence the limit :data:`MAX_N_STATE_SPACE`. Work per step: ETDRK4 four right-hand sides (as RK4) and
    thirteen matrix-vector products, ETD2RK two right-hand sides (as Heun) and five; ``njev`` = 1 per solve.

    References: Zhong Wanxie, On precise time-integration method for structural dynamics, J. Dalian Univ.
    Technol. 34 (1994) 131-136; W. X. Zhong and F. W. Williams, A precise time step integration method, Proc.
    Inst. Mech. Eng. C 208 (1994) 427-430; S. M. Cox and P. C. Matthews, Exponential time differencing for stiff
    systems, J. Comput. Phys. 176 (2002) 430-455; A.-K. Kassam and L. N. Trefethen, Fourth-order time-stepping
    for stiff PDEs, SIAM J. Sci. Comput. 26 (2005) 1214-1233; M. Hochbruck and A. Ostermann, Exponential
    integrators, Acta Numerica 19 (2010) 209-286.
    """

    citation = ("Zhong (1994) J. Dalian Univ. Technol. 34; Zhong & Williams (1994) Proc. IMechE C 208; Cox & Matthews "
                "(2002) J. Comput. Phys. 176; Hochbruck & Ostermann (2010) Acta Numerica 19; Wang & Wen (2006) Table 1")

    def __init__(self, scheme: str = DEFAULT_SCHEME):
        if scheme not in ETD_SCHEMES:
            raise ValueError(f"StateSpace: scheme must be one of {', '.join(map(repr, ETD_SCHEMES))}, got {scheme!r}")
        self.scheme = ETD_SCHEMES[scheme]
        self.name = self.scheme.method_name
        self.capabilities = Capabilities(fixed_step=True, order=self.scheme.order, uses_jacobian=True, events=True)
        self.description = (f"state space method read as precise integration: y' = A y + g with A the Jacobian at "
                            f"t0, e^{{hA}} exact (expm), g by {self.scheme.label} with phi-functions of an augmented "
                            f"expm; fixed step h, order {self.scheme.order}")

    def unsupported_reason(self, problem: Problem) -> str | None:
        return super().unsupported_reason(problem) or _too_large(
            self.name, problem, MAX_N_STATE_SPACE, "one dense exponential of a 4n-square matrix at most per solve")

    def integrate(self, problem: Problem, ts: np.ndarray) -> StepHistory:
        f0 = problem.rhs(ts[0], problem.y0)
        stepper = _EtdStepper(self.scheme, jacobian(problem, ts[0], problem.y0, f0), ts)
        history = stepper.integrate(problem, ts)
        history.counters["njev"] = 1
        return history


instantaneous_linear = InstantaneousLinear()
state_space = StateSpace()
state_space_etd2 = StateSpace("etd2rk")

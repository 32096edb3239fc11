"""Pure kernels of the variable-order Gear methods in Nordsieck form (BDF and Adams–Moulton).

Every function here is free of solver state: it takes arrays and numbers and returns arrays and
numbers, so each can be tested alone. :mod:`gear_harness.methods.gear` strings them together into a step.

Glossary (the symbols of Gear 1971, Byrne & Hindmarsh 1975 and the CVODE documentation)
---------------------------------------------------------------------------------------
``q``        the order of the method in use; ``L = q + 1`` is the length of the history.
``h``        the step size the history is scaled to (signed: negative when integrating backwards).
``zn``       the Nordsieck history array, ``zn[j] = h^j y^(j)(t_n) / j!``, ``j = 0 … q`` (shape (L, n)).
``l``        the corrector vector: after a step, ``zn = zn(0) + l ⊗ acor`` with ``l[0] = 1``.
``acor``     the accumulated correction ``y_n − y_n(0)`` (corrected minus predicted value).
``gamma``    ``h / l[1]``; the iteration matrix of the Newton corrector is ``M = I − gamma J``.
``tq``       test quantities: the error one step at order q−1, q and q+1 adds to the global error,
             per norm of its estimator (``zn[q]``, ``acor``, and the difference of two successive
             ``acor``), see :class:`Coefficients` and :func:`error_constant_exact`.
``eta``      the ratio of a new step size to the old one; ``rescale`` multiplies ``zn[j]`` by ``eta^j``.
``ewt``      the error weights ``1 / (rtol |y| + atol)``; norms are weighted RMS norms with them.
``dsm``      the weighted norm of the estimated error of the step at order q; a step passes when dsm ≤ 1.
``S``        the step matrix ``P − l ⊗ P[1] / l[1]``: what a perturbation of ``zn`` becomes after one
             step (converged corrector, ``h J → 0``); see :func:`history_growth`.

The coefficients are those of the fixed-coefficient ("interpolatory") form of Gear's DIFSUB and of
LSODE: ``l`` depends on q only, a change of h rescales ``zn``. With a constant step the method *is*
the k-step BDF (Adams–Moulton) formula; :mod:`gear_harness.methods.gear_k` writes that formula out directly.

References
----------
* C. W. Gear, *Numerical Initial Value Problems in Ordinary Differential Equations*, Prentice-Hall
  1971, ch. 9 and 11 (Nordsieck form, DIFSUB).
* G. D. Byrne & A. C. Hindmarsh, "A polyalgorithm for the numerical solution of ordinary
  differential equations", ACM TOMS 1 (1975) 71–96.
* A. C. Hindmarsh et al., *User Documentation for CVODE*, SUNDIALS, section "Mathematical
  considerations" (Nordsieck array, error test, step and order selection).
* E. Hairer & G. Wanner, *Solving ODEs II*, 2nd ed., Springer 1996, sec. III.1 and V.1 (BDF);
  Hairer, Nørsett & Wanner, *Solving ODEs I*, sec. III.1 (Adams, coefficients γ_j and γ*_j) and
  III.2 (the error constant C_{p+1}/σ(1) and the global error).
* A. C. Hindmarsh, "ODEPACK", 1983: LSODE's test coefficients ``tesco`` (the same constants).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from fractions import Fraction
from functools import cache

import numpy as np

#: the largest order of each family (BDF of order > 6 is not zero-stable; 5 is the usual limit)
MAX_ORDER_BDF = 5
MAX_ORDER_ADAMS = 12


class Family(str, enum.Enum):
    """The linear multistep family whose coefficients the Nordsieck machinery uses."""

    BDF = "bdf"
    ADAMS = "adams"


# ---------------------------------------------------------------------------------------------
# Coefficients
# ---------------------------------------------------------------------------------------------


def _poly_mul(a: list[Fraction], b: list[Fraction]) -> list[Fraction]:
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        for j, bj in enumerate(b):
            out[i + j] += ai * bj
    return out


def _product_polynomial(q: int) -> list[Fraction]:
    """Coefficients (constant term first) of ``prod_{i=1}^{q} (1 + x/i)``."""
    poly = [Fraction(1)]
    for i in range(1, q + 1):
        poly = _poly_mul(poly, [Fraction(1), Fraction(1, i)])
    return poly


@cache
def adams_moulton_gamma_star(j: int) -> Fraction:
    """γ*_j: the coefficients of ``−t / log(1 − t)``; γ*_q is the error constant of Adams–Moulton of
    order q (HNW I, III.1): γ*_0 = 1, γ*_1 = −1/2, γ*_2 = −1/12, γ*_3 = −1/24 …"""
    if j == 0:
        return Fraction(1)
    return -sum((adams_moulton_gamma_star(i) / (j + 1 - i) for i in range(j)), Fraction(0))


def adams_bashforth_gamma(j: int) -> Fraction:
    """γ_j = γ*_0 + … + γ*_j: the error constant of Adams–Bashforth of order j (1, 1/2, 5/12, 3/8 …)."""
    return sum((adams_moulton_gamma_star(i) for i in range(j + 1)), Fraction(0))


def bdf_l_exact(q: int) -> list[Fraction]:
    """The BDF corrector vector: ``Λ(x) = prod_{i=1}^{q} (1 + x/i)``, so that the corrected history
    still interpolates y_{n−1} … y_{n−q} (Λ(−i) = 0) and ``Λ(0) = l[0] = 1``."""
    return _product_polynomial(q)


def adams_l_exact(q: int) -> list[Fraction]:
    """The Adams–Moulton corrector vector: ``Λ'(x) ∝ prod_{i=1}^{q−1} (1 + x/i)`` (the derivative keeps
    interpolating f_{n−1} … f_{n−q+1}), ``Λ(−1) = 0`` (y_{n−1} is kept) and ``Λ(0) = 1``."""
    derivative = _product_polynomial(q - 1)
    # integral from −1 to x, normalized so that its value at x = 0 is one
    antiderivative = [Fraction(0)] + [c / (i + 1) for i, c in enumerate(derivative)]
    at_minus_one = sum((c * (-1) ** i for i, c in enumerate(antiderivative)), Fraction(0))
    at_zero_from_minus_one = -at_minus_one
    l = [c / at_zero_from_minus_one for c in antiderivative]
    l[0] = Fraction(1)  # Λ(0) = (∫_{−1}^0 …) / (∫_{−1}^0 …)
    return l


def error_constant_exact(family: Family, q: int) -> Fraction:
    """|C|: one step of order q adds ``C h^{q+1} y^{(q+1)}`` to the global error (in units of y).

    This is the error constant of the multistep formula divided by σ(1), the sum of its β (HNW I,
    III.2): the constant of the leading term of the global error. BDF: ``1/(q+1)``, as in LSODE's
    ``tesco`` and SciPy's BDF. The local error of y_n from an exact past is smaller, ``C/l[1]`` (the
    formula's own C_{q+1} scaled to α_q = 1, which CVODE's error test uses); the rest of what the step
    commits comes back through the history in the following steps (for BDF2 a third of each error
    is repeated in the next step, and so on: 1 + 1/3 + 1/9 + … = 3/2 = l[1]). Measured on SciPy's
    rational problem at order 2, the error a step added to the solution was 1.6–2.0 times the local
    error estimate. Adams–Moulton has σ(1) = 1: the two are the same.
    """
    if family is Family.BDF:
        return Fraction(1, q + 1)
    return abs(adams_moulton_gamma_star(q))


def correction_constant_exact(family: Family, q: int) -> Fraction:
    """ε_q: the accumulated correction is ``acor ≈ ε_q h^{q+1} y^{(q+1)}``.

    BDF: acor = ∇^{q+1} y_n (the corrected and predicted polynomials differ by one more backward
    difference), so ε = 1. Adams: l[1]·acor is the jump of h·y' from its prediction, which is
    h ∇^q f_n, so ε = 1/l[1] (= γ_{q−1}).
    """
    if family is Family.BDF:
        return Fraction(1)
    return 1 / adams_l_exact(q)[1]


#: the step ratios over which :attr:`Coefficients.damped_when_h_shrinks` is checked (the maximum of
#: :func:`history_growth` lies near eta = 0.8 at every order; it is 0 at eta → 0)
SHRINK_RATIOS = np.linspace(0.02, 1.0, 50)


def history_growth(l: np.ndarray, eta: float) -> float:
    """How much a perturbation of the history columns zn[1..q] can grow per step when every step is
    followed by a rescale by ``eta``: the spectral radius of ``diag(eta^j) S`` on those columns, with
    the step matrix ``S = P − l ⊗ P[1] / l[1]`` (predict, then correct by ``acor = −zp[1] / l[1]``, the
    corrector in the limit h J → 0, where stability is decided by the history alone).

    With eta = 1 this is the constant-step multistep formula, whose parasitic roots at h = 0 are small
    (zero for Adams). The fixed-coefficient form is only the constant-step formula applied to a
    rescaled history, and when h changes at every step (as it does while each step fails its error
    test once) the radius exceeds 1 for Adams at q ≥ 8 (1.03 at q = 8, 1.94 at q = 12, both at eta
    ≈ 0.85): the history error is then fed back by the corrector faster than the rescale damps it.
    BDF stays below 0.71 at q ≤ 5.
    """
    q = l.size - 1
    P = pascal_matrix(q)
    step = P - np.outer(l, P[1]) / l[1]
    scaled = (eta ** np.arange(1, q + 1))[:, None] * step[1:, 1:]  # zn[0] is a separate mode (radius 1)
    return float(max(abs(np.linalg.eigvals(scaled)), default=0.0))


@dataclass(frozen=True)
class Coefficients:
    """The constants of one family at one order ``q`` (CVODE's ``l`` and ``tq``).

    ``l``: corrector vector (length q+1, ``l[0] = 1``); ``gamma_factor = 1/l[1]`` (gamma = h/l[1]);
    ``tq_down``: the error of a step at order q−1 ≈ ``tq_down · zn[q]``;
    ``tq``: the error of a step at order q ≈ ``tq · acor``;
    ``tq_up``: the error of a step at order q+1 ≈ ``tq_up · (acor_n − acor_{n−1})`` (with equal steps);
    (errors as they enter the global error, :func:`error_constant_exact`);
    ``increase``: on a change to order q+1 the new column is ``zn[q+1] = increase · acor`` (the jump
    of the top column, ``l[q] acor``, spread over q+1: Gear's and LSODE's rule);
    ``damped_when_h_shrinks``: a perturbation of the history dies out even when h is cut at every
    step (:func:`history_growth` < 1 for every ratio in (0, 1]); false for Adams at q ≥ 8.
    """

    family: Family
    q: int
    l: np.ndarray
    gamma_factor: float
    tq_down: float
    tq: float
    tq_up: float
    increase: float
    damped_when_h_shrinks: bool


@cache
def coefficients(family: Family, q: int) -> Coefficients:
    """The exact constants of :class:`Coefficients`, rounded once to floats."""
    qmax = MAX_ORDER_BDF if family is Family.BDF else MAX_ORDER_ADAMS
    if not 1 <= q <= qmax:
        raise ValueError(f"{family.value} order must be within 1..{qmax}, got {q}")
    l = bdf_l_exact(q) if family is Family.BDF else adams_l_exact(q)
    eps_q = correction_constant_exact(family, q)
    tq_down = error_constant_exact(family, q - 1) * math.factorial(q) if q > 1 else Fraction(0)
    tq_up = error_constant_exact(family, q + 1) / eps_q
    values = np.array([float(c) for c in l])
    values.setflags(write=False)
    return Coefficients(
        family=family,
        q=q,
        l=values,
        gamma_factor=float(1 / l[1]),
        tq_down=float(tq_down),
        tq=float(error_constant_exact(family, q) / eps_q),
        tq_up=float(tq_up),
        increase=float(l[q] / (q + 1)),
        damped_when_h_shrinks=max(history_growth(values, eta) for eta in SHRINK_RATIOS) < 1.0,
    )


# ---------------------------------------------------------------------------------------------
# The Pascal triangle: prediction and rescaling
# ---------------------------------------------------------------------------------------------


@cache
def pascal_matrix(q: int) -> np.ndarray:
    """The (q+1)×(q+1) upper triangle ``P[i, j] = C(j, i)``: ``P @ zn`` is the Taylor shift of the
    history polynomial by one step (``zn(0) = P zn``, Gear's predictor)."""
    P = np.zeros((q + 1, q + 1))
    for i in range(q + 1):
        for j in range(i, q + 1):
            P[i, j] = math.comb(j, i)
    P.setflags(write=False)
    return P


def predict(zn: np.ndarray, q: int, out: np.ndarray) -> np.ndarray:
    """``out[:q+1] = P zn[:q+1]``: the predicted history at t + h (``zn`` is left as it is, so that a
    rejected step needs no restore: the accepted history is still there).

    Computed as CVODE's ``cvPredict`` computes it, by additions alone: q passes of ``out[j−1] += out[j]``
    for j = q … k (pass k), the Taylor shift by repeated synthetic division, each pass one cumulative sum
    from the top row down. The order of the operations is fixed, so the result is the same on every machine
    (a BLAS product ``P @ zn`` rounds differently from one CPU kernel to another, with or without fused
    multiply-adds) and the compiled step loop (:mod:`gear_harness.methods.gear_kernel`) gives the same bits."""
    zp = out[: q + 1]
    zp[...] = zn[: q + 1]
    accumulate = np.add.accumulate
    for k in range(1, q + 1):
        rows = zp[k - 1 :][::-1]  # rows q, q−1, …, k−1: rows[i] += rows[i−1] is out[j−1] += out[j]
        accumulate(rows, axis=0, out=rows)
    return zp


def rescale(zn: np.ndarray, q: int, eta: float) -> None:
    """Rescale the history in place to the step ``eta h``: ``zn[j] *= eta^j`` (Nordsieck 1962), the
    powers formed by repeated multiplication (eta, eta·eta, …) as CVODE's ``cvRescale`` forms them, so that
    the compiled step loop gives the same bits (a vectorized ``pow`` need not round as the C library does)."""
    powers = np.multiply.accumulate(np.full(q, eta))
    zn[1 : q + 1] *= powers[:, None]


def correct(zp: np.ndarray, q: int, l: np.ndarray, acor: np.ndarray, out: np.ndarray) -> None:
    """``out[:q+1] = zp[:q+1] + l ⊗ acor``: the corrected history after an accepted step."""
    np.multiply.outer(l, acor, out=out[: q + 1])
    out[: q + 1] += zp[: q + 1]


def evaluate(zn: np.ndarray, x: np.ndarray | float) -> np.ndarray:
    """The history polynomial ``sum_j zn[j] x^j`` at ``x = (t − t_n)/h`` (Horner's rule).

    ``x`` scalar gives shape (n,); ``x`` of shape (m,) gives (n, m).
    """
    x = np.asarray(x)
    if x.ndim == 0:
        y = zn[-1].copy()
        for j in range(zn.shape[0] - 2, -1, -1):
            y *= x
            y += zn[j]
        return y
    y = np.repeat(zn[-1][:, None], x.size, axis=1)
    for j in range(zn.shape[0] - 2, -1, -1):
        y *= x
        y += zn[j][:, None]
    return y


# ---------------------------------------------------------------------------------------------
# Norms and step-size factors
# ---------------------------------------------------------------------------------------------


def error_weights(y: np.ndarray, rtol: np.ndarray | float, atol: np.ndarray | float) -> np.ndarray:
    """``ewt = 1 / (rtol |y| + atol)`` (scalar or per-component tolerances)."""
    return 1.0 / (rtol * np.abs(y) + atol)


def wrms_norm(v: np.ndarray, ewt: np.ndarray) -> float:
    """The weighted RMS norm ``sqrt(mean(|v ewt|^2))`` (real or complex ``v``; 0 for an empty one).

    The squares are summed in index order (``np.add.accumulate``, a plain recurrence), not by BLAS (whose
    ``ddot`` sums in an order of its own, different from one CPU kernel to another): the compiled step loop
    (:mod:`gear_harness.methods.gear_kernel`) sums the same way and gets the same bits."""
    w = v * ewt
    if w.dtype.kind == "c":
        w = np.abs(w)
    n = w.size
    return math.sqrt(np.add.accumulate(w * w)[-1] / n) if n else 0.0


def step_ratio(error_norm: float, order: int, bias: float, addon: float) -> float:
    """The step ratio eta that brings a local error of norm ``error_norm`` (∝ h^order) to 1/bias^order
    of the tolerance: ``1 / ((bias · error_norm)^(1/order) + addon)`` (CVODE's eta rule; the addon
    keeps it finite when the error is zero)."""
    return 1.0 / ((bias * error_norm) ** (1.0 / order) + addon)


def fd_jacobian_dense(fun, t: float, y: np.ndarray, f: np.ndarray, inc: np.ndarray) -> np.ndarray:
    """Forward differences, one call of ``fun`` per column (the dense finite-difference Jacobian of the Gear
    family and of the exponential methods)."""
    J = np.empty((y.size, y.size), dtype=np.result_type(y, f))
    yp = y.copy()
    for j in range(y.size):
        yp[j] = y[j] + inc[j]
        J[:, j] = (fun(t, yp) - f) / (yp[j] - y[j])
        yp[j] = y[j]
    return J

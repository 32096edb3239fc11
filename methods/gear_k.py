"""The fixed-step k-step Gear formula exactly as Wang & Wen (2006) write it, section 3, eq. 15–18.

eq. 15  x(t) ≈ q_{m,k}(t), the Lagrange polynomial through (t_{m−i}, x_{m−i}), i = 0 … k;
eq. 16  h q'_{m,k}(t_m) = h f(t_m, x_m), the remainder term dropped;
eq. 17  Σ_{i=0}^{k} c~_{k,i} x_{m−i} = h f_m, with c~_{k,i} = h l_i'(t_m) the derivatives of the Lagrange
        basis at t_m; on an equal grid c~_{k,0} = Σ_{j=1}^{k} 1/j and c~_{k,i} = (−1)^i C(k, i) / i;
eq. 18  x_m + Σ_{i=1}^{k} c_{k,i} x_{m−i} = h g_k f_m, c_{k,i} = c~_{k,i}/c~_{k,0}, g_k = 1/c~_{k,0}:
        the k-step algorithm of the Gear method (the BDF of order k), truncation error O(h^{k+1}) (eq. 19).

How it is run here (the paper leaves it to its reference [5]):

* **Corrector**: eq. 18 is implicit in x_m: ``x − h g_k f(t_m, x) = −Σ c_{k,i} x_{m−i}`` is solved by a
  modified Newton iteration on ``I − h g_k J`` (J analytic when the problem has one, differences
  otherwise), the LU factors kept while ``h g_k`` and J stay the same; J is evaluated again when the
  iteration converges slowly.
* **Predictor**: the polynomial through the last k+1 values extrapolated to t_m (eq. 15 one step on).
* **Start**: the first k−1 values come from the lowest-order member, k = 1 (backward Euler), made
  accurate enough by Richardson extrapolation: on each of the first k−1 steps backward Euler is run
  with 1, 2, …, k substeps and the results are extrapolated (Aitken–Neville, the error expansion of
  backward Euler is in powers of h), which gives local errors O(h^{k+1}) and keeps the order k. (Plain
  lower orders on the grid itself would leave an O(h²) error behind.)
* **The last step**, shortened by :func:`gear_harness.methods.fixed_step.step_grid` to end on t_end, uses eq. 17 on
  its actual nodes (the Lagrange construction on an unequal grid).
* f at the new point is taken from eq. 18 itself (``f_m = (x_m + Σ c x_{m−i}) / (h g_k)``), as BDF codes do.

References: Wang & Wen, J. Phys.: Conf. Ser. 48 (2006) 143–148; Gear 1971, ch. 11; Hairer & Wanner,
*Solving ODEs II* (1996), sec. III.1 (BDF) and IV.9 (extrapolation of the implicit Euler method).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from gear_harness.core import Capabilities, Problem, Status

from .fixed_step import FixedStepMethod, StepHistory
from .gear import IterationMatrix

#: the orders offered (BDF of order 7 and more is not zero-stable)
MAX_K = 6
#: the k of the registered ``gear-k``: order 4, A(α)-stable with α ≈ 73°, the highest order that still
#: covers stiff oscillatory problems reasonably; other k through ``GearK(k=…)``
DEFAULT_K = 4
#: the Newton iteration has converged when its correction is below this, relative to 1 + |x|
NEWTON_TOL = 1e-12
#: Newton iterations per attempt
NEWTON_MAXITER = 10
#: convergence rates above this count as a failure (J is refreshed and the solve tried once more)
NEWTON_MAX_RATE = 0.9
#: a converged solve that needed more iterations than this asks for a fresh J at the next step
NEWTON_SLOW_ITERS = 4


# ---------------------------------------------------------------------------------------------
# The Lagrange construction (eq. 15–17), in exact or floating-point arithmetic
# ---------------------------------------------------------------------------------------------


def lagrange_basis(nodes):
    """The coefficient lists (constant term first) of the Lagrange basis polynomials ``l_i`` on
    ``nodes``: ``l_i(nodes[j]) = δ_ij``. Works on Fractions (exact) as on floats."""
    basis = []
    for i, s_i in enumerate(nodes):
        poly = [1]
        denominator = 1
        for j, s_j in enumerate(nodes):
            if j == i:
                continue
            poly = [a - s_j * b for a, b in zip([0, *poly], [*poly, 0])]  # poly · (s − s_j)
            denominator *= s_i - s_j
        basis.append([c / denominator for c in poly])
    return basis


def lagrange_derivative_weights(nodes):
    """``l_i'(0)`` for the basis on ``nodes`` (node 0 is t_m, the others in units of h): eq. 17's
    ``c~_{k,i}`` when ``nodes = (0, −1, …, −k)``."""
    return [poly[1] if len(poly) > 1 else 0 * poly[0] for poly in lagrange_basis(nodes)]


def lagrange_value_weights(nodes, s):
    """``l_i(s)``: the weights of the value of the interpolating polynomial at ``s``."""
    weights = []
    for poly in lagrange_basis(nodes):
        value = 0 * s
        for c in reversed(poly):
            value = value * s + c
        weights.append(value)
    return weights


def gear_tilde_coefficients(k: int) -> tuple[Fraction, ...]:
    """eq. 17 in closed form: ``c~_{k,0} = Σ_{j=1}^k 1/j``, ``c~_{k,i} = (−1)^i C(k, i) / i``."""
    if not 1 <= k <= MAX_K:
        raise ValueError(f"k must be within 1..{MAX_K}, got {k}")
    first = sum((Fraction(1, j) for j in range(1, k + 1)), Fraction(0))
    return (first, *(Fraction((-1) ** i * math.comb(k, i), i) for i in range(1, k + 1)))


def gear_coefficients(k: int) -> tuple[tuple[Fraction, ...], Fraction]:
    """eq. 18: ``((c_{k,1}, …, c_{k,k}), g_k)`` exactly."""
    tilde = gear_tilde_coefficients(k)
    return tuple(c / tilde[0] for c in tilde[1:]), 1 / tilde[0]


@dataclass(frozen=True)
class StepFormula:
    """One step of eq. 18 on given nodes: ``x_m = psi + h g f(t_m, x_m)`` with ``psi = −Σ c_i x_{m−i}``,
    and the predictor weights ``p`` (``x_m(0) = Σ p_i x_{m−i}``)."""

    c: np.ndarray
    g: float
    p: np.ndarray


def equal_step_formula(k: int, n_predict: int) -> StepFormula:
    """eq. 18 on an equal grid, with a predictor through ``n_predict`` past values."""
    c, g = gear_coefficients(k)
    p = lagrange_value_weights([Fraction(-i) for i in range(1, n_predict + 1)], Fraction(0))
    return StepFormula(np.array([float(v) for v in c]), float(g), np.array([float(v) for v in p]))


def unequal_step_formula(t_new: float, past: np.ndarray, h: float, k: int, n_predict: int) -> StepFormula:
    """eq. 17 on the actual nodes ``t_new, past[0], …, past[k−1]`` (most recent first), step ``h``;
    the predictor through ``past[:n_predict]``."""
    offsets = list((np.asarray(past, dtype=float) - t_new) / h)
    tilde = lagrange_derivative_weights([0.0, *offsets[:k]])
    p = lagrange_value_weights(offsets[:n_predict], 0.0)
    return StepFormula(np.array(tilde[1:]) / tilde[0], 1.0 / tilde[0], np.array(p))


# ---------------------------------------------------------------------------------------------
# The Newton corrector
# ---------------------------------------------------------------------------------------------


@dataclass
class WorkCounts:
    njev: int = 0
    nlu: int = 0
    nfev_backend: int = 0


@dataclass
class NewtonCorrector:
    """Solves ``x = psi + hg f(t, x)`` by modified Newton on ``I − hg J``, keeping J and the LU factors."""

    problem: Problem
    counts: WorkCounts = field(default_factory=WorkCounts)

    def __post_init__(self) -> None:
        problem = self.problem
        self.matrix = IterationMatrix(
            self.counts, problem.n, np.dtype(float), problem.jac, problem.jac_sparsity if problem.jac is None else None,
            problem.rhs,
        )
        self.hg_factored: float | None = None  # the hg of the current LU factors (None: none usable)
        self.stale = True  # J should be evaluated before the next solve
        self.singular = False  # the last failure was a singular iteration matrix

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        self.counts.nfev_backend += 1
        return np.asarray(self.problem.rhs(t, x), dtype=float)

    def solve(self, t: float, x_pred: np.ndarray, psi: np.ndarray, hg: float) -> np.ndarray | None:
        """The converged x, or None when the iteration fails even with a fresh J."""
        weights = 1.0 / (NEWTON_TOL * (1.0 + np.abs(x_pred)))
        while True:
            fresh = self.stale and not self.matrix.constant
            if fresh:
                f = self.problem.rhs(t, x_pred) if self.matrix.kind == "fd" else None
                self.matrix.evaluate(t, x_pred, f, 1.0 / (1.0 + np.abs(x_pred)), hg)
                self.hg_factored = None
            self.stale = False
            if self.hg_factored != hg:
                self.hg_factored = hg if self.matrix.factor(hg) else None
            self.singular = self.hg_factored is None
            x, iterations = self._iterate(t, x_pred, psi, hg, weights) if self.hg_factored is not None else (None, 0)
            if x is not None:
                self.stale = iterations > NEWTON_SLOW_ITERS
                return x
            if fresh or self.matrix.constant:
                return None
            self.stale = True

    def _iterate(self, t, x_pred, psi, hg, weights):
        x = x_pred.copy()
        previous = math.inf
        for iteration in range(1, NEWTON_MAXITER + 1):
            residual = psi + hg * self.rhs(t, x) - x
            delta = self.matrix.solve(residual)
            x += delta
            size = math.sqrt(np.mean((delta * weights) ** 2))
            if not math.isfinite(size):
                return None, iteration
            rate = size / previous
            if size <= 1.0 or (iteration > 1 and rate < 1.0 and rate / (1.0 - rate) * size <= 1.0):
                return x, iteration
            if iteration > 1 and rate > NEWTON_MAX_RATE:
                return None, iteration
            previous = size
        return None, NEWTON_MAXITER


# ---------------------------------------------------------------------------------------------
# The method
# ---------------------------------------------------------------------------------------------


def extrapolated_backward_euler(corrector: NewtonCorrector, t: float, x: np.ndarray, H: float, stages: int):
    """One step of size H by backward Euler (the k = 1 Gear formula) with 1, 2, …, ``stages``
    substeps, extrapolated to order ``stages`` (Aitken–Neville on the harmonic sequence)."""
    table: list[np.ndarray] = []
    for j in range(1, stages + 1):
        delta = H / j
        y = x.copy()
        for i in range(1, j + 1):
            y_new = corrector.solve(t + i * delta, y, y, delta)
            if y_new is None:
                return None
            y = y_new
        row = [y]
        for level in range(1, j):
            ratio = j / (j - level)
            row.append(row[level - 1] + (row[level - 1] - table[level - 1]) / (ratio - 1.0))
        table = row
    return table[-1]


class GearK(FixedStepMethod):
    """The paper's k-step Gear formula (eq. 18) with a fixed step h: order k, Newton corrector.

    Named ``gear-k<k>`` unless given a ``name``; ``aliases`` are other names the registry resolves to this
    method (see :mod:`gear_harness.registry`)."""

    description_template = "fixed-step {k}-step Gear formula (BDF{k}) of Wang & Wen (2006) eq. 18, Newton corrector"

    def __init__(self, k: int = DEFAULT_K, name: str | None = None, aliases: tuple[str, ...] = ()):
        if not 1 <= k <= MAX_K:
            raise ValueError(f"k must be within 1..{MAX_K}, got {k}")
        self.k = k
        self.name = name or f"gear-k{k}"
        self.aliases = aliases
        self.capabilities = Capabilities(
            fixed_step=True, order=k, implicit=True, uses_jacobian=True, sparse_jacobian=True, events=True
        )
        self.description = self.description_template.format(k=k)
        self.citation = "Wang & Wen, J. Phys.: Conf. Ser. 48 (2006) 143, eq. 15-18; Gear (1971), ch. 11"
        self.version = f"1-k{k}"
        self._formulas = {n: equal_step_formula(k, n) for n in (k, k + 1)}

    def integrate(self, problem: Problem, ts: np.ndarray) -> StepHistory:
        k = self.k
        history = StepHistory(ys=np.empty((ts.size, problem.n)), fs=np.empty((ts.size, problem.n)))
        corrector = NewtonCorrector(problem)
        ys, fs = history.ys, history.fs
        ys[0] = problem.y0
        fs[0] = corrector.rhs(ts[0], ys[0])
        h = ts[1] - ts[0]
        last = ts.size - 1
        for m in range(1, ts.size):
            if m < k:
                x = extrapolated_backward_euler(corrector, ts[m - 1], ys[m - 1], ts[m] - ts[m - 1], k)
                fx = corrector.rhs(ts[m], x) if x is not None else None
            else:
                n_predict = min(m, k + 1)
                if m == last and ts[m] - ts[m - 1] != h:
                    formula = unequal_step_formula(ts[m], ts[m - 1 :: -1][: k + 1], ts[m] - ts[m - 1], k, n_predict)
                    hm = ts[m] - ts[m - 1]
                else:
                    formula, hm = self._formulas[n_predict], h
                past = ys[m - 1 :: -1]
                psi = -(formula.c @ past[:k])
                x_pred = formula.p @ past[:n_predict]
                x = corrector.solve(ts[m], x_pred, psi, hm * formula.g)
                fx = (x - psi) / (hm * formula.g) if x is not None else None
            if x is None:
                history.status = Status.FAILED
                history.message = (
                    f"the iteration matrix I - h*g_k*J of the {k}-step Gear formula is singular at t={ts[m]:.6g}"
                    if corrector.singular
                    else f"the Newton iteration of the {k}-step Gear formula did not converge at t={ts[m]:.6g} "
                    f"(the step h={h:.3g} may be too large for this problem)"
                )
                break
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(fx))):
                history.status, history.message = Status.DIVERGED, f"non-finite state at t={ts[m]:.6g}"
                break
            ys[m], fs[m] = x, fx
            history.n = m
        history.counters = {"njev": corrector.counts.njev, "nlu": corrector.counts.nlu,
                            "nfev_backend": corrector.counts.nfev_backend}
        return history


#: Table 1's member, k = 4; ``gear-k4`` is another name for it (one method, one row in a run over every method)
gear_k = GearK(DEFAULT_K, name="gear-k", aliases=(f"gear-k{DEFAULT_K}",))
#: the other members of the family, registered as ``gear-k1`` … ``gear-k6`` (``gear-k`` is k = 4), so that the
#: reproduction can show every k the paper's eq. 18 allows beside the one Table 1 uses
gear_k1, gear_k2, gear_k3, gear_k5, gear_k6 = (GearK(k) for k in (1, 2, 3, 5, 6))

"""The fixed-step Adams–Bashforth–Moulton predictor–corrector of order k = 1 … 5 (PECE), started by RK4.

One step from t_{m−1} to t_m = t_{m−1} + h::

    P   y_m(0) = y_{m−1} + h Σ_{j=1}^{k}   β_j f_{m−j}            Adams–Bashforth, k steps, order k
    E   f_m(0) = f(t_m, y_m(0))
    C   y_m    = y_{m−1} + h (β*_0 f_m(0) + Σ_{j=1}^{k−1} β*_j f_{m−j})   Adams–Moulton, k−1 steps, order k
    E   f_m    = f(t_m, y_m)

The weights are integrals of the Lagrange basis of the f values over the step (HNW I, III.1):
``β_j = ∫_{−1}^{0} l_j(s) ds`` on the nodes s = −1 … −k (predictor) and 0 … −(k−1) (corrector), in
units of h with s = 0 at t_m. They are exact rationals on the equal grid; the last step, shortened to
end on t_end, uses the same integrals on its actual nodes. The first k−1 steps are classical RK4 steps
(local error O(h^5), enough for the order k ≤ 5).

References: Hairer, Nørsett & Wanner, *Solving ODEs I*, 2nd ed. (1993), sec. III.1 (Adams methods)
and III.1 eq. (1.5)/(1.9) for the coefficients; Gear (1971), ch. 7 (PECE modes).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from gear_harness.core import Capabilities, Problem, Status

from .fixed_step import FixedStepMethod, StepHistory, rk4
from .gear_k import lagrange_basis

MAX_K = 5
DEFAULT_K = 4


def lagrange_integral_weights(nodes, a, b):
    """``∫_a^b l_i(s) ds`` for the Lagrange basis on ``nodes`` (exact on Fractions)."""
    weights = []
    for poly in lagrange_basis(nodes):
        antiderivative = [c / (i + 1) for i, c in enumerate(poly)]
        value_b = sum(c * b ** (i + 1) for i, c in enumerate(antiderivative))
        value_a = sum(c * a ** (i + 1) for i, c in enumerate(antiderivative))
        weights.append(value_b - value_a)
    return weights


def adams_bashforth_weights(k: int, nodes=None):
    """The k-step Adams–Bashforth weights of f_{m−1} … f_{m−k} (nodes −1 … −k unless given)."""
    nodes = [Fraction(-j) for j in range(1, k + 1)] if nodes is None else nodes
    return lagrange_integral_weights(nodes, nodes[0] * 0 - 1, nodes[0] * 0)


def adams_moulton_weights(k: int, nodes=None):
    """The Adams–Moulton weights of order k: f_m, f_{m−1} … f_{m−k+1} (nodes 0 … −(k−1) unless given)."""
    nodes = [Fraction(-j) for j in range(k)] if nodes is None else nodes
    return lagrange_integral_weights(nodes, nodes[0] * 0 - 1, nodes[0] * 0)


class AdamsPECE(FixedStepMethod):
    """Adams–Bashforth–Moulton PECE of order k with a fixed step h."""

    def __init__(self, k: int = DEFAULT_K, name: str | None = None):
        if not 1 <= k <= MAX_K:
            raise ValueError(f"k must be within 1..{MAX_K}, got {k}")
        self.k = k
        self.name = name or f"adams{k}"
        self.capabilities = Capabilities(fixed_step=True, order=k, events=True)
        self.description = f"fixed-step Adams-Bashforth-Moulton PECE of order {k}, started by RK4"
        self.citation = "Hairer, Norsett & Wanner, Solving ODEs I (1993), sec. III.1"
        self.version = f"1-k{k}"
        self._predictor = np.array([float(w) for w in adams_bashforth_weights(k)])
        self._corrector = np.array([float(w) for w in adams_moulton_weights(k)])

    def _weights(self, ts: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray, float]:
        """The weights of step m: the equal-grid ones, or those on the actual nodes of a shortened step."""
        h = ts[m] - ts[m - 1]
        if m < ts.size - 1 or m < 2 or h == ts[1] - ts[0]:
            return self._predictor, self._corrector, h
        nodes = list((ts[m - 1 :: -1][: self.k] - ts[m]) / h)
        predictor = np.array(adams_bashforth_weights(self.k, nodes))
        corrector = np.array(adams_moulton_weights(self.k, [0.0, *nodes[: self.k - 1]]))
        return predictor, corrector, h

    def integrate(self, problem: Problem, ts: np.ndarray) -> StepHistory:
        k = self.k
        history = StepHistory(ys=np.empty((ts.size, problem.n)), fs=np.empty((ts.size, problem.n)))
        ys, fs = history.ys, history.fs
        ys[0] = problem.y0
        fs[0] = problem.rhs(ts[0], ys[0])
        nfev = 1
        for m in range(1, ts.size):
            if m < k:
                ys[m] = rk4.advance(problem, ts[m - 1], ys[m - 1], fs[m - 1], ts[m] - ts[m - 1])
                nfev += 3
            else:
                predictor, corrector, h = self._weights(ts, m)
                past = fs[m - 1 :: -1]
                y_pred = ys[m - 1] + h * (predictor @ past[:k])
                f_pred = problem.rhs(ts[m], y_pred)
                ys[m] = ys[m - 1] + h * (corrector[0] * f_pred + corrector[1:] @ past[: k - 1])
                nfev += 1
            if np.all(np.isfinite(ys[m])):
                fs[m] = problem.rhs(ts[m], ys[m])
                nfev += 1
            if not (np.all(np.isfinite(ys[m])) and np.all(np.isfinite(fs[m]))):
                history.status, history.message = Status.DIVERGED, f"non-finite state at t={ts[m]:.6g}"
                break
            history.n = m
        history.counters = {"njev": 0, "nlu": 0, "nfev_backend": nfev}
        return history


adams = AdamsPECE(DEFAULT_K, name="adams")

"""The linear algebra of the handwritten Gear method (:mod:`gear_harness.methods.gear`): the Jacobian J (analytic,
constant, or by finite differences, dense or on a sparsity pattern) and the LU factors of the iteration matrix
``M = I − gamma J`` of its Newton corrector. The Python step loop calls :class:`IterationMatrix` for everything; the
compiled one (gear_kernel.pyx) calls it to evaluate J and for a sparse M, and factors a dense M itself with the same
LAPACK routines.

Glossary: ``J`` ∂f/∂y; ``gamma`` h / l[1] (:mod:`gear_harness.methods.nordsieck`); ``ewt`` the error weights.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
from scipy.linalg import get_lapack_funcs
from scipy.sparse.linalg import splu

from .nordsieck import fd_jacobian_dense, wrms_norm

EPS = np.finfo(float).eps

#: fill-reducing ordering of the sparse LU: minimum degree on the pattern of Mᵀ + M. Jacobians of PDE
#: discretizations have (nearly) symmetric patterns, where SuperLU's default (COLAMD, which orders for
#: MᵀM) fills much more (the 2-D Brusselator's figures are in results/benchmarks/gear.md)
SPARSE_ORDERING = "MMD_AT_PLUS_A"

#: increments of a finite-difference Jacobian: sqrt(eps) · |y_j|, at least MIN_INC_MULT · |h| eps n ‖f‖ / ewt_j
MIN_INC_MULT = 1000.0




def group_columns(pattern: scipy.sparse.csc_matrix) -> list[np.ndarray]:
    """Greedy grouping of the columns of a sparsity pattern so that no two columns of a group share a
    row (Curtis, Powell & Reid 1974): a finite-difference Jacobian needs one call per group."""
    n_rows = pattern.shape[0]
    used: list[np.ndarray] = []
    members: list[list[int]] = []
    indptr, indices = pattern.indptr, pattern.indices
    for col in range(pattern.shape[1]):
        rows = indices[indptr[col] : indptr[col + 1]]
        for g, mask in enumerate(used):
            if not mask[rows].any():
                mask[rows] = True
                members[g].append(col)
                break
        else:
            mask = np.zeros(n_rows, dtype=bool)
            mask[rows] = True
            used.append(mask)
            members.append([col])
    return [np.array(m) for m in members]


def fd_increments(y: np.ndarray, f: np.ndarray, ewt: np.ndarray, h: float) -> np.ndarray:
    """The increments of a difference-quotient Jacobian (CVODE's rule): sqrt(eps)|y_j|, but at least
    ``MIN_INC_MULT |h| eps n ‖f‖ / ewt_j`` so that zero components are perturbed on the scale of the
    tolerance."""
    fnorm = wrms_norm(f, ewt)
    min_inc = MIN_INC_MULT * abs(h) * EPS * y.size * fnorm if fnorm > 0 else 1.0
    return np.maximum(math.sqrt(EPS) * np.abs(y), min_inc / ewt)


def fd_jacobian_sparse(
    fun, t: float, y: np.ndarray, f: np.ndarray, inc: np.ndarray, pattern: scipy.sparse.csc_matrix, groups
) -> scipy.sparse.csc_matrix:
    """Forward differences on a sparsity pattern, one call of ``fun`` per group of columns."""
    data = np.empty(pattern.nnz, dtype=np.result_type(y, f))
    cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
    rows = pattern.indices
    for group in groups:
        yp = y.copy()
        yp[group] += inc[group]
        df = fun(t, yp) - f
        step = yp - y
        positions = np.concatenate([np.arange(pattern.indptr[c], pattern.indptr[c + 1]) for c in group])
        data[positions] = df[rows[positions]] / step[cols[positions]]
    return scipy.sparse.csc_matrix((data, rows.copy(), pattern.indptr.copy()), shape=pattern.shape)


class IterationMatrix:
    """The Jacobian J (analytic, constant, or by differences) and the LU factors of ``M = I − gamma J``.

    ``evaluate(t, y, f, ewt, h)`` refreshes J (counted in ``owner.njev``); ``factor(gamma)`` forms and
    factors M (counted in ``owner.nlu``) and returns False when M is singular; ``solve(r)`` solves
    ``M x = r``. ``fd_fun`` is the right-hand side used for difference quotients (an uncounted one).
    """

    def __init__(self, owner, n: int, dtype, jac, jac_sparsity, fd_fun):
        self.owner = owner
        self.n = n
        self.dtype = dtype
        self.fd_fun = fd_fun
        self.pattern = None
        self.groups = None
        if jac is None:
            self.kind = "fd"
            if jac_sparsity is not None:
                self.pattern = scipy.sparse.csc_matrix(jac_sparsity, dtype=bool).astype(float)
                self.pattern.sort_indices()
                self.groups = group_columns(self.pattern)
            self.J = None
        elif callable(jac):
            self.kind = "callable"
            self.jac = jac
            self.J = None
        else:
            self.kind = "constant"
            self.J = self._convert(jac)
        self.constant = self.kind == "constant"
        self.sparse = self.pattern is not None or (self.J is not None and scipy.sparse.issparse(self.J))
        self.identity = scipy.sparse.identity(n, dtype=self.dtype, format="csc") if self.sparse else None
        self._getrf, self._getrs = get_lapack_funcs(("getrf", "getrs"), (np.empty(0, dtype=self.dtype),))
        self.lu = None

    def _convert(self, J):
        n = self.n
        if scipy.sparse.issparse(J):
            J = scipy.sparse.csc_matrix(J, dtype=self.dtype)
        else:
            J = np.asarray(J, dtype=self.dtype)
        if J.shape != (n, n):
            raise ValueError(f"`jac` is expected to have shape {(n, n)}, but actually has {J.shape}.")
        return J

    def evaluate(self, t: float, y: np.ndarray, f: np.ndarray, ewt: np.ndarray, h: float) -> None:
        if self.kind == "constant":
            return
        self.owner.njev += 1
        if self.kind == "callable":
            J = self._convert(self.jac(t, y))
            if self.J is None:
                self.sparse = scipy.sparse.issparse(J)
                if self.sparse:
                    self.identity = scipy.sparse.identity(self.n, dtype=self.dtype, format="csc")
            elif scipy.sparse.issparse(J) != self.sparse:
                raise ValueError("`jac` returned a dense matrix once and a sparse one another time")
            self.J = J
            return
        inc = fd_increments(y, f, ewt, h)
        if self.pattern is None:
            self.J = fd_jacobian_dense(self.fd_fun, t, y, f, inc)
        else:
            self.J = fd_jacobian_sparse(self.fd_fun, t, y, f, inc, self.pattern, self.groups)

    def factor(self, gamma: float) -> bool:
        self.owner.nlu += 1
        if self.sparse:
            M = (self.identity - gamma * self.J).tocsc()
            try:
                self.lu = splu(M, permc_spec=SPARSE_ORDERING)
            except RuntimeError:  # "Factor is exactly singular"
                self.lu = None
                return False
            return True
        M = self.J * (-gamma)
        M.flat[:: self.n + 1] += 1.0
        lu, piv, info = self._getrf(M, overwrite_a=True)
        if info != 0 or not np.isfinite(lu).all():
            self.lu = None
            return False
        self.lu = (lu, piv)
        return True

    def solve(self, r: np.ndarray) -> np.ndarray:
        if self.sparse:
            return self.lu.solve(r)
        x, _ = self._getrs(self.lu[0], self.lu[1], r, 0, 1)  # trans=0, overwrite_b=1 (positional: faster)
        return x

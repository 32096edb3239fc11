"""SUNDIALS 7 CVODE, BDF and Adams, through scikit-sundae (``sksundae.cvode.CVODE``), the wheel that bundles it.

``sundae-cvode-bdf``: variable-order (1–5) BDF, Newton iteration, CVODE's dense direct solver, the problem's
analytic Jacobian when it has one (a sparse one is densified), else CVODE's difference quotients; refuses
problems whose dense n × n matrices are not affordable (:data:`DENSE_MATRIX_LIMIT`). ``sundae-cvode-bdf-band``:
the same with CVODE's band solver, half-bandwidths read from the problem's declared pattern ``jac_sparsity``
(unsupported without one, or when its band matrices would exceed :data:`DENSE_MATRIX_LIMIT`; the analytic
Jacobian goes through scikit-sundae's n × n template, so above that limit CVODE's band difference quotients
are used instead). ``sundae-cvode-bdf-sparse``: the
same with the sparse direct solver (SuperLU_MT, one thread) on the pattern ``jac_sparsity`` (plus the diagonal),
filled from the analytic (sparse) Jacobian, else by scikit-sundae's grouped difference quotients on the
pattern; unsupported without a pattern. ``sundae-cvode-adams``: Adams–Moulton orders 1–12; scikit-sundae
offers no fixed-point iteration, so it is Newton with the dense solver (unlike ``cvode-adams``).

Called directly (not through the runner, which asks :meth:`SundaeCVODE.unsupported_reason` first) on a
problem without a pattern, the band and sparse methods take the full pattern, so the conformance kit runs.

The binding's self-check (:func:`binding_check`, once per process), as for scikits.odes: a stiff 2 × 2 linear
system solved as given and with the analytic Jacobian, the scalar rtol and the scalar atol each multiplied by
1 + 2⁻³⁰ (exact in float32, below its resolution): in double precision each changes CVODE's answer. A value
that leaves it bit for bit the same reached CVODE rounded, and the methods are unavailable; so are they when the
wheel declares a ``sunrealtype`` other than double.

Counters. scikit-sundae 1.2.0 exposes only ``CVodeGetNumRhsEvals`` and ``CVodeGetNumJacEvals`` (its result's
``nfev``, ``njev``); steps are counted here, in the accuracy run, by driving CVODE one step at a time.

=============  ===========================================================================================
ours           scikit-sundae
=============  ===========================================================================================
nfev_backend   result ``nfev`` (CVODE's nfe: the difference-quotient Jacobian's rhs calls are not in it)
njev           result ``njev`` (``CVodeGetNumJacEvals``: analytic and difference-quotient Jacobians alike;
               the harness's own count replaces it when the analytic one was used)
nlu            ``None`` (``CVodeGetNumLinSolvSetups`` is not exposed)
nsteps         the number of CVODE's one-step returns, with ``t_eval`` or events (the accuracy run); ``None``
               without them (timing runs: one normal-mode ``CVode`` call to t_end, no Python per step)
nreject        ``None`` (``CVodeGetNumErrTestFails`` and convergence failures are not exposed)
=============  ===========================================================================================

Both drives take the same steps (``tstop`` = t_end in each): the accuracy run's ``y_final`` is the timing
run's, bit for bit (tests/test_sundae.py). ``t_eval`` values come from CVODE's interpolant (``CVodeGetDky``
through a normal-mode call at a time inside the last step), as scikits.odes' normal mode gives them.

Events are located here, not by CVODE's root finder: its root functions would be re-checked by every
interpolating call and report phantom roots. After each step a sign change of g (in the event's
``direction``) or a g exactly 0 at the step's end is a root; it is located on CVODE's interpolant by CVODE's
own Illinois iteration (``cvRootfind``: same tolerance 100 u (|t| + |h|), same safeguards), which returns the
end of the final bracket past the crossing. A g that is 0 at t0 is not a root (as in CVODE). A terminal event
stops the solve at its first root.
"""

from __future__ import annotations

import contextlib
import functools
import io
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from gear_harness.core import Capabilities, Counters, Method, Problem, Request, Solution, Status

INSTALL_HINT = "install the wheel: `pip install scikit-sundae==1.2.0` (it bundles SUNDIALS 7.9.0; no compiler)"
CITATION = (
    "Hindmarsh et al., SUNDIALS, ACM TOMS 31 (2005); Gardner et al., ACM TOMS 48 (2022); via scikit-sundae "
    "(C. R. Randall, National Laboratory of the Rockies)"
)

try:
    import sksundae
    from sksundae.cvode import CVODE as _SundaeSolver

    _IMPORT_ERROR: Exception | None = None
except Exception as exc:  # noqa: BLE001 - any import failure means "unavailable", with the hint
    sksundae = _SundaeSolver = None
    _IMPORT_ERROR = exc

#: as methods/cvode.py: the dense solver refuses a problem whose n × n matrix of doubles exceeds this (bytes)
DENSE_MATRIX_LIMIT = 2**28
#: the right-hand side callback tests the last slope for NaN and Inf at every this many calls
FINITE_CHECK_EVERY = 64
#: CVODE's root tolerance is this many units of roundoff of |t| + |h| (cvode.c, ``cv_ttol``)
ROOT_TOLERANCE_ULPS = 100.0
#: CVODE's flag on reaching tstop
TSTOP_RETURN = 1

PROBE_MATRIX = np.array([[-1000.0, 1.0], [0.0, -1.0]])
PROBE_Y0 = (1.0, 1.0)
PROBE_RTOL = 2.0**-14
PROBE_ATOL = 2.0**-20
PROBE_PERTURBATION = 2.0**-30


class NonFiniteSlope(FloatingPointError):
    """The right-hand side returned NaN or Inf; the run stops as diverged."""


# ---------------------------------------------------------------------------------------------
# The binding: its build and its self-check
# ---------------------------------------------------------------------------------------------


def declared_realtype() -> str | None:
    """The ``sunrealtype`` the installed wheel was built with (its config ``SUNDIALS_FLOAT_TYPE``), if any."""
    try:
        import importlib

        return importlib.import_module("sksundae._cy_common").config.get("SUNDIALS_FLOAT_TYPE")
    except Exception:  # noqa: BLE001
        return None


def sundae_build() -> str | None:
    """``scikit-sundae 1.2.0 (SUNDIALS 7.9.0, sunrealtype double)``; None when it is not importable."""
    if sksundae is None:
        return None
    return (f"scikit-sundae {sksundae.__version__} (SUNDIALS {sksundae.SUNDIALS_VERSION}, "
            f"sunrealtype {declared_realtype()})")


@dataclass(frozen=True)
class BindingCheck:
    """What the self-check found: what reached CVODE rounded (``rounded``), the declared ``sunrealtype``, or why
    the check could not run (``error``)."""

    rounded: tuple[str, ...] = ()
    error: str | None = None
    declared: str | None = None

    def refusal(self) -> str | None:
        """``None`` when the binding hands CVODE double precision, else why the methods are unavailable."""
        if self.error is not None:
            return f"the self-check of scikit-sundae could not run ({self.error}); {INSTALL_HINT}"
        if self.declared != "double":
            return (f"scikit-sundae's SUNDIALS is built with sunrealtype {self.declared!r}, not double; "
                    f"{INSTALL_HINT}")
        if self.rounded:
            return (f"scikit-sundae rounds what it hands CVODE to single precision: {', '.join(self.rounded)} "
                    f"(changing them by 1 + 2^-30 leaves CVODE's answer bit for bit the same); {INSTALL_HINT}")
        return None


def _probe_solve(solver_class, jac_scale: float = 1.0, rtol: float = PROBE_RTOL,
                 atol: float = PROBE_ATOL) -> np.ndarray:
    def rhs(t, y, yp):
        yp[:] = PROBE_MATRIX @ y

    def jacfn(t, y, yp, J):
        J[:, :] = PROBE_MATRIX * jac_scale

    result = solver_class(rhs, jacfn=jacfn, method="BDF", rtol=rtol, atol=atol).solve([0.0, 0.5, 1.0], PROBE_Y0)
    if result.status < 0:
        raise RuntimeError(f"CVODE flag {result.status} on the probe system: {result.message}")
    return np.array(result.y[-1], dtype=float)


def check_binding(solver_class, declared: str | None) -> BindingCheck:
    """The self-check of ``solver_class`` (``sksundae.cvode.CVODE`` or a stand-in with its signature)."""
    perturbed = 1.0 + PROBE_PERTURBATION
    probes = {"the analytic Jacobian's entries": {"jac_scale": perturbed},
              "scalar rtol": {"rtol": PROBE_RTOL * perturbed}, "scalar atol": {"atol": PROBE_ATOL * perturbed}}
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            base = _probe_solve(solver_class)
            rounded = tuple(what for what, change in probes.items()
                            if np.array_equal(_probe_solve(solver_class, **change), base))
    except Exception as exc:  # noqa: BLE001 - a binding that cannot solve the probe is not usable either
        return BindingCheck(error=f"{type(exc).__name__}: {exc}", declared=declared)
    return BindingCheck(rounded=rounded, declared=declared)


@functools.cache
def binding_check() -> BindingCheck:
    """:func:`check_binding` of the installed scikit-sundae, once per process."""
    return check_binding(_SundaeSolver, declared_realtype())


# ---------------------------------------------------------------------------------------------
# Jacobians: dense, band and sparse templates
# ---------------------------------------------------------------------------------------------


def _dense(matrix, n: int) -> np.ndarray:
    dense = matrix.toarray() if scipy.sparse.issparse(matrix) else np.asarray(matrix, dtype=float)
    if dense.shape != (n, n):
        raise ValueError(f"the Jacobian has shape {dense.shape}, expected {(n, n)}")
    return dense


def pattern_of(problem: Problem) -> scipy.sparse.csc_matrix:
    """The problem's declared Jacobian pattern with the diagonal (CVODE adds I − γJ), as a canonical CSC
    matrix of ones with 32-bit indices (scikit-sundae's ``sunindextype`` is int); the full pattern without one."""
    n = problem.n
    base = (scipy.sparse.csc_matrix(np.ones((n, n))) if problem.jac_sparsity is None
            else scipy.sparse.csc_matrix(problem.jac_sparsity, dtype=float))
    pattern = (abs(base) + scipy.sparse.identity(n, format="csc")).tocsc()
    pattern.sum_duplicates()
    pattern.sort_indices()
    pattern.data[:] = 1.0
    pattern.indices = pattern.indices.astype(np.int32)
    pattern.indptr = pattern.indptr.astype(np.int32)
    return pattern


def bandwidths(pattern) -> tuple[int, int]:
    """``(lband, uband)`` of a pattern: the largest i − j and j − i of its entries."""
    coo = scipy.sparse.coo_matrix(pattern)
    offsets = coo.row.astype(np.int64) - coo.col.astype(np.int64)
    return int(max(offsets.max(initial=0), 0)), int(max(-offsets.min(initial=0), 0))


class SparseTemplate:
    """Fills scikit-sundae's sparse Jacobian template (the values of ``pattern`` in CSC order) from a Jacobian,
    dense or sparse; an entry outside the pattern raises ``ValueError`` naming it."""

    def __init__(self, pattern: scipy.sparse.csc_matrix):
        self.pattern, self.n = pattern, pattern.shape[0]
        coo = pattern.tocoo()  # CSC order: by column, then row, so the keys are sorted
        self.keys = coo.col.astype(np.int64) * self.n + coo.row

    def values(self, matrix) -> np.ndarray:
        J = scipy.sparse.csc_matrix(matrix)
        if J.shape != (self.n, self.n):
            raise ValueError(f"the Jacobian has shape {J.shape}, expected {(self.n, self.n)}")
        J.sum_duplicates()
        J.sort_indices()
        if np.array_equal(J.indptr, self.pattern.indptr) and np.array_equal(J.indices, self.pattern.indices):
            return J.data
        coo = J.tocoo()
        keys = coo.col.astype(np.int64) * self.n + coo.row
        where = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
        outside = self.keys[where] != keys
        if outside.any():
            i, j = coo.row[outside][0], coo.col[outside][0]
            raise ValueError(f"the Jacobian has an entry at ({i}, {j}), outside the declared pattern jac_sparsity")
        out = np.zeros(self.keys.size)
        out[where] = coo.data
        return out


# ---------------------------------------------------------------------------------------------
# Events: located on CVODE's interpolant, as cvRootfind does
# ---------------------------------------------------------------------------------------------


def illinois(phi, t_lo: float, g_lo: float, t_hi: float, g_hi: float, ttol: float) -> float:
    """The root of ``phi`` in (t_lo, t_hi], where g_lo and g_hi (≠ 0) have opposite signs: CVODE's
    ``cvRootfind`` for one function, returning the end of its final bracket past the crossing."""
    alpha, side, side_before = 1.0, 0, -1
    while abs(t_hi - t_lo) > ttol:
        alpha = (alpha * 2.0 if side == 2 else alpha * 0.5) if side_before == side else 1.0
        t_mid = t_hi - (t_hi - t_lo) * g_hi / (g_hi - alpha * g_lo)
        fraction = abs(t_hi - t_lo) / ttol
        inset = 0.1 if fraction > 5.0 else 0.5 / fraction
        if abs(t_mid - t_lo) < 0.5 * ttol:
            t_mid = t_lo + inset * (t_hi - t_lo)
        if abs(t_hi - t_mid) < 0.5 * ttol:
            t_mid = t_hi - inset * (t_hi - t_lo)
        g_mid = phi(t_mid)
        side_before = side
        if g_mid == 0.0:
            return t_mid
        if np.sign(g_mid) != np.sign(g_lo):
            t_hi, g_hi, side = t_mid, g_mid, 1
        else:
            t_lo, g_lo, side = t_mid, g_mid, 2
    return t_hi


class RootTracker:
    """The events' roots step by step: ``advance`` looks at (t_lo, t_hi] and returns the roots found there, in
    order, as ``(t, index)``, up to the first of a terminal event."""

    def __init__(self, events, t0: float, y0: np.ndarray):
        self.events = tuple(events)
        self.g = np.array([e.fun(t0, y0) for e in self.events], dtype=float)
        self.sign = np.sign(self.g)  # 0: g is 0 there, not a root; the next nonzero value sets it

    def advance(self, t_lo: float, t_hi: float, y_hi: np.ndarray, interpolate) -> list[tuple[float, int]]:
        ttol = ROOT_TOLERANCE_ULPS * np.finfo(float).eps * (abs(t_hi) + abs(t_hi - t_lo))
        found = []
        for index, event in enumerate(self.events):
            g_lo, s_lo = self.g[index], self.sign[index]
            g_hi = float(event.fun(t_hi, y_hi))
            s_hi = np.sign(g_hi)
            self.g[index], self.sign[index] = g_hi, s_hi
            if s_lo == 0 or s_hi == s_lo or (event.direction and np.sign(event.direction) != -s_lo):
                continue
            if s_hi == 0:
                found.append((t_hi, index))
                continue

            def phi(t, fun=event.fun):
                return float(fun(t, interpolate(t)))

            found.append((illinois(phi, t_lo, g_lo, t_hi, g_hi, ttol), index))
        found.sort()
        for t, index in found:
            if self.events[index].terminal:
                return [root for root in found if root[0] <= t]
        return found


# ---------------------------------------------------------------------------------------------
# The methods
# ---------------------------------------------------------------------------------------------


class SundaeCVODE(Method):
    """CVODE through scikit-sundae with ``lmm`` ("BDF" or "Adams") and direct linear solver ``linsolver``
    ("dense", "band" or "sparse")."""

    def __init__(self, name: str, lmm: str, linsolver: str, capabilities: Capabilities, description: str):
        self.name, self.lmm, self.linsolver = name, lmm, linsolver
        self.capabilities, self.description, self.citation = capabilities, description, CITATION
        self.version = sundae_build() or "absent"

    def availability(self) -> str | None:
        if _IMPORT_ERROR is not None:
            return f"scikit-sundae is not importable ({type(_IMPORT_ERROR).__name__}: {_IMPORT_ERROR}); {INSTALL_HINT}"
        return binding_check().refusal()

    def unsupported_reason(self, problem: Problem) -> str | None:
        reason = super().unsupported_reason(problem)
        if reason is not None:
            return reason
        n = problem.n
        if self.linsolver == "dense" and 8 * n**2 > DENSE_MATRIX_LIMIT:
            return (f"{self.name} would hold dense {n} x {n} matrices ({8 * n**2 / 2**20:.0f} MB each) and factor "
                    f"one densely at every setup; for large sparse problems use {sundae_cvode_bdf_sparse.name}")
        if self.linsolver in ("band", "sparse") and problem.jac_sparsity is None:
            return (f"{self.name} needs the Jacobian's pattern before the first step, and problem "
                    f"{problem.name!r} declares none (Problem.jac_sparsity); use {sundae_cvode_bdf.name}")
        if self.linsolver == "band":
            lband, uband = bandwidths(pattern_of(problem))
            stored = 2 * lband + uband + 1  # the band LU keeps lband more diagonals above for its fill-in
            if 8 * stored * n > DENSE_MATRIX_LIMIT:
                return (f"{self.name}: the declared pattern of problem {problem.name!r} has half-bandwidths "
                        f"{lband} (lower) and {uband} (upper): its {n} x {stored} band matrices "
                        f"({8 * stored * n / 2**20:.0f} MB each) are not affordable; use "
                        f"{sundae_cvode_bdf_sparse.name}")
        return None

    def _options(self, problem: Problem, request: Request) -> dict:
        atol = request.atol
        options = dict(method=self.lmm, rtol=float(request.rtol),
                       atol=[float(a) for a in np.ravel(atol)] if np.ndim(atol) else float(atol),
                       linsolver=self.linsolver, max_num_steps=int(request.max_steps))
        jac, n = problem.jac, problem.n
        if self.linsolver == "sparse":
            pattern = pattern_of(problem)
            options["sparsity"] = pattern
            if jac is not None:
                template = SparseTemplate(pattern)

                def sparse_jacfn(t, y, yp, JJ):
                    JJ[:] = template.values(jac(t, y))

                options["jacfn"] = sparse_jacfn
            return options
        if self.linsolver == "band":
            options["lband"], options["uband"] = bandwidths(pattern_of(problem))
        if jac is not None and 8 * n**2 <= DENSE_MATRIX_LIMIT:  # the band solver's template is n x n too

            def jacfn(t, y, yp, JJ):
                JJ[:, :] = _dense(jac(t, y), n)

            options["jacfn"] = jacfn
        return options

    def solve(self, problem: Problem, request: Request) -> Solution:
        refusal = self.availability()
        if refusal is not None:
            return Solution.failure(Status.UNAVAILABLE, refusal)
        rhs, calls, last = problem.rhs, [0], [None, np.zeros(0)]

        def rhsfn(t, y, yp):
            calls[0] += 1
            if calls[0] % FINITE_CHECK_EVERY == 0 and not np.isfinite(last[1]).all():
                raise NonFiniteSlope(f"the right-hand side is not finite at t={last[0]:.6g}")
            f = rhs(t, y)
            yp[:] = f
            last[0], last[1] = t, f

        with warnings.catch_warnings():  # "custom sparse Jacobian approximation will be ignored": as meant
            warnings.simplefilter("ignore", UserWarning)
            solver = _SundaeSolver(rhsfn, **self._options(problem, request))
        printed = io.StringIO()  # CVODE's error messages (scikit-sundae prints them)
        drive = _Drive(solver, problem, request)
        try:
            with contextlib.redirect_stdout(printed):
                drive.run()
        except Exception as exc:  # noqa: BLE001 - reported with the solution
            drive.error = exc
        if drive.error is None and drive.flag < 0 and last[1].size and not np.isfinite(last[1]).all():
            drive.error = NonFiniteSlope(f"the right-hand side is not finite at t={last[0]:.6g}")
        return drive.solution(printed.getvalue().strip())


class _Drive:
    """One solve: ``run`` drives CVODE (one normal-mode call without ``t_eval`` and events, else step by step),
    ``solution`` reports it."""

    def __init__(self, solver, problem: Problem, request: Request):
        self.solver, self.problem, self.request = solver, problem, request
        self.t, self.y = problem.t0, np.array(problem.y0)
        self.flag, self.message, self.nsteps = 0, "", None
        self.nfev = self.njev = None
        self.error: BaseException | None = None
        self.t_eval = None if request.t_eval is None else np.asarray(request.t_eval, dtype=float)
        self.y_eval = None if self.t_eval is None else np.full((self.t_eval.size, problem.n), np.nan)
        self.roots: list[tuple[float, int, np.ndarray]] = []

    def _record(self, result) -> None:
        self.flag, self.message = int(result.status), str(result.message)
        self.nfev, self.njev = int(result.nfev), int(result.njev)

    def _interpolate(self, t: float) -> np.ndarray:
        return np.array(self.solver.step(float(t), "normal", None).y, dtype=float)

    def run(self) -> None:
        p, t_end = self.problem, self.problem.t_end
        self.solver.init_step(p.t0, np.array(p.y0))
        if self.t_eval is None and not self.request.events:
            result = self.solver.step(t_end, "normal", t_end)
            self._record(result)
            self.t, self.y = float(result.t), np.array(result.y, dtype=float)
            return
        tracker = RootTracker(self.request.events, p.t0, self.y) if self.request.events else None
        filled = 0
        if self.t_eval is not None:
            while filled < self.t_eval.size and self.t_eval[filled] <= p.t0:
                self.y_eval[filled], filled = self.y, filled + 1
        self.nsteps = 0
        while True:
            result = self.solver.step(t_end, "onestep", t_end)
            self._record(result)
            if self.flag < 0:
                return
            t_new, y_new = float(result.t), np.array(result.y, dtype=float)
            if t_new == self.t:  # tn again: CVODE hands back the step an interpolation was asked inside of
                continue
            self.nsteps += 1
            if self.nsteps > self.request.max_steps:
                self.flag, self.message = -1, f"more than max_steps={self.request.max_steps} steps"
                return
            stop = None
            if tracker is not None:
                for t_root, index in tracker.advance(self.t, t_new, y_new, self._interpolate):
                    y_root = y_new if t_root == t_new else self._interpolate(t_root)
                    self.roots.append((t_root, index, y_root))
                    if self.request.events[index].terminal:
                        stop = (t_root, y_root)
            last = t_new if stop is None else stop[0]
            if self.t_eval is not None:
                while filled < self.t_eval.size and self.t_eval[filled] <= last:
                    tk = self.t_eval[filled]
                    self.y_eval[filled] = y_new if tk == t_new else self._interpolate(tk)
                    filled += 1
            self.t, self.y = (t_new, y_new) if stop is None else stop
            if stop is not None or self.flag == TSTOP_RETURN or t_new >= t_end:
                return

    def solution(self, printed: str) -> Solution:
        events = self.request.events
        t_events = tuple(np.array([t for t, i, _ in self.roots if i == k]) for k in range(len(events)))
        y_events = tuple(np.array([y for _, i, y in self.roots if i == k]).reshape(-1, self.problem.n)
                         for k in range(len(events)))
        counters = Counters(nfev_backend=self.nfev, njev=self.njev, nsteps=self.nsteps)
        status, message = Status.OK, ""
        if self.error is not None:
            status = Status.DIVERGED if isinstance(self.error, NonFiniteSlope) else Status.FAILED
            message = f"{type(self.error).__name__}: {self.error}"
        elif self.flag < 0:
            status = Status.FAILED
            message = f"CVODE flag {self.flag}: {self.message}" + (f" ({printed})" if printed else "")
        elif not np.all(np.isfinite(self.y)):
            status, message = Status.DIVERGED, "non-finite state at t_final"
        return Solution(status=status, message=message, t_final=float(self.t), y_final=np.array(self.y),
                        y_eval=self.y_eval, t_events=t_events, y_events=y_events, counters=counters)


# Not terminal_events (so no `+restart` form) for BDF yet: on y' = -sign(y) its steps come to y = 0 without
# crossing it, and the root tracker, which looks for sign changes from step to step, never stops there, where
# CVODE's own root finder (cvode-bdf) does (tests/test_switching.py's chattering case); Adams crosses and stops.
_BDF = Capabilities(adaptive=True, max_order=5, implicit=True, uses_jacobian=True, events=True, terminal_events=False)
_BDF_SPARSE = Capabilities(adaptive=True, max_order=5, implicit=True, uses_jacobian=True, sparse_jacobian=True,
                           events=True, terminal_events=False)
_ADAMS = Capabilities(adaptive=True, max_order=12, implicit=True, uses_jacobian=True, events=True,
                      terminal_events=True)

sundae_cvode_bdf = SundaeCVODE("sundae-cvode-bdf", "BDF", "dense", _BDF,
                               "SUNDIALS 7 CVODE BDF (orders 1-5), Newton iteration, dense LU, via scikit-sundae (C)")
sundae_cvode_bdf_band = SundaeCVODE(
    "sundae-cvode-bdf-band", "BDF", "band", _BDF,
    "SUNDIALS 7 CVODE BDF (orders 1-5), Newton iteration, band LU on the declared pattern's bandwidths, via "
    "scikit-sundae (C)")
sundae_cvode_bdf_sparse = SundaeCVODE(
    "sundae-cvode-bdf-sparse", "BDF", "sparse", _BDF_SPARSE,
    "SUNDIALS 7 CVODE BDF (orders 1-5), Newton iteration, sparse direct LU (SuperLU_MT, 1 thread) on the declared "
    "pattern, via scikit-sundae (C)")
sundae_cvode_adams = SundaeCVODE(
    "sundae-cvode-adams", "Adams", "dense", _ADAMS,
    "SUNDIALS 7 CVODE Adams-Moulton (orders 1-12), Newton iteration with dense LU (scikit-sundae has no "
    "fixed point), via scikit-sundae (C)")

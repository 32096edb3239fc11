"""SUNDIALS CVODE, BDF and Adams, through scikits.odes 2.7 (``scikits.odes.ode('cvode', …)``).

``cvode-bdf``: variable-order (1–5) BDF with a modified Newton iteration and CVODE's dense direct linear
solver; the problem's analytic Jacobian is passed on when it has one (a sparse one is densified),
otherwise CVODE forms difference quotients. It refuses problems whose dense n × n matrices would not be
affordable (:data:`DENSE_MATRIX_LIMIT`). ``cvode-bdf-spgmr``: the same BDF with a Newton–Krylov
iteration, CVODE's SPGMR (GMRES) with difference-quotient Jacobian-vector products and no preconditioner:
matrix-free, no Jacobian is ever formed. ``cvode-bdf-spgmr-lu``: SPGMR preconditioned on the left by
P = I − γJ, J the problem's analytic Jacobian (sparse or dense), factored by SuperLU
(``scipy.sparse.linalg.splu``) at each of CVODE's preconditioner setups; J itself is evaluated only when
CVODE asks for a fresh one (``jok`` false), otherwise the last J is refactored with the new γ. With P
that close to the Newton matrix GMRES needs about one iteration per Newton iteration, mending the change
of γ since the last setup: in effect CVODE with a sparse direct solver, which scikits.odes 2.7 does not
expose (its linear solvers are dense, band, diag and the three Krylov ones; no KLU). On a problem without
an analytic Jacobian it runs unpreconditioned, as ``cvode-bdf-spgmr``. ``cvode-adams``:
Adams–Moulton orders 1–12 with fixed-point iteration, CVODE's nonstiff mode.

The binding's self-check. scikits.odes 2.7.0 as published declares ``ctypedef float sunrealtype`` while
SUNDIALS is built in double, so Cython rounds to float32 each Jacobian entry, scalar rtol/atol and more on
the way to CVODE (issue 7). Before any CVODE method is used, :func:`binding_check` (once per process)
solves a stiff 2 × 2 linear system, once as given and once each with the analytic Jacobian, the scalar
rtol and the scalar atol multiplied by 1 + 2⁻³⁰. All of them are exact in float32, and the change is
below float32's resolution: in double precision each changes CVODE's answer (in its 9th to 11th digit),
through a rounding binding none does. Whatever reached CVODE rounded makes every CVODE method
unavailable, with a message naming it and the fix.

How CVODE's counters map to ours. scikits.odes' ``get_info()`` reads ``CVodeGetIntegratorStats`` and,
for the Krylov solvers, ``CVodeGetNumPrecEvals``, ``…NumPrecSolves``, ``…NumJtimesEvals`` and
``…NumLinIters``. Its key ``CurrentStep`` is filled twice and ends up holding the current *time*, and its
``NumRhsEvalsJtimesFD`` is ``CVodeGetNumRhsEvals`` again (nfe, not nfeLS); neither is used. The Jacobian
count (``CVodeGetNumJacEvals``), convergence failures and linear convergence failures are not exposed.
The Krylov counters that have no name of ours are returned by :meth:`CVODE.solve_with_info`.

=============  ===================================================  =========================================
ours           ``cvode-bdf``, ``cvode-adams``                       ``cvode-bdf-spgmr``, ``cvode-bdf-spgmr-lu``
=============  ===================================================  =========================================
nfev_backend   ``NumRhsEvals`` (nfe: difference-quotient Jacobian   ``NumRhsEvals`` (nfe: the difference-
               calls are not in it; the harness's ``nfev`` also     quotient Jv products, one rhs call each,
               counts one check call scikits.odes makes before      are not in it: the harness's ``nfev`` is
               solving)                                             nfe + ``NumJtimesEvals`` + the check call)
njev           analytic Jacobian: the harness's count (scikits.     spgmr: 0 (no Jacobian is formed);
               odes makes one check call); with difference          spgmr-lu: ``NumPrecEvals`` (setups that
               quotients: ``None`` (not exposed); Adams: 0          evaluate J; the harness counts the same;
                                                                    0 without an analytic Jacobian)
nlu            ``NumLinSolvSetups`` (each setup factors I − γJ;     spgmr: 0; spgmr-lu: ``NumLinSolvSetups``
               Adams/fixed point: 0)                                (each setup factors I − γJ by SuperLU;
                                                                    0 without an analytic Jacobian)
nsteps         ``NumSteps`` (CVODE's ``max_steps`` counts per       ``NumSteps``
               output time; the wrapper also fails a run whose
               total exceeds ``Request.max_steps``)
nreject        ``NumErrTestFails`` (error-test failures only;       ``NumErrTestFails``
               convergence failures not exposed)
–              –                                                    ``NumLinIters`` (GMRES iterations),
                                                                    ``NumJtimesEvals``, ``NumPrecSolves``:
                                                                    in ``solve_with_info``'s info only
=============  ===================================================  =========================================

Events: CVODE's root finding (``rootfn``) on its own interpolant. scikits.odes cannot set the root
direction, so the direction of each root is read from the sign of ∇g·f there, by a central difference
along f (one extra ``rhs`` call per root found). Terminal events (the ``terminal_events`` trait): at each
root ``solve`` returns to its ``onroot`` callback, which reads the owner and direction of the root at once
and returns 1 (stop: ``solve`` returns with flag ``ROOT_RETURN``, the root last in ``out.roots``) when a
terminal event keeps it, 0 (go on) otherwise; scikits.odes exposes no ``CVodeGetRootInfo``, so which
function has the root is judged from |g| as for the other events.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse
from scipy.sparse.linalg import splu

from gear_harness.core import Capabilities, Counters, Method, Problem, Request, Solution, Status
from gear_harness.provenance import scikits_odes_build, scikits_odes_realtype, sundials_version

FIX_HINT = (
    "`make install-cvode` (scripts/bootstrap.sh) builds scikits.odes 2.7.0 from its sdist with "
    "`ctypedef double sunrealtype`"
)
INSTALL_HINT = (
    "install SUNDIALS and the CVODE binding: `sudo apt-get install libsundials-dev`, then " + FIX_HINT
    + " (a plain `pip install 'scikits.odes>=2.7,<2.8'` gives PyPI's float32 build, which the self-check refuses)"
)
CITATION = (
    "Hindmarsh et al., SUNDIALS, ACM TOMS 31 (2005); Cohen & Hindmarsh, CVODE, Computers in Physics 10 "
    "(1996); via scikits.odes (Malengier et al., JOSS 2018)"
)

try:
    from scikits.odes import ode as _ode

    _IMPORT_ERROR: Exception | None = None
except Exception as exc:  # noqa: BLE001 - any import failure means "unavailable", with the hint
    _ode = None
    _IMPORT_ERROR = exc


#: a root belongs to every event function within this factor of the smallest |g| there
ROOT_OWNER_FACTOR = 10.0
#: the dense solver refuses a problem whose n × n matrix of doubles is larger than this: CVODE keeps it and
#: a saved Jacobian, the binding one more copy, a densified sparse Jacobian one more, and each setup is a
#: dense LU of n³/3 multiply-adds (at n = 8192: 512 MB a copy, minutes a factorization)
DENSE_MATRIX_LIMIT = 2**28
#: SPGMR's largest Krylov subspace (SUNDIALS' default is 5). Without a preconditioner 5 is too few on
#: stiff diffusion: on brusselator-2d N = 64 at rtol 1e-6 the linear solves then fail to converge so
#: often that CVODE takes 1023 steps instead of 548 (20 vectors of n doubles are cheap)
KRYLOV_MAXL = 20
#: SuperLU's column ordering for I − γJ: its minimum degree on the pattern of A + Aᵀ suits the structurally
#: symmetric Jacobians of diffusion problems (on brusselator-2d N = 64 its factors are half COLAMD's)
SPARSE_ORDERING = "MMD_AT_PLUS_A"
#: the right-hand side callback tests the last slope for NaN and Inf at every this many calls (and after CVODE
#: failed: see :func:`slope_callback`), not at every call
FINITE_CHECK_EVERY = 64

# The self-check (see the module docstring): y' = A y on [0, 1] with A and the tolerances exact in float32,
# each perturbed by a relative 2^-30, below float32's resolution (2^-24) and far above double's (2^-53).
PROBE_MATRIX = np.array([[-1000.0, 1.0], [0.0, -1.0]])
PROBE_Y0 = (1.0, 1.0)
PROBE_TIMES = (0.0, 1.0)
PROBE_RTOL = 2.0**-14
PROBE_ATOL = 2.0**-20
PROBE_PERTURBATION = 2.0**-30


class NonFiniteSlope(FloatingPointError):
    """The right-hand side returned NaN or Inf; the run stops as diverged."""


# ---------------------------------------------------------------------------------------------
# The binding's self-check
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BindingCheck:
    """What the self-check found: the values that reach CVODE rounded to single precision (``rounded``), or
    why the check could not run (``error``). ``declared`` is the ``sunrealtype`` that the installed
    scikits.odes declares in its ``c_sundials.pxd`` (supporting evidence only: the probe decides)."""

    rounded: tuple[str, ...] = ()
    error: str | None = None
    declared: str | None = None

    def refusal(self) -> str | None:
        """``None`` when the binding hands CVODE double precision, else why the CVODE methods are unavailable."""
        if self.error is not None:
            return f"the self-check of the CVODE binding could not run ({self.error}); {INSTALL_HINT}"
        if not self.rounded:
            return None
        declared = (f"; the installed c_sundials.pxd declares `ctypedef {self.declared} sunrealtype`"
                    if self.declared not in (None, "double") else "")
        return (
            f"scikits.odes rounds to single precision (float32) what it hands CVODE: {', '.join(self.rounded)} "
            f"(load-time self-check: changing them by a factor 1 + 2^{np.log2(PROBE_PERTURBATION):.0f} leaves "
            f"CVODE's answer bit for bit the same){declared}; not used, its results would not be double-precision "
            f"CVODE's. Fix: {FIX_HINT}"
        )


def check_binding(ode) -> BindingCheck:
    """The self-check of ``ode`` (scikits.odes' ``ode``, or a stand-in with its call signature): solve the
    probe system as given and with each probed value perturbed; a value whose perturbation leaves the
    answer bit for bit the same reached CVODE rounded."""
    perturbed = 1.0 + PROBE_PERTURBATION
    probes = {
        "the analytic Jacobian's entries": {"jac_scale": perturbed},
        "scalar rtol": {"rtol": PROBE_RTOL * perturbed},
        "scalar atol": {"atol": PROBE_ATOL * perturbed},
    }
    try:
        base = _probe_solve(ode)
        rounded = tuple(what for what, change in probes.items() if np.array_equal(_probe_solve(ode, **change), base))
    except Exception as exc:  # noqa: BLE001 - a binding that cannot solve the probe is not usable either
        return BindingCheck(error=f"{type(exc).__name__}: {exc}", declared=scikits_odes_realtype())
    return BindingCheck(rounded=rounded, declared=scikits_odes_realtype())


def _probe_solve(ode, jac_scale: float = 1.0, rtol: float = PROBE_RTOL, atol: float = PROBE_ATOL) -> np.ndarray:
    def rhs(t, y, ydot):
        ydot[:] = PROBE_MATRIX @ y
        return 0

    def jacfn(t, y, fy, J):
        J[:, :] = PROBE_MATRIX * jac_scale
        return 0

    solver = ode("cvode", rhs, jacfn=jacfn, lmm_type="BDF", rtol=rtol, atol=atol, old_api=False,
                 err_handler=lambda *args: None)
    out = solver.solve(np.array(PROBE_TIMES), np.array(PROBE_Y0))
    if out.flag < 0:
        raise RuntimeError(f"CVODE flag {out.flag} on the probe system: {out.message}")
    return np.array(out.values.y[-1], dtype=float)


@functools.cache
def binding_check(ode) -> BindingCheck:
    """:func:`check_binding` of ``ode``, run once per process (and per binding)."""
    return check_binding(ode)


# ---------------------------------------------------------------------------------------------
# The right-hand side callback
# ---------------------------------------------------------------------------------------------


def slope_callback(rhs, raised: list[BaseException]) -> tuple[Callable[[float, np.ndarray, np.ndarray], int],
                                                               Callable[[], bool]]:
    """scikits.odes' right-hand side callback for ``rhs`` (``rhs_inplace(t, y, ydot)``, returning 0 when it
    succeeded, -1 to stop CVODE), and ``check_last_slope()``, to call once when CVODE has failed.

    Per call the callback only writes ``rhs(t, y)`` into ``ydot``; an exception of ``rhs`` is kept in
    ``raised`` and stops the solve. A non-finite slope stops it too, as a :class:`NonFiniteSlope` in
    ``raised`` (the run is *diverged*): CVODE copes with NaN and Inf only by failing the step (they fail its
    convergence and error tests), so it shrinks the step to creep along the edge of where the slope is finite,
    up to its step limit (y' = NaN for t > 0.5: all of max_steps = 500 steps, 3559 calls, "too much work").
    The slopes are not all tested: a NumPy test costs about what a small problem's right-hand side does
    (vdpolm: testing every slope made CVODE 2.4 times slower, testing at each retried step as well 1.27 times).
    The slope of the previous call is tested at every :data:`FINITE_CHECK_EVERY`-th call, which stops a run
    creeping along such an edge within some hundred calls, and, by ``check_last_slope``, after CVODE failed.
    A non-finite slope that CVODE recovers from between two tests (it retried the step with a smaller h, or
    with a fresh Jacobian, and the step passed) is let be: the step CVODE accepts is finite.
    """
    last_t, last_f, calls = -math.inf, None, 0

    def check_last_slope() -> bool:
        """``False`` (and a :class:`NonFiniteSlope` in ``raised``) when the last slope is not finite."""
        if last_f is None or np.isfinite(last_f).all():
            return True
        raised.append(NonFiniteSlope(f"the right-hand side is not finite at t={last_t:.6g}"))
        return False

    def rhs_inplace(t, y, ydot):
        nonlocal last_t, last_f, calls
        if raised:
            return -1  # CVODE may call again after a fatal error; do no more work
        calls += 1
        if calls % FINITE_CHECK_EVERY == 0 and not check_last_slope():
            return -1
        try:
            last_f = rhs(t, y)
            ydot[:] = last_f
        except Exception as exc:  # noqa: BLE001 - reported with the solution
            raised.append(exc)
            return -1
        last_t = t
        return 0

    return rhs_inplace, check_last_slope


def _check_jacobian_shape(shape: tuple, n: int) -> None:
    """Raise ``ValueError`` naming ``shape`` unless it is ``(n, n)``, the shape of df/dy."""
    if tuple(shape) != (n, n):
        raise ValueError(f"the Jacobian has shape {tuple(shape)}, expected {(n, n)}")


# ---------------------------------------------------------------------------------------------
# The linear solvers of the Newton iteration
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinearSolver:
    """How CVODE solves the linear systems (I − γJ) x = r of its Newton iteration.

    ``kind``: scikits.odes' ``linsolver``, ``"dense"`` or ``"spgmr"``; ``preconditioner``: (spgmr only)
    precondition on the left with the SuperLU factors of I − γJ; ``maxl``: (spgmr only) the largest
    Krylov subspace.
    """

    kind: str
    preconditioner: bool = False
    maxl: int = 0

    @property
    def krylov(self) -> bool:
        return self.kind == "spgmr"


DENSE = LinearSolver("dense")
SPGMR = LinearSolver("spgmr", maxl=KRYLOV_MAXL)
SPGMR_LU = LinearSolver("spgmr", preconditioner=True, maxl=KRYLOV_MAXL)


@dataclass
class SparseLUPreconditioner:
    """CVODE's preconditioner callbacks for P = I − γJ (``prec_setupfn``/``prec_solvefn`` of scikits.odes).

    ``setup`` evaluates J = ``jac(t, y)`` when CVODE says the last one will not do (``jok`` false) and
    tells it so through ``jcur``; in every setup it factors I − γJ by SuperLU. ``solve`` applies P⁻¹.
    An exception is kept in ``raised`` (shared with the right-hand side) and stops the solve.
    """

    jac: Any
    n: int
    raised: list[BaseException]
    J: scipy.sparse.csc_matrix | None = None
    lu: Any = None
    identity: scipy.sparse.csc_matrix = field(init=False)

    def __post_init__(self) -> None:
        self.identity = scipy.sparse.identity(self.n, format="csc")

    def setup(self, t, y, jok, jcur, gamma):
        if self.raised:
            return -1
        try:
            if not jok or self.J is None:
                matrix = self.jac(t, y)
                _check_jacobian_shape(np.shape(matrix), self.n)  # before csc_matrix makes (n,) a (1, n)
                self.J = scipy.sparse.csc_matrix(matrix)
                jcur.value = True
            else:
                jcur.value = False
            self.lu = splu((self.identity - gamma * self.J).tocsc(), permc_spec=SPARSE_ORDERING)
        except RuntimeError as exc:
            if "singular" in str(exc):
                return 1  # recoverable: CVODE retries with a smaller step
            self.raised.append(exc)
            return -1
        except Exception as exc:  # noqa: BLE001 - reported with the solution
            self.raised.append(exc)
            return -1
        return 0

    def solve(self, t, y, r, z, gamma, delta, lr):
        z[:] = self.lu.solve(r)
        return 0


# ---------------------------------------------------------------------------------------------
# The methods
# ---------------------------------------------------------------------------------------------


class CVODE(Method):
    """CVODE with linear multistep family ``lmm`` ("BDF" or "ADAMS") and, for BDF, ``linear_solver``."""

    def __init__(self, name: str, lmm: str, capabilities: Capabilities, description: str,
                 linear_solver: LinearSolver | None = None):
        self.name = name
        self.lmm = lmm
        self.linear_solver = linear_solver
        self.capabilities = capabilities
        self.description = description
        self.citation = CITATION
        # the binding's build is part of the version: rows computed through PyPI's float32 build are stale
        self.version = f"sundials-{sundials_version()}/scikits.odes-{scikits_odes_build()}"

    def availability(self) -> str | None:
        if _IMPORT_ERROR is not None:
            return f"scikits.odes is not importable ({type(_IMPORT_ERROR).__name__}: {_IMPORT_ERROR}); {INSTALL_HINT}"
        return binding_check(_ode).refusal()

    def unsupported_reason(self, problem: Problem) -> str | None:
        reason = super().unsupported_reason(problem)
        dense = self.linear_solver is not None and self.linear_solver.kind == "dense"
        if reason is None and dense and 8 * problem.n**2 > DENSE_MATRIX_LIMIT:
            reason = (
                f"{self.name} would hold dense {problem.n} x {problem.n} matrices ({8 * problem.n**2 / 2**20:.0f} MB "
                f"each, several copies) and factor one densely at every setup; for large sparse problems use "
                f"{cvode_bdf_spgmr.name} or {cvode_bdf_spgmr_lu.name}"
            )
        return reason

    def _preconditioned(self, problem: Problem) -> bool:
        return self.linear_solver is not None and self.linear_solver.preconditioner and problem.jac is not None

    def _options(self, problem: Problem, request: Request, raised: list[BaseException]) -> dict:
        atol = request.atol
        options = dict(
            lmm_type=self.lmm,
            rtol=request.rtol,
            atol=np.array(atol, dtype=float) if np.ndim(atol) else float(atol),
            max_steps=int(request.max_steps),
            old_api=False,
            err_handler=lambda *args: None,  # messages come back in the solution; keep stderr quiet
        )
        solver = self.linear_solver
        if self.lmm == "ADAMS":
            options["nonlinsolver"] = "fixedpoint"
        elif solver.krylov:
            options.update(linsolver=solver.kind, maxl=solver.maxl)
            if self._preconditioned(problem):
                preconditioner = SparseLUPreconditioner(problem.jac, problem.n, raised)
                options.update(precond_type="left", prec_setupfn=preconditioner.setup,
                               prec_solvefn=preconditioner.solve)
        elif problem.jac is not None:
            jac, n = problem.jac, problem.n

            def jacfn(t, y, fy, J):
                if raised:
                    return -1  # CVODE may call again after a fatal error; do no more work
                try:
                    matrix = jac(t, y)
                    dense = matrix.toarray() if scipy.sparse.issparse(matrix) else np.asarray(matrix)
                    _check_jacobian_shape(np.shape(dense), n)  # J[:, :] = … would broadcast a row over J
                    J[:, :] = dense
                except Exception as exc:  # noqa: BLE001 - reported with the solution (-1: CVODE stops)
                    raised.append(exc)
                    return -1
                return 0

            options["jacfn"] = jacfn
        if request.events:
            funs = [e.fun for e in request.events]

            def rootfn(t, y, g):
                for i, fun in enumerate(funs):
                    g[i] = fun(t, y)
                return 0

            options.update(rootfn=rootfn, nr_rootfns=len(funs), onroot=lambda t, y, solver: 0)
            if any(e.terminal for e in request.events):
                options["onroot"] = _TerminalRoots(problem, request.events, raised)
        return options

    def solve(self, problem: Problem, request: Request) -> Solution:
        return self.solve_with_info(problem, request)[0]

    def solve_with_info(self, problem: Problem, request: Request) -> tuple[Solution, dict[str, Any]]:
        """:meth:`solve`, and scikits.odes' ``get_info()`` of the run (with the Krylov solvers' counters that
        have no name of ours: ``NumLinIters``, ``NumJtimesEvals``, ``NumPrecSolves``); ``{}`` when unavailable."""
        refusal = self.availability()  # cached: a binding that rounds to float32 is never used, even directly
        if refusal is not None:
            return Solution.failure(Status.UNAVAILABLE, refusal), {}
        raised: list[BaseException] = []
        rhs_inplace, check_last_slope = slope_callback(problem.rhs, raised)
        t_eval = None if request.t_eval is None else np.asarray(request.t_eval, dtype=float)
        tspan = np.array([problem.t0, problem.t_end]) if t_eval is None else _with_start(t_eval, problem.t0)
        options = self._options(problem, request, raised)
        roots = options.get("onroot") if isinstance(options.get("onroot"), _TerminalRoots) else None
        solver = _ode("cvode", rhs_inplace, **options)
        out = solver.solve(tspan, np.array(problem.y0))
        info = dict(solver.get_info())
        counters = self._counters(info, self._preconditioned(problem))
        ts, ys = np.asarray(out.values.t, dtype=float), np.asarray(out.values.y, dtype=float)
        failed = out.flag < 0
        if failed and not raised:
            check_last_slope()  # did a non-finite slope make CVODE fail? (see slope_callback)
        t_final = float(out.errors.t) if failed and out.errors.t is not None else float(ts[-1])
        y_final = np.asarray(out.errors.y, dtype=float) if failed and out.errors.y is not None else ys[-1]
        if roots is not None and roots.stopped and not failed:  # returned at the root onroot stopped it at
            t_final, y_final = float(out.roots.t[-1]), np.asarray(out.roots.y[-1], dtype=float)
        y_eval = None
        if t_eval is not None:
            y_eval = np.full((t_eval.size, problem.n), np.nan)
            offset = tspan.size - t_eval.size  # 1 when t0 was put in front of the grid
            reached = ys[offset:]
            y_eval[: len(reached)] = reached
        t_events, y_events = self._events(problem, request, out, roots.verdicts if roots is not None else None)
        status, message = Status.OK, ""
        if counters.nsteps > request.max_steps:  # CVODE's own limit counts per output interval
            status, message = Status.FAILED, f"more than max_steps={request.max_steps} steps ({counters.nsteps})"
        elif raised:
            status = Status.DIVERGED if isinstance(raised[0], NonFiniteSlope) else Status.FAILED
            message = f"{type(raised[0]).__name__}: {raised[0]}"
        elif failed:
            status, message = Status.FAILED, f"CVODE flag {out.flag}: {out.message}"
        elif not np.all(np.isfinite(y_final)):
            status, message = Status.DIVERGED, "non-finite state at t_end"
        solution = Solution(
            status=status,
            message=message,
            t_final=t_final,
            y_final=np.array(y_final),
            y_eval=y_eval,
            t_events=t_events,
            y_events=y_events,
            counters=counters,
        )
        return solution, info

    def _counters(self, info: dict[str, Any], preconditioned: bool) -> Counters:
        """Our counters from ``get_info()``, as the table in the module docstring says."""
        if self.lmm == "ADAMS":
            njev, nlu = 0, int(info["NumLinSolvSetups"])
        elif not self.linear_solver.krylov:
            njev, nlu = None, int(info["NumLinSolvSetups"])
        elif preconditioned:
            njev, nlu = int(info["NumPrecEvals"]), int(info["NumLinSolvSetups"])
        else:
            njev, nlu = 0, 0
        return Counters(
            nfev_backend=int(info["NumRhsEvals"]),
            njev=njev,
            nlu=nlu,
            nsteps=int(info["NumSteps"]),
            nreject=int(info["NumErrTestFails"]),
        )

    @staticmethod
    def _events(problem: Problem, request: Request, out,
                verdicts: list[np.ndarray] | None = None) -> tuple[tuple, tuple]:
        """The roots CVODE reported, given to the events that own them (:func:`root_verdict`); ``verdicts``:
        the verdicts already reached on them during the solve (by :class:`_TerminalRoots`), in order."""
        if not request.events:
            return (), ()
        roots_t = np.atleast_1d(np.asarray(out.roots.t if out.roots.t is not None else [], dtype=float))
        roots_y = np.asarray(out.roots.y if out.roots.y is not None else [], dtype=float).reshape(-1, problem.n)
        if verdicts is None or len(verdicts) != len(roots_t):
            verdicts = [root_verdict(problem, request.events, t, y) for t, y in zip(roots_t, roots_y)]
        t_events, y_events = [], []
        for index in range(len(request.events)):
            keep = [(t, y) for t, y, verdict in zip(roots_t, roots_y, verdicts) if verdict[index]]
            t_events.append(np.array([t for t, _ in keep]))
            y_events.append(np.array([y for _, y in keep]).reshape(-1, problem.n))
        return tuple(t_events), tuple(y_events)


def root_verdict(problem: Problem, events, t: float, y: np.ndarray) -> np.ndarray:
    """Which of ``events`` a root CVODE found at (t, y) is a zero of: CVODE reports a root once for all its
    functions, so it belongs to those closest to zero there (within :data:`ROOT_OWNER_FACTOR` of the
    smallest |g|); of those, an event with a ``direction`` keeps it only when g moves that way, by the sign
    of dg/dt = ∂g/∂t + ∇g·f from a central difference along f (one ``rhs`` call per such event)."""
    g_abs = np.array([abs(e.fun(t, y)) for e in events], dtype=float)
    owned = g_abs <= ROOT_OWNER_FACTOR * g_abs.min(initial=np.inf) + 1e-300
    for index, event in enumerate(events):
        if owned[index] and event.direction:
            f = problem.rhs(t, y)
            eps = 1e-7 * (1.0 + abs(t) + np.linalg.norm(y)) / (1.0 + np.linalg.norm(f))
            slope = event.fun(t + eps, y + eps * f) - event.fun(t - eps, y - eps * f)
            owned[index] = slope * event.direction > 0
    return owned


class _TerminalRoots:
    """scikits.odes' ``onroot`` callback when some events are terminal: at each root CVODE returns with, the
    verdict of :func:`root_verdict` (kept in ``verdicts``, one per root, for :meth:`CVODE._events`); it
    stops the solve (returns 1, ``stopped`` set) when a terminal event keeps the root, else lets it go on
    (0). An exception is kept in ``raised`` (shared with the right-hand side) and stops the solve: the
    binding's callback cannot raise through CVODE."""

    def __init__(self, problem: Problem, events, raised: list[BaseException]):
        self.problem, self.events, self.raised = problem, tuple(events), raised
        self.terminal = np.array([e.terminal for e in self.events])
        self.verdicts: list[np.ndarray] = []
        self.stopped = False

    def __call__(self, t, y, solver) -> int:
        try:
            verdict = root_verdict(self.problem, self.events, float(t), np.array(y, dtype=float))
        except Exception as exc:  # noqa: BLE001 - reported with the solution
            self.raised.append(exc)
            return 1
        self.verdicts.append(verdict)
        self.stopped = bool(np.any(verdict & self.terminal))
        return 1 if self.stopped else 0


def _with_start(t_eval: np.ndarray, t0: float) -> np.ndarray:
    """CVODE's output times begin with the initial time; put t0 in front unless the grid starts there."""
    return t_eval if t_eval.size and t_eval[0] == t0 else np.concatenate([[t0], t_eval])


_BDF = Capabilities(adaptive=True, max_order=5, implicit=True, uses_jacobian=True, events=True, terminal_events=True)
_BDF_MATRIX_FREE = Capabilities(adaptive=True, max_order=5, implicit=True, events=True, terminal_events=True)
_BDF_SPARSE = Capabilities(adaptive=True, max_order=5, implicit=True, uses_jacobian=True, sparse_jacobian=True,
                           events=True, terminal_events=True)
_ADAMS = Capabilities(adaptive=True, max_order=12, events=True, terminal_events=True)

cvode_bdf = CVODE("cvode-bdf", "BDF", _BDF, "SUNDIALS CVODE BDF (orders 1-5), Newton iteration, dense LU (C)", DENSE)
cvode_bdf_spgmr = CVODE(
    "cvode-bdf-spgmr", "BDF", _BDF_MATRIX_FREE,
    f"SUNDIALS CVODE BDF (orders 1-5), Newton-Krylov: SPGMR (maxl {KRYLOV_MAXL}) with difference-quotient "
    "Jacobian-vector products, no preconditioner, matrix-free (C)",
    SPGMR,
)
cvode_bdf_spgmr_lu = CVODE(
    "cvode-bdf-spgmr-lu", "BDF", _BDF_SPARSE,
    f"SUNDIALS CVODE BDF (orders 1-5), Newton-Krylov: SPGMR (maxl {KRYLOV_MAXL}) with difference-quotient "
    "Jacobian-vector products, left preconditioner I - gamma J factored by SuperLU from the analytic Jacobian (C)",
    SPGMR_LU,
)
cvode_adams = CVODE("cvode-adams", "ADAMS", _ADAMS, "SUNDIALS CVODE Adams-Moulton (orders 1-12), fixed-point (C)")

"""The handwritten Gear method: variable-step, variable-order BDF (orders 1–5) and Adams–Moulton
(orders 1–12) in Nordsieck form, in the line of Gear's DIFSUB, LSODE and CVODE.

:class:`GearBDF` is a :class:`scipy.integrate.OdeSolver`, so ``solve_ivp(fun, t_span, y0,
method=GearBDF, t_eval=…, dense_output=True, events=…)`` works; :class:`GearAdams` is the same
machinery with Adams–Moulton coefficients and fixed-point iteration, for nonstiff problems. The
registry's ``gear`` and ``gear-adams`` (:class:`GearMethod`) drive them for the harness.

One step, :meth:`GearBDF._step_impl`, reads like CVODE's ``cvStep``::

    adjust      apply the step ratio eta and the order chosen at the end of the last step
    repeat
      predict   zn(0) = P zn (the Pascal triangle)                       nordsieck.predict
      set       gamma = h / l[1], the test quantities tq                 nordsieck.coefficients
      solve     modified Newton on (I − gamma J) (BDF), or fixed point   newton_iteration / fixed_point_iteration
                (Newton: retried with a fresh M, then a fresh J)          GearBDF._solve_corrector
      on a convergence failure: shrink h by ETA_CONV_FAIL, refresh J, try again
      error     dsm = tq · ‖acor‖ ≤ 1 ?
      on an error-test failure: shrink h, then (after ERR_FAILS_BEFORE_ORDER_DROP failures) drop the
                order, then restart at q = 1
    complete    zn = zn(0) + l ⊗ acor; counters; keep acor for the order q+1 estimate
    prepare     choose eta and q for the next step from the error estimates at q−1, q, q+1

Two kernels run this step: the Python one here (the reference, readable) and the same loop compiled
(:mod:`gear_harness.methods.gear_kernel`, from gear_kernel.pyx; ``kernel=`` chooses, see :class:`GearBDF`). They
take the same steps, bit for bit (tests/test_gear_kernel.py).

A rejected attempt needs no restore: the predictor writes into a second array and the accepted
history ``zn`` is untouched until the step is accepted.

The linear algebra (:mod:`gear_harness.methods.gear_linsys`) is direct: dense LU through LAPACK
(``scipy.linalg.lapack`` getrf/getrs, called without the checking wrappers since they dominate for small
systems), sparse LU through
``scipy.sparse.linalg.splu`` when the Jacobian is a sparse matrix. J and the LU factors of
``M = I − gamma J`` are reused across steps: M is factored again when gamma has moved by more than
DGMAX since its last factorization, after MSBP steps, after a failed attempt, or when the iteration
fails with it; J (evaluated at the predicted point) after MSBJ steps, after a convergence failure, or
when the iteration fails with a fresh M but an old J. With an old M the Newton update is scaled by
``2 / (1 + gamma/gamma_M)`` (CVODE's correction for a stale gamma).

Why these are tighter than CVODE's (J kept 51 steps, M 20) and why the stored convergence rate has a
floor (CRATE_FLOOR): a step whose first correction is small is accepted on the strength of a
convergence rate measured steps ago. With an aged J the true rate for the fast (stiff) components can
be several times the stored one, which may have decayed to CRDOWN² = 0.09; the iteration error left in
the fast components of y then feeds the history, and some steps later the error test fails at every h
(the estimate no longer shrinks with h). On the stiff test set, with CVODE's rules some solves (e5,
orego) ended with "the error test failed repeatedly" and with MSBJ, MSBP and the floor fewer did.

Two departures from CVODE bring the error at a given tolerance to the level of SciPy's BDF and LSODE; with
CVODE's choices GearBDF missed SciPy's own bound on its rational test problem (backwards at rtol 1e-3):
the error test counts what a step adds to the global error, not the local error of y_n alone (``tq``,
LSODE's constants, l[1] = 1 … 2.28 times CVODE's; see
:func:`gear_harness.methods.nordsieck.error_constant_exact`), and the first step aims at a hundredth of the
tolerance, not a quarter (H0_ERROR).

The measurements behind these choices (and behind ETA_MAX, H0_ERROR and SPARSE_ORDERING below) are in
``results/benchmarks/gear.md``, section "Measurements behind the choices in methods/gear.py", with the
commit that made them.

Step size and order change only every L = q+1 steps (LSODE's rule; ``qwait`` counts down), since the
fixed-coefficient form is the constant-step formula applied to an interpolated history and must not
change h at every step; failures shrink h at once.

Counters: ``nfev`` counts calls of the right-hand side made through ``self.fun`` (the solver's own
work); finite-difference Jacobians call ``self.fun_single`` and are counted in ``njev`` only, as SciPy's
solvers do. ``nsteps`` are accepted steps, ``nreject`` rejected attempts (error-test and
convergence failures), ``nlu`` factorizations of M.

Glossary: see :mod:`gear_harness.methods.nordsieck` (``q``, ``L``, ``h``, ``zn``, ``l``, ``acor``, ``gamma``, ``tq``,
``eta``, ``ewt``, ``dsm``); in addition ``qwait`` (steps left before h or q may change),
``crate`` (the estimated convergence rate of the iteration), ``gamrat`` (gamma over the gamma M was
factored with), ``ncf``/``nef`` (convergence and error-test failures of the current step), ``nsteps``
(accepted steps).

References
----------
* C. W. Gear, *Numerical Initial Value Problems in ODEs*, Prentice-Hall 1971, ch. 9–11 (DIFSUB).
* G. D. Byrne & A. C. Hindmarsh, ACM TOMS 1 (1975) 71–96.
* A. C. Hindmarsh, "ODEPACK, a systematized collection of ODE solvers", 1983 (LSODE's order change).
* A. C. Hindmarsh et al., "SUNDIALS", ACM TOMS 31 (2005) 363–396, and the CVODE user documentation,
  "Mathematical considerations" (error test, heuristics for step, order and Jacobian reuse).
* E. Hairer & G. Wanner, *Solving ODEs II*, Springer 1996, sec. III.1 and IV.8.
"""

from __future__ import annotations

import enum
import hashlib
import importlib
import math
from dataclasses import dataclass
from functools import cache, partial
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.integrate import OdeSolver
from scipy.integrate._ivp.base import DenseOutput
from scipy.integrate._ivp.common import validate_first_step, validate_max_step, validate_tol, warn_extraneous

from gear_harness.core import Capabilities
from gear_harness.hashing import definition_hash

from .adapters import OdeSolverMethod
from .gear_linsys import IterationMatrix
from .nordsieck import (
    MAX_ORDER_ADAMS,
    MAX_ORDER_BDF,
    Family,
    coefficients,
    correct,
    error_weights,
    evaluate,
    predict,
    rescale,
    step_ratio,
    wrms_norm,
)

EPS = np.finfo(float).eps

# --- nonlinear iteration (CVODE defaults) ----------------------------------------------------
#: iterations of the corrector per attempt (Newton or fixed point)
MAX_CORRECTOR_ITERS = 3
#: the iteration has converged when its error estimate is below this fraction of the local error test
CORRECTOR_COEF = 0.1
#: a floor on the convergence rate between steps: crate = max(CRDOWN · crate, ‖Δ_m‖ / ‖Δ_{m−1}‖)
CRDOWN = 0.3
#: the iteration diverges when a correction grows by more than this factor
RDIV = 2.0
#: a step whose first correction already passes is accepted on the rate measured in earlier steps;
#: that rate is taken as at least this much (CVODE lets it decay to CRDOWN² = 0.09, CRDOWN³ …, see the
#: module notes)
CRATE_FLOOR = 0.3

# --- reuse of J and of the LU factors of M = I − gamma J ------------------------------------
#: factor M again when gamma has changed by more than this fraction since the last factorization
DGMAX = 0.3
#: factor M again after this many steps (CVODE: 20)
MSBP = 10
#: evaluate J again after this many steps (CVODE: 51), and after a convergence failure
MSBJ = 20

# --- failures and recovery -------------------------------------------------------------------
#: convergence failures in one step before giving up
MAX_CONV_FAILS = 10
#: error-test failures in one step before giving up
MAX_ERR_FAILS = 7
#: error-test failures in one step after which the order is dropped (at q = 1: a restart)
ERR_FAILS_BEFORE_ORDER_DROP = 3
#: error-test failures after which the step ratio is capped by ETA_MAX_ERR_FAIL
SMALL_NEF = 2
ETA_CONV_FAIL = 0.25
ETA_MIN_ERR_FAIL = 0.1
ETA_MAX_ERR_FAIL = 0.2
#: steps at order 1 after a restart before an order change is considered
LONG_WAIT = 10

# --- step-size and order selection -----------------------------------------------------------
#: the largest step ratio of a decision, the first one included (CVODE and LSODE allow 1e4 at the first:
#: from a first step as small as H0_ERROR asks for, that raised the error on variants of SciPy's rational
#: problem backwards at rtol 1e-3; the figures are in results/benchmarks/gear.md)
ETA_MAX = 10.0
#: a step ratio below this keeps the step size (successful steps never shrink h)
ETA_KEEP_BELOW = 1.5
#: safety factors in eta = 1 / ((bias · err)^(1/order) + addon), for orders q−1, q and q+1
BIAS_DOWN = 6.0
BIAS_SAME = 6.0
BIAS_UP = 10.0
ETA_ADDON = 1.0e-6

# --- initial step (CVODE's cvHin, aimed lower) ------------------------------------------------
#: the local error the first step aims at, in tolerance units (the starting rule of Hairer, Nørsett &
#: Wanner I, II.4, and SciPy's select_initial_step; cvHin aims at 1/4, with H_BIAS = 0.5). The first L = 2
#: steps are taken at order 1 with this h, and what they commit is carried to the end: aimed at 1/4,
#: they alone made a good part of the error of SciPy's rational problem backwards at rtol 1e-3 (the figures
#: are in results/benchmarks/gear.md)
H0_ERROR = 0.01
H0_ITERS = 4
#: the trial step is cut by this when f is not finite at it
H0_RETRY = 0.2
#: the first step is at most this fraction of the span, and changes y by at most this fraction
HUB_FACTOR = 0.1
#: the first step is at least this many roundoff units of t
HLB_FACTOR = 100.0
#: a step size below this many roundoff units of t is an underflow
MIN_STEP_ULPS = 10.0


class Outcome(enum.Enum):
    """The result of one attempt of the corrector (all the runs of its iteration at one step size), with
    the message used when it ends a solve."""

    CONVERGED = "converged"
    NO_CONVERGENCE = "the corrector iteration failed to converge repeatedly"
    SINGULAR = "the iteration matrix I - gamma*J is singular"
    NONFINITE = "the right-hand side returned non-finite values"


class Previous(enum.Enum):
    """What happened to the previous attempt of this step (CVODE's nflag)."""

    FIRST_CALL = enum.auto()
    CONV_FAIL = enum.auto()
    ERR_FAIL = enum.auto()


STEP_UNDERFLOW = "step size underflow: the required step size is less than the spacing between numbers"


# ---------------------------------------------------------------------------------------------
# The two kernels: the step loop in Python (this module) and compiled (gear_kernel.pyx)
# ---------------------------------------------------------------------------------------------

#: the kernels a solver can run: ``python`` (``GearBDF._step_impl`` and the functions below: the reference,
#: readable), ``compiled`` (:mod:`gear_harness.methods.gear_kernel`, the same algorithm in C, built by setup.py),
#: ``auto`` (compiled when it is built and the state is real, else python)
KERNELS = ("auto", "compiled", "python")
#: the compiled kernel's import name; imported by name, so that the fingerprint's module closure (which reads
#: the imports of the source) holds its source file (KERNEL_SOURCE) rather than the machine's binary
KERNEL_MODULE = "gear_harness.methods.gear_kernel"
KERNEL_SOURCE = Path(__file__).with_name("gear_kernel.pyx")
#: the constants of this module the compiled kernel runs with (handed over, not repeated there)
KERNEL_CONSTANTS = (
    "MAX_CORRECTOR_ITERS", "CORRECTOR_COEF", "CRDOWN", "RDIV", "CRATE_FLOOR", "DGMAX", "MSBP", "MSBJ",
    "MAX_CONV_FAILS", "MAX_ERR_FAILS", "ERR_FAILS_BEFORE_ORDER_DROP", "SMALL_NEF", "ETA_CONV_FAIL",
    "ETA_MIN_ERR_FAIL", "ETA_MAX_ERR_FAIL", "LONG_WAIT", "ETA_MAX", "ETA_KEEP_BELOW", "BIAS_DOWN", "BIAS_SAME",
    "BIAS_UP", "ETA_ADDON", "MIN_STEP_ULPS", "STEP_UNDERFLOW",
)


@cache
def _kernel_source_sha256() -> str | None:
    try:
        return hashlib.sha256(KERNEL_SOURCE.read_bytes()).hexdigest()
    except OSError:
        return None


@cache
def _compiled_kernel():
    """The compiled kernel module and None, or None and why it cannot be used."""
    try:
        module = importlib.import_module(KERNEL_MODULE)
    except ImportError as exc:
        return None, (f"the compiled kernel is not built ({exc}); build it with `make venv` or "
                      "`pip install --no-build-isolation -e .`")
    source = _kernel_source_sha256()
    if source is not None and module.SOURCE_SHA256 != source:
        return None, (f"the compiled kernel is stale (built from gear_kernel.pyx sha256 {module.SOURCE_SHA256[:12]}, "
                      f"the source is {source[:12]}); rebuild it with `make venv`")
    return module, None


def compiled_kernel_status() -> str | None:
    """None when the compiled kernel is built from the current gear_kernel.pyx, else a sentence saying why
    ``gear`` runs the Python kernel."""
    return _compiled_kernel()[1]


def kernel_identity() -> str:
    """The kernel the registry's ``gear`` and ``gear-adams`` run, in their fingerprint and the provenance:
    ``compiled <sha256 of gear_kernel.pyx>`` or ``python``."""
    module, _ = _compiled_kernel()
    return f"compiled {module.SOURCE_SHA256}" if module is not None else "python"


def kernel_constants() -> dict:
    """What the compiled kernel is handed: this module's KERNEL_CONSTANTS, and the messages of the
    outcomes in the order of its enum (CONVERGED, NO_CONVERGENCE, SINGULAR, NONFINITE)."""
    values = {name: globals()[name] for name in KERNEL_CONSTANTS}
    values["OUTCOME_MESSAGES"] = tuple(outcome.value for outcome in Outcome)
    return values


# ---------------------------------------------------------------------------------------------
# The corrector iteration: one run with M (or no matrix) held fixed
# ---------------------------------------------------------------------------------------------


class Stop(enum.Enum):
    """Why one run of the corrector iteration ended."""

    CONVERGED = "converged"
    DIVERGING = "a correction grew by more than RDIV times the one before"
    TOO_SLOW = "not converged within MAX_CORRECTOR_ITERS iterations"
    NONFINITE_CORRECTION = "a correction was not finite"
    NONFINITE_RHS = "the last value of the right-hand side was not finite"


class Iteration(NamedTuple):
    """One run of the corrector iteration: whether it ``converged`` and why it ``stop``ped, its last iterate
    ``y = y_pred + acor`` and correction ``acor``, ``acnrm`` = ‖acor‖ (NaN unless converged), the
    ``iterations`` it took (solves of the correction equation), and the convergence rate ``crate`` after
    them, which the caller keeps for the next run."""

    converged: bool
    stop: Stop
    y: np.ndarray
    acor: np.ndarray
    acnrm: float
    iterations: int
    crate: float


#: ``_result((converged, stop, y, acor, acnrm, iterations, crate))`` is ``Iteration(…)`` without the
#: Python-level ``__new__`` of a NamedTuple: the corrector runs at every attempt of a step, and the step loop's
#: wall time notices a few hundred nanoseconds there
_result = partial(tuple.__new__, Iteration)


def newton_iteration(fun, t_new: float, y_pred: np.ndarray, f_pred: np.ndarray, psi: np.ndarray, gamma: float,
                     solve, scale: float, ewt: np.ndarray, tol: float, crate: float) -> Iteration:
    """Modified Newton on ``G(acor) = gamma f(t_new, y_pred + acor) − psi − acor = 0`` from acor = 0, with
    M = I − gamma_M J fixed: ``acor ← acor + scale · M⁻¹ G(acor)`` at most MAX_CORRECTOR_ITERS times
    (``solve(r)`` solves M x = r; ``scale = 2 / (1 + gamma/gamma_M)`` corrects for a stale gamma_M;
    ``psi = zn(0)[1] / l[1]``; ``f_pred = f(t_new, y_pred)``, already evaluated).

    Converged when ‖Δ‖ · min(1, crate) ≤ ``tol`` (CVODE's test); ``crate`` is the rate carried in, raised
    to at least CRATE_FLOOR for the first iteration and updated from ‖Δ_m‖ / ‖Δ_{m−1}‖ at the later
    ones. Diverging when a correction grows by more than RDIV. On a failure the stop is NONFINITE_RHS
    when the last f evaluated was not finite. Pure apart from the calls of ``fun`` and ``solve``."""
    acor = None
    y = y_pred
    f = f_pred
    delp = 0.0
    for m in range(MAX_CORRECTOR_ITERS):
        if m > 0:
            f = fun(t_new, y)
        r = gamma * f
        r -= psi
        if acor is not None:
            r -= acor
        delta = solve(r)
        if scale != 1.0:
            delta *= scale
        acor = delta if acor is None else acor + delta
        y = y_pred + acor
        dnorm = wrms_norm(delta, ewt)
        if not math.isfinite(dnorm):
            stop = Stop.NONFINITE_CORRECTION
            break
        if m > 0:
            crate = max(CRDOWN * crate, dnorm / delp)
        rate = crate if m else max(crate, CRATE_FLOOR)
        if dnorm * min(1.0, rate) <= tol:
            return _result((True, Stop.CONVERGED, y, acor, dnorm if m == 0 else wrms_norm(acor, ewt), m + 1, crate))
        if m > 0 and dnorm > RDIV * delp:
            stop = Stop.DIVERGING
            break
        delp = dnorm
    else:
        stop = Stop.TOO_SLOW
    if not np.isfinite(f).all():
        stop = Stop.NONFINITE_RHS
    return _result((False, stop, y, acor, math.nan, m + 1, crate))


def fixed_point_iteration(fun, t_new: float, y_pred: np.ndarray, psi: np.ndarray, gamma: float, ewt: np.ndarray,
                          tol: float) -> Iteration:
    """Fixed-point iteration ``acor ← gamma f(t_new, y_pred + acor) − psi`` from acor = 0, at most
    MAX_CORRECTOR_ITERS times, with the convergence and divergence tests of :func:`newton_iteration` (the
    rate starts at 1 and has no floor). Pure apart from the calls of ``fun``."""
    crate = 1.0
    acor = np.zeros_like(y_pred)
    y = y_pred
    delp = 0.0
    for m in range(MAX_CORRECTOR_ITERS):
        acor_new = gamma * fun(t_new, y)
        acor_new -= psi
        delta = acor_new - acor
        acor = acor_new
        y = y_pred + acor
        dnorm = wrms_norm(delta, ewt)
        if not math.isfinite(dnorm):
            return _result((False, Stop.NONFINITE_CORRECTION, y, acor, math.nan, m + 1, crate))
        if m > 0:
            crate = max(CRDOWN * crate, dnorm / delp)
        if dnorm * min(1.0, crate) <= tol:
            return _result((True, Stop.CONVERGED, y, acor, dnorm if m == 0 else wrms_norm(acor, ewt), m + 1, crate))
        if m > 0 and dnorm > RDIV * delp:
            return _result((False, Stop.DIVERGING, y, acor, math.nan, m + 1, crate))
        delp = dnorm
    return _result((False, Stop.TOO_SLOW, y, acor, math.nan, MAX_CORRECTOR_ITERS, crate))


# ---------------------------------------------------------------------------------------------
# The solver
# ---------------------------------------------------------------------------------------------


@dataclass
class StepControl:
    """What the prepare phase decides and the adjust phase applies: the next step ratio ``eta`` and
    order ``q_next``; ``qwait`` steps before h or q may change; ``acor_saved`` (with the ``h_saved`` it
    was computed with) the correction of the step before a decision, for the order q+1 estimate."""

    h_saved: float
    eta: float = 1.0
    q_next: int = 1
    qwait: int = 2  # L at q = 1
    acor_saved: np.ndarray | None = None


@dataclass
class CorrectorState:
    """The state of the Newton corrector between steps: the convergence rate ``crate`` measured last,
    the ``gamma_m`` M was factored with, and the step counts at the last factorization of M
    (``nstlp``) and evaluation of J (``nstlj``)."""

    crate: float = 1.0
    gamma_m: float = 0.0
    nstlp: int = 0
    nstlj: int = 0


class NordsieckDenseOutput(DenseOutput):
    """The history polynomial of one step: ``y(t) = sum_j zn[j] ((t − t_n)/h)^j`` on [t_old, t]."""

    def __init__(self, t_old: float, t: float, h: float, zn: np.ndarray):
        super().__init__(t_old, t)
        self.h = h
        self.zn = zn

    def _call_impl(self, t):
        return evaluate(self.zn, (t - self.t) / self.h)


class GearBDF(OdeSolver):
    """Variable-order (1–5), variable-step BDF in Nordsieck form with a modified Newton corrector.

    Parameters are those of :class:`scipy.integrate.BDF`: ``fun, t0, y0, t_bound, max_step=inf,
    rtol=1e-3, atol=1e-6, jac=None, jac_sparsity=None, vectorized=False, first_step=None``, and
    ``max_order`` (at most 5). ``jac`` is a callable, a constant matrix (dense or sparse), or None
    (finite differences, on ``jac_sparsity`` when given). With a sparse Jacobian the linear systems
    are solved by sparse LU. ``kernel`` (:data:`KERNELS`): ``python`` runs the step loop of this module,
    ``compiled`` the same loop in C (:mod:`gear_harness.methods.gear_kernel`; ValueError where it is not built
    or the state is complex), ``auto`` the compiled one where it can, else python.

    Attributes beyond OdeSolver's: ``order`` (q), ``nsteps``, ``nreject``, ``kernel`` (the kernel this
    solve runs) and ``kernel_note`` (why python, under ``auto``).

    State between steps: on the solver, the accepted history ``zn`` (``zp`` is the predictor's scratch
    array), ``h``, ``order``, ``acor`` of the last step and the counters; in ``ctl``
    (:class:`StepControl`), what the last step decided for the next; in ``nls``
    (:class:`CorrectorState`), the convergence rate and the ages of J and M; in ``linsys``
    (:class:`IterationMatrix`), J and the factors of M (with the compiled kernel, ``acor``, ``ctl``, ``nls``
    and a dense M live in C: :meth:`kernel_state`). The failures of the step under way (``ncf``,
    ``nef``) are local to :meth:`_step_impl`.
    """

    family = Family.BDF
    max_family_order = MAX_ORDER_BDF

    def __init__(
        self,
        fun,
        t0,
        y0,
        t_bound,
        max_step=np.inf,
        rtol=1e-3,
        atol=1e-6,
        jac=None,
        jac_sparsity=None,
        vectorized=False,
        first_step=None,
        max_order=None,
        kernel="auto",
        **extraneous,
    ):
        warn_extraneous(extraneous)
        super().__init__(fun, t0, y0, t_bound, vectorized, support_complex=True)
        self.max_step = validate_max_step(max_step)
        self.rtol, self.atol = validate_tol(rtol, atol, self.n)
        self.qmax = self.max_family_order if max_order is None else int(max_order)
        if not 1 <= self.qmax <= self.max_family_order:
            raise ValueError(f"max_order must be within 1..{self.max_family_order}, got {max_order}")
        self._coef = (None,) + tuple(coefficients(self.family, q) for q in range(1, self.qmax + 1))
        self.nsteps = 0
        self.nreject = 0
        self.last_rejection = ""
        self.order = 1
        self.linsys = self._make_iteration_matrix(jac, jac_sparsity)

        f0 = self.fun(self.t, self.y)
        if self.n == 0:
            h0 = 1.0
        elif first_step is None:
            h0 = self._initial_step(f0)
        else:
            h0 = validate_first_step(first_step, t0, t_bound)
        # the first step is at least the smallest step t resolves, as in SciPy's solvers: a max_step below
        # that is applied from the second step on, which then fails with STEP_UNDERFLOW
        h0 = max(min(h0, self.max_step), MIN_STEP_ULPS * math.ulp(float(t0)))
        self.h = self.direction * h0
        self.zn = np.zeros((self.qmax + 1, self.n), dtype=self.y.dtype)
        self.zp = np.empty_like(self.zn)
        self.zn[0] = self.y
        self.zn[1] = self.h * f0
        self.acor = np.zeros(self.n, dtype=self.y.dtype)
        self.ctl = StepControl(h_saved=self.h)
        self.nls = CorrectorState()
        self._bound_fuzz = 4.0 * EPS * max(abs(t0), abs(t_bound) if math.isfinite(t_bound) else 0.0)
        self.kernel, self.kernel_note = self._select_kernel(kernel)
        if self.kernel == "compiled":
            module, _ = _compiled_kernel()
            self._loop = module.StepLoop(self, kernel_constants(), self.family is Family.ADAMS)
            self._step_impl = self._loop.step  # OdeSolver.step calls it: the whole step in C

    def _select_kernel(self, kernel: str) -> tuple[str, str]:
        """The kernel this solve runs (``compiled`` or ``python``) and, for ``python`` under ``auto``, why."""
        if kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {', '.join(KERNELS)}; got {kernel!r}")
        if kernel == "python":
            return "python", "asked for"
        why = compiled_kernel_status()
        if why is None and np.iscomplexobj(self.y):
            why = "the compiled kernel takes real states, and y is complex"
        if why is None and self.n == 0:
            why = "an empty system takes no step"
        if why is None:
            return "compiled", ""
        if kernel == "compiled":
            raise ValueError(f"kernel='compiled' cannot run here: {why}")
        return "python", why

    @property
    def acor(self) -> np.ndarray:
        """The correction of the last accepted step, ``y_n − y_n(0)`` (the compiled kernel keeps it in C: a copy)."""
        loop = self.__dict__.get("_loop")
        return self._acor if loop is None else loop.state()["acor"]

    @acor.setter
    def acor(self, value: np.ndarray) -> None:
        self._acor = value

    def kernel_state(self) -> dict:
        """The last correction and the step-control and corrector state between steps (``acor``, ``ctl`` and
        ``nls`` of the Python kernel; the compiled one keeps them in C), for inspection and for the tests
        that compare the kernels."""
        if self.kernel == "compiled":
            return self._loop.state()
        ctl, nls = self.ctl, self.nls
        return {"acor": self.acor.copy(), "eta": ctl.eta, "q_next": ctl.q_next, "qwait": ctl.qwait,
                "h_saved": ctl.h_saved, "acor_saved": None if ctl.acor_saved is None else ctl.acor_saved.copy(),
                "crate": nls.crate, "gamma_m": nls.gamma_m, "nstlp": nls.nstlp, "nstlj": nls.nstlj}

    def _make_iteration_matrix(self, jac, jac_sparsity):
        return IterationMatrix(self, self.n, self.y.dtype, jac, jac_sparsity, self.fun_single)

    # --- the initial step ------------------------------------------------------------------

    def _initial_step(self, f0: np.ndarray) -> float:
        """|h0| by CVODE's rule, aimed at a local error of H0_ERROR: the geometric mean of a lower and
        an upper bound, refined a few times with an estimate of ‖y''‖ so that the local error of order
        1, h0² ‖y''‖ / 2, is H0_ERROR (cvHin aims at 1 and halves the result); where even the upper
        bound commits less, towards the upper bound."""
        t0, y0 = self.t, self.y
        tdist = abs(self.t_bound - t0)
        if tdist == 0.0:
            return 0.0
        far_end = abs(self.t_bound) if math.isfinite(self.t_bound) else 1.0
        tround = EPS * max(abs(t0), far_end)
        ewt = error_weights(y0, self.rtol, self.atol)
        hlb = HLB_FACTOR * tround
        hub = min(HUB_FACTOR * tdist, self.max_step)
        hub_inv = np.max(np.abs(f0) / (HUB_FACTOR * np.abs(y0) + 1.0 / ewt))
        if hub * hub_inv > 1.0:
            hub = 1.0 / hub_inv
        hg = math.sqrt(hlb * hub)
        if hub < hlb:
            return hg
        hnew = hg
        for count in range(1, H0_ITERS + 1):
            hs = hg * self.direction
            f1 = self.fun(t0 + hs, y0 + hs * f0)
            ydd = wrms_norm((f1 - f0) / hs, ewt)
            if not math.isfinite(ydd):  # f failed out there: try closer in
                hg = hnew = hg * H0_RETRY
                continue
            hnew = math.sqrt(2.0 * H0_ERROR / ydd) if ydd * hub * hub > 2.0 * H0_ERROR else math.sqrt(hg * hub)
            if count == H0_ITERS:
                break
            ratio = hnew / hg
            if 0.5 < ratio < 2.0:
                break
            if count > 1 and ratio > 2.0:
                hnew = hg
                break
            hg = hnew
        return min(max(hnew, hlb), hub)

    # --- the step ----------------------------------------------------------------------------

    def _step_impl(self):
        ctl = self.ctl
        if (ctl.eta != 1.0 or ctl.q_next != self.order or (self.nsteps and abs(self.h) > self.max_step)
                or self.direction * (self.t + self.h - self.t_bound) > 0):
            self._adjust()
        t = self.t
        self.ewt = ewt = error_weights(self.zn[0], self.rtol, self.atol)
        ncf = nef = 0
        previous = Previous.FIRST_CALL
        while True:
            q, h = self.order, self.h
            if abs(h) < MIN_STEP_ULPS * math.ulp(t):
                cause = f"; last rejection: {self.last_rejection}" if self.last_rejection else ""
                return False, f"{STEP_UNDERFLOW} (h={h:.3g} at t={t:.8g}{cause})"
            t_new = t + h
            if self.direction * (t_new - self.t_bound) >= -self._bound_fuzz:
                t_new = self.t_bound
            predict(self.zn, q, self.zp)
            coef = self._coef[q]
            outcome, iteration = self._solve_corrector(t_new, h * coef.gamma_factor, coef, ewt, previous)

            if outcome is not Outcome.CONVERGED:
                self.last_rejection = outcome.value
                ncf += 1
                self.nreject += 1
                if ncf == MAX_CONV_FAILS:
                    return False, f"{outcome.value} ({ncf} failures in one step at t={t:.8g}, h={h:.3g})"
                self._rescale(ETA_CONV_FAIL)
                previous = Previous.CONV_FAIL
                continue

            dsm = iteration.acnrm * coef.tq
            if dsm <= 1.0:
                break
            self.last_rejection = "the error test failed"
            nef += 1
            self.nreject += 1
            if nef == MAX_ERR_FAILS:
                return False, f"the error test failed repeatedly ({nef} times in one step at t={t:.8g}, h={h:.3g})"
            self._after_error_failure(nef, dsm)
            previous = Previous.ERR_FAIL

        self._complete_step(t_new, iteration.y, iteration.acor)
        self._prepare_next_step(dsm, had_failures=ncf + nef > 0)
        return True, None

    # --- phase: adjust -----------------------------------------------------------------------

    def _adjust(self) -> None:
        """Apply the order and step ratio chosen by :meth:`_prepare_next_step`, limited by max_step
        and by t_bound (the last step ends on it)."""
        eta = self.ctl.eta
        h_abs = abs(self.h)
        if h_abs * eta > self.max_step:
            eta = self.max_step / h_abs
        remaining = abs(self.t_bound - self.t)
        if h_abs * eta > remaining:
            eta = remaining / h_abs
        if self.ctl.q_next != self.order:
            self._change_order(self.ctl.q_next)
        if eta != 1.0:
            self._rescale(eta)
        self.ctl.eta = 1.0

    def _change_order(self, q_new: int) -> None:
        """Order q → q ± 1 (LSODE's rule in the fixed-coefficient form): going up, the new column is the
        jump of the top one spread over q+1 (``zn[q+1] = l[q] acor / (q+1)``); going down, the top
        column is dropped."""
        q = self.order
        if q_new == q + 1:
            self.zn[q_new] = self._coef[q].increase * self.acor
        self.order = q_new
        self.ctl.qwait = q_new + 1

    def _rescale(self, eta: float) -> None:
        """A new step size h·eta: the history is rescaled and the next change waits L steps."""
        rescale(self.zn, self.order, eta)
        self.h *= eta
        self.ctl.qwait = self.order + 1

    # --- phase: solve --------------------------------------------------------------------------

    def _solve_corrector(self, t_new: float, gamma: float, coef, ewt: np.ndarray,
                         previous: Previous) -> tuple[Outcome, Iteration | None]:
        """One attempt of the corrector at this step size: :func:`newton_iteration` on
        ``acor = gamma f(y_pred + acor) − zn(0)[1] / l[1]``, M = I − gamma J, with its retry ladder.

        Rung 1 uses M and J as the reuse rules leave them: M is factored again when it is stale (after a
        failed attempt, MSBP steps, or gamma moved by more than DGMAX), J is evaluated again when it is old
        (MSBJ steps) or after a convergence failure. A run that fails is repeated with M factored again
        (rung 2, unless rung 1 had a fresh M), then with J evaluated again too (rung 3, unless J was fresh
        or is constant); a singular M with an old J goes straight to rung 3. Returns the outcome and the
        last run of the iteration (None when none ran: M singular, or f not finite at the prediction)."""
        linsys = self.linsys
        nls = self.nls
        zp = self.zp
        y_pred = zp[0]
        psi = zp[1] * coef.gamma_factor
        fresh_m = (
            previous is not Previous.FIRST_CALL
            or linsys.lu is None
            or self.nsteps >= nls.nstlp + MSBP
            or abs(gamma / nls.gamma_m - 1.0) > DGMAX
        )
        fresh_j = not linsys.constant and (
            linsys.J is None or previous is Previous.CONV_FAIL or self.nsteps >= nls.nstlj + MSBJ
        )
        f_pred = self.fun(t_new, y_pred)
        tol = CORRECTOR_COEF / coef.tq
        while True:
            if fresh_m:
                if fresh_j and not np.isfinite(f_pred).all():
                    return Outcome.NONFINITE, None
                if not self._setup(t_new, y_pred, f_pred, gamma, ewt, fresh_j):
                    if fresh_j or linsys.constant:
                        return Outcome.SINGULAR, None
                    fresh_j = True  # M singular with an old J: evaluate J again
                    continue
            gamrat = gamma / nls.gamma_m
            scale = 2.0 / (1.0 + gamrat) if gamrat != 1.0 else 1.0
            iteration = newton_iteration(self.fun, t_new, y_pred, f_pred, psi, gamma, linsys.solve, scale, ewt, tol,
                                         nls.crate)
            nls.crate = iteration.crate
            if iteration.converged:
                return Outcome.CONVERGED, iteration
            if iteration.stop is Stop.NONFINITE_RHS:
                return Outcome.NONFINITE, iteration
            if not fresh_m:  # rung 2: factor M again
                fresh_m = True
            elif not fresh_j and not linsys.constant:  # rung 3: evaluate J again too
                fresh_j = True
            else:  # J and M were fresh: give up on this step size
                return Outcome.NO_CONVERGENCE, iteration

    def _setup(self, t_new, y_pred, f_pred, gamma, ewt, fresh_j: bool) -> bool:
        """Factor M = I − gamma J, with J evaluated at the predicted point first when ``fresh_j``;
        False when M is singular."""
        if fresh_j:
            self.linsys.evaluate(t_new, y_pred, f_pred, ewt, self.h)
            self.nls.nstlj = self.nsteps
        self.nls.gamma_m = gamma
        self.nls.crate = 1.0
        self.nls.nstlp = self.nsteps
        return self.linsys.factor(gamma)

    # --- phase: error-test failure -------------------------------------------------------------

    def _after_error_failure(self, nef: int, dsm: float) -> None:
        """Escalating recovery: shrink h; after ERR_FAILS_BEFORE_ORDER_DROP failures drop the order;
        at order 1 restart the history from f(t, y).

        At an order whose history is not damped when h shrinks at every step (Adams, q ≥ 8: see
        :func:`gear_harness.methods.nordsieck.history_growth`) the order q−1 is also weighed at every failure, and
        taken when it promises the longer step (LSODE's and DIFSUB's rule). Shrinking h alone there
        can lock into one failure per step, each step cutting h by ~0.8, until h underflows."""
        q = self.order
        if nef <= ERR_FAILS_BEFORE_ORDER_DROP:
            eta = step_ratio(dsm, q + 1, BIAS_SAME, ETA_ADDON)
            coef = self._coef[q]
            if not coef.damped_when_h_shrinks:
                eta_down = step_ratio(wrms_norm(self.zn[q], self.ewt) * coef.tq_down, q, BIAS_DOWN, ETA_ADDON)
                if eta_down > eta:
                    self._change_order(q - 1)
                    eta = min(eta_down, 1.0)
            eta = max(ETA_MIN_ERR_FAIL, eta)
            if nef >= SMALL_NEF:
                eta = min(eta, ETA_MAX_ERR_FAIL)
            self._rescale(eta)
        elif q > 1:
            self._change_order(q - 1)
            self._rescale(ETA_MIN_ERR_FAIL)
        else:
            self.h *= ETA_MIN_ERR_FAIL
            self.zn[1] = self.h * self.fun(self.t, self.zn[0])
            self.ctl.qwait = LONG_WAIT

    # --- phase: complete ------------------------------------------------------------------------

    def _complete_step(self, t_new: float, y: np.ndarray, acor: np.ndarray) -> None:
        q = self.order
        correct(self.zp, q, self._coef[q].l, acor, out=self.zn)
        self.t = t_new
        self.y = y
        self.acor = acor
        self.nsteps += 1
        ctl = self.ctl
        ctl.qwait -= 1
        if ctl.qwait == 1 and q != self.qmax:
            ctl.acor_saved = acor
            ctl.h_saved = self.h

    # --- phase: prepare the next step ---------------------------------------------------------

    def _prepare_next_step(self, dsm: float, had_failures: bool) -> None:
        """Choose eta and q for the next step (applied by :meth:`_adjust`).

        Nothing changes before L = q+1 steps have been taken with this h and q (``qwait``) or after a
        step that ``had_failures`` (then not before two more steps). Otherwise the step ratios for orders
        q−1 (from zn[q]), q (from acor) and q+1 (from the change of acor over the last step) are compared
        and the largest wins (ties: keep the order, then lower it), capped at ETA_MAX; a ratio below
        ETA_KEEP_BELOW keeps h and q, and the comparison is made again two steps later."""
        q = self.order
        ctl = self.ctl
        if had_failures or ctl.qwait != 0:
            if had_failures:
                ctl.qwait = max(ctl.qwait, 2)
            ctl.q_next, ctl.eta = q, 1.0
        else:
            ctl.q_next, ctl.eta = self._choose_order(step_ratio(dsm, q + 1, BIAS_SAME, ETA_ADDON))
            if ctl.eta < ETA_KEEP_BELOW:
                ctl.q_next, ctl.eta = q, 1.0
                ctl.qwait = 2
            else:
                ctl.eta = min(ctl.eta, ETA_MAX)

    def _choose_order(self, eta_q: float) -> tuple[int, float]:
        q = self.order
        coef = self._coef[q]
        ewt = self.ewt
        eta_down = 0.0
        if q > 1:
            eta_down = step_ratio(wrms_norm(self.zn[q], ewt) * coef.tq_down, q, BIAS_DOWN, ETA_ADDON)
        eta_up = 0.0
        if q < self.qmax and self.ctl.acor_saved is not None:
            cquot = (self.h / self.ctl.h_saved) ** (q + 1)
            dup = wrms_norm(self.acor - cquot * self.ctl.acor_saved, ewt) * coef.tq_up
            eta_up = step_ratio(dup, q + 2, BIAS_UP, ETA_ADDON)
        best = max(eta_down, eta_q, eta_up)
        if best < ETA_KEEP_BELOW or best == eta_q:
            return q, eta_q
        if best == eta_down:
            return q - 1, eta_down
        return q + 1, eta_up

    # --- dense output ---------------------------------------------------------------------------

    def _dense_output_impl(self):
        return NordsieckDenseOutput(self.t_old, self.t, self.h, self.zn[: self.order + 1].copy())


class GearAdams(GearBDF):
    """The same Nordsieck machinery with Adams–Moulton coefficients (orders 1–12) and a fixed-point
    corrector (no Jacobian): Gear's DIFSUB ``MF = 10`` and CVODE's nonstiff mode."""

    family = Family.ADAMS
    max_family_order = MAX_ORDER_ADAMS

    def __init__(self, fun, t0, y0, t_bound, jac=None, jac_sparsity=None, **options):
        super().__init__(fun, t0, y0, t_bound, **options)

    def _make_iteration_matrix(self, jac, jac_sparsity):
        return None

    def _solve_corrector(self, t_new: float, gamma: float, coef, ewt: np.ndarray,
                         previous: Previous) -> tuple[Outcome, Iteration | None]:
        """One run of :func:`fixed_point_iteration` on ``acor ← gamma f(y_pred + acor) − zn(0)[1] / l[1]``;
        a correction that is not finite is NONFINITE, any other failure NO_CONVERGENCE."""
        zp = self.zp
        iteration = fixed_point_iteration(self.fun, t_new, zp[0], zp[1] * coef.gamma_factor, gamma, ewt,
                                          CORRECTOR_COEF / coef.tq)
        if iteration.converged:
            return Outcome.CONVERGED, iteration
        if iteration.stop is Stop.NONFINITE_CORRECTION:
            return Outcome.NONFINITE, iteration
        return Outcome.NO_CONVERGENCE, iteration


# ---------------------------------------------------------------------------------------------
# The harness's methods
# ---------------------------------------------------------------------------------------------


GEAR_CITATION = (
    "Gear, Numerical Initial Value Problems in ODEs (1971), DIFSUB; Byrne & Hindmarsh, ACM TOMS 1 (1975); "
    "Hindmarsh et al., SUNDIALS/CVODE, ACM TOMS 31 (2005)"
)


class GearMethod(OdeSolverMethod):
    """The registry's face of :class:`GearBDF` / :class:`GearAdams`: the :class:`OdeSolverMethod` adapter
    with Gear's citation (see the adapter for what it reads and derives). It stops with status ``failed`` at
    ``max_steps`` steps or on the solver's own failure (its message says which), fills ``y_eval`` from the
    Nordsieck interpolants and locates events on them (only then are the interpolants kept); with a terminal
    event it checks each accepted step on its interpolant and stops at the first zero (the
    ``terminal_events`` trait, see the adapter's contract, item 3). ``nsteps`` counted by the adapter equals
    ``GearBDF.nsteps``; ``nreject`` is ``GearBDF.nreject``.

    ``kernel`` is the solver's (``auto``: the compiled step loop where it is built, else the Python one).
    Which kernel runs is part of the fingerprint (:func:`kernel_identity`: the compiled kernel with the
    sha256 of its source, or python) and of the description ``list methods`` prints, so a row says which
    made it and a run without the compiled kernel is never mistaken for one with it.
    """

    def __init__(self, name: str, solver_class: type[GearBDF], capabilities: Capabilities, description: str,
                 kernel: str = "auto"):
        if kernel not in KERNELS:
            raise ValueError(f"method {name!r}: kernel must be one of {', '.join(KERNELS)}; got {kernel!r}")
        super().__init__(name, solver_class, capabilities=capabilities, description=description,
                         citation=GEAR_CITATION, options={"kernel": kernel})
        self.kernel = kernel
        self._summary = description

    @property
    def kernel_in_use(self) -> str:
        """``compiled <sha256>`` or ``python`` (for complex states ``auto`` falls back per solve, and the
        solver's ``kernel_note`` says so)."""
        return "python" if self.kernel == "python" else kernel_identity()

    @property
    def description(self) -> str:
        if self.kernel == "python":
            return f"{self._summary}; the Python step loop (the reference kernel)"
        why = compiled_kernel_status()
        if why is None:
            return f"{self._summary}; the compiled step loop (Cython)"
        return f"{self._summary}; the Python step loop, because {why}"

    @description.setter
    def description(self, value: str) -> None:
        self._summary = value

    @property
    def fingerprint(self) -> str:
        return definition_hash(super().fingerprint, self.kernel_in_use)


GEAR_CAPABILITIES = Capabilities(
    adaptive=True, max_order=MAX_ORDER_BDF, implicit=True, uses_jacobian=True, sparse_jacobian=True, events=True,
    terminal_events=True,
)
GEAR_ADAMS_CAPABILITIES = Capabilities(adaptive=True, max_order=MAX_ORDER_ADAMS, events=True, terminal_events=True)
GEAR_SUMMARY = (
    "handwritten variable-order BDF (1-5) in Nordsieck form, modified Newton with LU reuse (DIFSUB/CVODE line)"
)
GEAR_ADAMS_SUMMARY = "handwritten variable-order Adams-Moulton (1-12) in Nordsieck form, fixed-point iteration"

gear = GearMethod("gear", GearBDF, GEAR_CAPABILITIES, GEAR_SUMMARY)
gear_adams = GearMethod("gear-adams", GearAdams, GEAR_ADAMS_CAPABILITIES, GEAR_ADAMS_SUMMARY)
#: the same methods on the Python kernel, the reference: beside ``gear`` they show what the compiled loop changes
gear_python = GearMethod("gear-python", GearBDF, GEAR_CAPABILITIES, GEAR_SUMMARY, kernel="python")
gear_adams_python = GearMethod("gear-adams-python", GearAdams, GEAR_ADAMS_CAPABILITIES, GEAR_ADAMS_SUMMARY,
                               kernel="python")

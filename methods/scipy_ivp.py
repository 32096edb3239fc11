"""SciPy's ``solve_ivp`` solvers: BDF, LSODA, Radau, RK45 and DOP853.

How SciPy's counters map to ours (``scipy.integrate.solve_ivp`` result ``sol``):

=============  ===============================================================================
ours           SciPy
=============  ===============================================================================
nfev_backend   ``sol.nfev`` (SciPy counts every call of ``fun``; its finite-difference Jacobian
               calls go through ``fun`` as well, so it equals the harness's ``nfev``)
njev           ``sol.njev`` (analytic or finite-difference; 0 for the explicit methods)
nlu            ``sol.nlu`` (0 for the explicit methods)
nsteps         the number of calls of the solver's ``_step_impl`` (one accepted step each), counted
               by a subclass of the SciPy solver class, which also enforces ``max_steps``
nreject        ``None``: solve_ivp does not report rejected steps
=============  ===============================================================================

Terminal events (the ``terminal_events`` trait) are solve_ivp's own: ``terminal`` is set on the event
function, and solve_ivp's status 1 (stopped by one) is status ok with ``t_final`` that zero.
"""

from __future__ import annotations

import numpy as np
import scipy
import scipy.integrate
import scipy.sparse
from scipy.integrate import OdeSolver, solve_ivp

from gear_harness.core import Capabilities, Counters, Method, Problem, Request, Solution, Status

SCIPY_CITATION = "Virtanen et al., SciPy 1.0, Nature Methods 17 (2020); scipy.integrate.solve_ivp"


#: what SciPy's brentq says when the ends of an interval do not bracket a zero
BRACKET_ERROR = "f(a) and f(b) must have different signs"


class StepLimitReached(Exception):
    """Raised by a counted solver class when it would take more than ``max_steps`` steps."""


def counted_solver(name: str, max_steps: int) -> tuple[type[OdeSolver], list[int]]:
    """SciPy's solver class ``name`` with its steps counted (in the returned list) and limited."""
    base: type[OdeSolver] = getattr(scipy.integrate, name)
    taken = [0]

    class Counted(base):
        def _step_impl(self):
            if taken[0] >= max_steps:
                return False, f"more than max_steps={max_steps} steps"
            taken[0] += 1
            return super()._step_impl()

    Counted.__name__ = f"Counted{name}"
    return Counted, taken


class ScipyIVP(Method):
    """One ``solve_ivp`` method; ``solver`` is its SciPy name ("BDF", "RK45", …)."""

    version = scipy.__version__

    def __init__(self, name: str, solver: str, capabilities: Capabilities, description: str, citation: str):
        self.name = name
        self.solver = solver
        self.capabilities = capabilities
        self.description = description
        self.citation = f"{citation}; {SCIPY_CITATION}"

    def _jacobian_options(self, problem: Problem) -> dict:
        if not self.capabilities.uses_jacobian:
            return {}
        if problem.jac is not None:
            if self.solver == "LSODA":  # LSODA takes dense Jacobians only
                jac = problem.jac
                return {"jac": lambda t, y: _dense(jac(t, y))}
            return {"jac": problem.jac}
        if problem.jac_sparsity is not None and self.solver != "LSODA":
            return {"jac_sparsity": problem.jac_sparsity}
        return {}

    def solve(self, problem: Problem, request: Request) -> Solution:
        events = []
        for event in request.events:
            fun = (lambda e: lambda t, y: e.fun(t, y))(event)
            fun.direction, fun.terminal = event.direction, event.terminal
            events.append(fun)
        solver_class, taken = counted_solver(self.solver, request.max_steps)
        try:
            sol = solve_ivp(
                problem.rhs,
                problem.t_span,
                np.array(problem.y0),
                method=solver_class,
                rtol=request.rtol,
                atol=request.atol,
                dense_output=request.t_eval is not None,
                events=events or None,
                **self._jacobian_options(problem),
            )
        except ValueError as exc:
            # solve_ivp brackets an event by the signs of g at the ends of a step but refines it on the step's
            # interpolant: for a g within rounding of 0 at a step end (a restart on a switch the trajectory
            # chatters on) the two can disagree, and its brentq raises
            if not (any(e.terminal for e in request.events) and BRACKET_ERROR in str(exc)):
                raise
            return Solution.failure(Status.FAILED, f"solve_ivp could not locate an event: {exc}",
                                    Counters(nsteps=taken[0]))
        counters = Counters(
            nfev_backend=int(sol.nfev),
            njev=int(sol.njev),
            nlu=int(sol.nlu),
            nsteps=taken[0],
        )
        y_final = sol.y[:, -1].copy() if sol.y.size else None
        y_eval = None
        if request.t_eval is not None and sol.sol is not None:
            t_eval = np.asarray(request.t_eval)
            y_eval = np.full((t_eval.size, problem.n), np.nan)
            inside = t_eval <= sol.t[-1]
            if inside.any():  # SciPy's OdeSolution cannot evaluate an empty array of times
                y_eval[inside] = sol.sol(t_eval[inside]).T
        # status 1: a terminal event stopped the solve; t_final (sol.t[-1]) is then its zero, which SciPy also
        # records as the last entry of that event's t_events
        status = Status.OK if sol.status in (0, 1) else Status.FAILED
        if status is Status.OK and (y_final is None or not np.all(np.isfinite(y_final))):
            status = Status.DIVERGED
        return Solution(
            status=status,
            message="" if status is Status.OK else str(sol.message),
            t_final=float(sol.t[-1]),
            y_final=y_final,
            y_eval=y_eval,
            t_events=tuple(np.asarray(t) for t in (sol.t_events or ())),
            y_events=tuple(np.asarray(y).reshape(-1, problem.n) for y in (sol.y_events or ())),
            counters=counters,
            dense=sol.sol,
        )


def _dense(matrix):
    return matrix.toarray() if scipy.sparse.issparse(matrix) else matrix


_IMPLICIT = dict(adaptive=True, implicit=True, uses_jacobian=True, sparse_jacobian=True, events=True,
                 terminal_events=True)

scipy_bdf = ScipyIVP(
    "scipy-bdf", "BDF", Capabilities(max_order=5, **_IMPLICIT),
    "SciPy BDF: variable-order (1-5) quasi-constant-step NDF/BDF, pure Python",
    "Shampine & Reichelt, SIAM J. Sci. Comput. 18 (1997)",
)
scipy_radau = ScipyIVP(
    "scipy-radau", "Radau", Capabilities(order=5, **_IMPLICIT),
    "SciPy Radau IIA: implicit Runge-Kutta of order 5, pure Python",
    "Hairer & Wanner, Solving ODEs II (1996), sec. IV.8",
)
scipy_lsoda = ScipyIVP(
    "scipy-lsoda", "LSODA", Capabilities(max_order=12, **{**_IMPLICIT, "sparse_jacobian": False}),
    "SciPy LSODA: ODEPACK's Adams/BDF with automatic stiffness switching (Fortran)",
    "Petzold, SIAM J. Sci. Stat. Comput. 4 (1983); Hindmarsh, ODEPACK (1983)",
)
scipy_rk45 = ScipyIVP(
    "scipy-rk45", "RK45", Capabilities(adaptive=True, order=5, events=True, terminal_events=True),
    "SciPy RK45: explicit Dormand-Prince 5(4), pure Python",
    "Dormand & Prince, J. Comput. Appl. Math. 6 (1980)",
)
scipy_dop853 = ScipyIVP(
    "scipy-dop853", "DOP853", Capabilities(adaptive=True, order=8, events=True, terminal_events=True),
    "SciPy DOP853: explicit Dormand-Prince 8(5,3), pure Python",
    "Hairer, Nørsett & Wanner, Solving ODEs I (1993), sec. II.10",
)

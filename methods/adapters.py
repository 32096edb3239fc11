"""Any :class:`scipy.integrate.OdeSolver` as a harness method, in one line::

    my_solver = OdeSolverMethod("my-solver", MySolver, description="…", citation="…")

:class:`OdeSolverMethod` drives the solver step by step up to t_end, exactly as ``solve_ivp`` does,
and turns what the solver knows into a :class:`~gear_harness.core.Solution`. The handwritten ``gear``
and ``gear-adams`` (:mod:`gear_harness.methods.gear`) are built on it.

How the solver's attributes map to ours (``solver`` is the instance built for one solve):

=============  ===============================================================================
ours           the solver
=============  ===============================================================================
nfev           counted by the harness (it wraps ``problem.rhs`` before the solver sees it)
nfev_backend   ``solver.nfev`` (SciPy's rule: calls through ``self.fun``; finite-difference
               Jacobians of SciPy's BDF/Radau go through it too, GearBDF's do not)
njev           ``solver.njev`` (analytic and finite-difference evaluations, as the solver counts)
nlu            ``solver.nlu``
nsteps         counted by the adapter: successful calls of ``solver.step()``, one accepted step
               each (a solver's own ``nsteps`` attribute, when it has one, is not read, so the rule
               is the same for every solver; for GearBDF the two are equal)
nreject        ``solver.nreject`` when the solver has that attribute, else ``None``
=============  ===============================================================================

A counter the solver lacks (no ``njev`` attribute, say) is ``None``.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.integrate import OdeSolution, OdeSolver

from gear_harness.core import Capabilities, Counters, Method, Problem, Request, Solution, Status
from gear_harness.fingerprint import definition_hash
from gear_harness.interpolate import TerminalZero, first_terminal_zero, locate_events, with_terminal_zero

#: the constructor arguments the adapter sets itself; ``options`` may not give them
RESERVED_OPTIONS = frozenset({"fun", "t0", "y0", "t_bound", "rtol", "atol", "jac", "jac_sparsity"})


def constructor_parameters(solver_class: type[OdeSolver]) -> frozenset[str]:
    """The names the constructor of ``solver_class`` takes explicitly.

    A ``**kwargs`` catch-all is not acceptance (SciPy's explicit solvers swallow ``jac`` into
    ``**extraneous`` and warn); when a constructor has one, the constructor of the next class in the
    MRO is read too, since a subclass may forward its ``**options`` there (up to, not including,
    :class:`OdeSolver` itself, whose constructor takes no ``jac``).
    """
    names: set[str] = set()
    for klass in solver_class.__mro__:
        if klass is OdeSolver or klass is object:
            break
        if "__init__" not in vars(klass):
            continue
        parameters = inspect.signature(klass.__init__).parameters.values()
        names.update(p.name for p in parameters
                     if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY))
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
            break
    return frozenset(names)


def derived_capabilities(solver_class: type[OdeSolver], order: int | None = None) -> Capabilities:
    """The traits :class:`OdeSolverMethod` assumes of ``solver_class`` unless told otherwise.

    ``adaptive`` and ``events`` always; ``terminal_events`` when the class has a dense output (it overrides
    ``OdeSolver._dense_output_impl``, as every SciPy solver does): the adapter stops at a terminal event on
    the interpolants of the steps for any such solver (:class:`OdeSolverMethod`, contract item 3), so that
    ``"<name>+restart"`` (:mod:`gear_harness.switching`) works for it; ``uses_jacobian`` (and ``implicit``)
    when the constructor takes ``jac``; ``sparse_jacobian`` when it also takes ``jac_sparsity``; ``order``
    from the argument, else from an integer class attribute ``order`` (SciPy's Runge–Kutta classes have one),
    else ``None``.
    """
    accepted = constructor_parameters(solver_class)
    if order is None:
        declared = getattr(solver_class, "order", None)
        order = declared if isinstance(declared, int) and not isinstance(declared, bool) else None
    uses_jacobian = "jac" in accepted
    return Capabilities(adaptive=True, order=order, implicit=uses_jacobian, uses_jacobian=uses_jacobian,
                        sparse_jacobian=uses_jacobian and "jac_sparsity" in accepted, events=True,
                        terminal_events=has_dense_output(solver_class))


def has_dense_output(solver_class: type[OdeSolver]) -> bool:
    """Whether ``solver_class`` gives a dense output: it (or a base class other than :class:`OdeSolver`,
    whose ``_dense_output_impl`` raises ``NotImplementedError``) defines ``_dense_output_impl``."""
    return getattr(solver_class, "_dense_output_impl", None) is not OdeSolver._dense_output_impl


class _TrajectoryDense:
    """``dense(t)`` in the harness's layout (rows are times) over the interpolants of all steps."""

    def __init__(self, solution: OdeSolution):
        self.solution = solution

    def __call__(self, t):
        y = self.solution(t)
        return y.T if np.ndim(t) else y


class OdeSolverMethod(Method):
    """A :class:`scipy.integrate.OdeSolver` subclass as a harness method.

    Contract (what is asked of ``solver_class`` and what the adapter does with it):

    1. ``solver_class(fun, t0, y0, t_bound, rtol=…, atol=…, **options)`` builds the solver; ``atol`` is
       ``request.atol``, else ``problem.suggested_atol(rtol)``. ``jac=problem.jac`` (and, when the problem
       has no Jacobian, ``jac_sparsity=problem.jac_sparsity`` if it has a pattern) are passed only when
       the capabilities say ``uses_jacobian`` and the constructor names the argument
       (:func:`constructor_parameters`). ``options`` (``max_step``, ``first_step`` …) must be named by the
       constructor and may not set the arguments the adapter sets (:data:`RESERVED_OPTIONS`): else
       ``ValueError`` when the method is made. A constructor that raises ``ValueError`` or ``TypeError``
       (a bad option value) gives a ``failed`` Solution naming the error.
    2. The adapter calls ``solver.step()`` while ``solver.status == "running"`` and reads ``solver.t``,
       ``solver.y``; ``status == "failed"`` gives status ``failed`` with the message ``step()`` returned.
       Before each step it enforces ``request.max_steps`` (status ``failed``, the message names
       max_steps and t). A non-finite final state gives ``diverged``.
    3. Only when ``t_eval`` or events are requested, ``solver.dense_output()`` is kept after each step;
       ``y_eval``, the events (:func:`~gear_harness.interpolate.locate_events`) and ``Solution.dense``
       come from those interpolants. With a terminal event (see :class:`~gear_harness.core.Method`, item 4)
       each accepted step is searched on its interpolant for a zero
       (:func:`~gear_harness.interpolate.first_terminal_zero`); at the first the solve stops there with status
       ``ok``, and the history (``y_eval``, the events, ``dense``) ends at it. The adapter does this for any
       solver with a dense output, and so derives ``terminal_events`` for it (:func:`derived_capabilities`).
    4. Counters: see the table in :mod:`gear_harness.methods.adapters`.
    5. Capabilities default to :func:`derived_capabilities`; ``capabilities=`` replaces them whole.
       Exceptions raised by ``step()`` (a right-hand side that raises) are not caught: the runner
       makes them rows, and a time limit must be able to pass through.

    ``version`` and the solver class's code (its module closure) are in the fingerprint, and so are
    ``options``.
    """

    def __init__(
        self,
        name: str,
        solver_class: type[OdeSolver],
        *,
        description: str,
        citation: str = "",
        capabilities: Capabilities | None = None,
        options: Mapping[str, Any] | None = None,
        order: int | None = None,
        version: str = "1",
    ):
        if not (isinstance(solver_class, type) and issubclass(solver_class, OdeSolver)):
            raise TypeError(f"method {name!r}: {solver_class!r} is not a subclass of scipy.integrate.OdeSolver")
        clash = sorted(RESERVED_OPTIONS & set(options or ()))
        if clash:
            raise ValueError(f"method {name!r}: options may not set {', '.join(clash)} (the adapter sets them)")
        accepted = constructor_parameters(solver_class)
        unknown = sorted(set(options or ()) - accepted)
        if unknown:
            raise ValueError(f"method {name!r}: {solver_class.__name__} takes no option {', '.join(unknown)}; "
                             f"it takes {', '.join(sorted(accepted - RESERVED_OPTIONS)) or 'none'}")
        self.name = name
        self.solver_class = solver_class
        self.description = description
        self.citation = citation
        self.version = version
        self.options = MappingProxyType(dict(options or {}))
        self.capabilities = capabilities if capabilities is not None else derived_capabilities(solver_class, order)
        self._accepted = accepted

    @property
    def fingerprint(self) -> str:
        options = sorted((key, repr(value)) for key, value in self.options.items())
        return definition_hash(type(self), self.solver_class, self.name, self.version, repr(self.capabilities),
                               options)

    def solver_options(self, problem: Problem, request: Request) -> dict[str, Any]:
        """The keyword arguments of the solver's constructor for this solve (contract, item 1)."""
        atol = request.atol if request.atol is not None else problem.suggested_atol(request.rtol)
        options = {**self.options, "rtol": request.rtol, "atol": atol}
        if self.capabilities.uses_jacobian and "jac" in self._accepted:
            options["jac"] = problem.jac
            if problem.jac is None and problem.jac_sparsity is not None and "jac_sparsity" in self._accepted:
                options["jac_sparsity"] = problem.jac_sparsity
        return options

    def solve(self, problem: Problem, request: Request) -> Solution:
        if request.rtol is None:
            return Solution.failure(Status.FAILED, f"{self.name} needs rtol")
        options = self.solver_options(problem, request)
        try:
            solver = self.solver_class(problem.rhs, problem.t0, np.array(problem.y0), problem.t_end, **options)
        except (TypeError, ValueError) as exc:
            return Solution.failure(Status.FAILED, f"{self.name}: {self.solver_class.__name__} could not be set up: "
                                                   f"{type(exc).__name__}: {exc}")
        keep = request.t_eval is not None or bool(request.events)
        terminal = any(event.terminal for event in request.events)
        ts, ys, interpolants = [solver.t], [solver.y.copy()], []
        status, message, nsteps, stop = Status.OK, "", 0, None
        while solver.status == "running":
            if nsteps >= request.max_steps:
                status = Status.FAILED
                message = f"step limit reached: max_steps={request.max_steps} at t={solver.t:.8g}"
                break
            failure = solver.step()
            if solver.status == "failed":
                status, message = Status.FAILED, failure or f"{self.solver_class.__name__} failed"
                break
            nsteps += 1
            if keep:
                ts.append(solver.t)
                ys.append(solver.y)
                interpolants.append(solver.dense_output())
            if terminal:
                stop = first_terminal_zero(request.events, ts[-2], ys[-2], ts[-1], ys[-1], interpolants[-1])
                if stop is not None:  # the history ends at the zero (contract, item 3)
                    ts[-1], ys[-1] = stop.t, stop.y
                    break
        t_final, y_final = (stop.t, stop.y.copy()) if stop is not None else (solver.t, solver.y.copy())
        if not np.isfinite(y_final).all():
            status, message = Status.DIVERGED, f"non-finite state at t={t_final:.8g}"
        counters = Counters(
            njev=_counter(solver, "njev"),
            nlu=_counter(solver, "nlu"),
            nsteps=nsteps,
            nreject=_counter(solver, "nreject"),
            nfev_backend=_counter(solver, "nfev"),
        )
        dense = None
        if keep and interpolants:
            dense = _TrajectoryDense(OdeSolution(np.array(ts), interpolants))
        y_eval, t_events, y_events = trajectory_outputs(problem, request, np.array(ts), np.array(ys), dense, stop)
        return Solution(
            status=status,
            message=message,
            t_final=float(t_final),
            y_final=y_final,
            y_eval=y_eval,
            t_events=t_events,
            y_events=y_events,
            counters=counters,
            dense=dense,
        )


def trajectory_outputs(
    problem: Problem, request: Request, ts: np.ndarray, ys: np.ndarray, dense, stop: TerminalZero | None = None
) -> tuple[np.ndarray | None, tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """``y_eval``, ``t_events`` and ``y_events`` of a solve from its accepted steps ``ts``/``ys`` and its
    ``dense`` output on ``[t0, ts[-1]]`` (``None`` when no step was kept): rows of ``t_eval`` past the last
    step stay NaN, the row at t0 is y0. ``stop``: the terminal zero the solve stopped at (then
    ``ts[-1] == stop.t``), recorded exactly as the last zero of its event."""
    y_eval = None
    t_events: tuple[np.ndarray, ...] = ()
    y_events: tuple[np.ndarray, ...] = ()
    if request.t_eval is not None:
        t_eval = np.asarray(request.t_eval, dtype=float)
        y_eval = np.full((t_eval.size, problem.n), np.nan)
        y_eval[t_eval == problem.t0] = problem.y0
        inside = t_eval <= ts[-1]
        if dense is not None and inside.any():
            y_eval[inside] = dense(t_eval[inside])
    if request.events and dense is not None:
        t_events, y_events = locate_events(request.events, ts, ys, dense)
        if stop is not None:
            t_events, y_events = with_terminal_zero(t_events, y_events, stop, after=ts[-2])
    return y_eval, t_events, y_events


def _counter(solver: OdeSolver, name: str) -> int | None:
    value = getattr(solver, name, None)
    return None if value is None else int(value)

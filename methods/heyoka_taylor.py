"""``heyoka``: the adaptive high-order Taylor integrator heyoka, LLVM-compiled from a symbolic right-hand side.

heyoka (Biscani & Izzo 2021) builds the Taylor series of the solution by automatic differentiation of the
right-hand side's *expression*, compiles the recurrences with LLVM, and steps with an order and step size
chosen from its tolerance. It never calls a Python right-hand side while it integrates, so it needs the
problem as expressions:

* from :attr:`Problem.symbolic <gear_harness.core.Problem>`, called with the ``heyoka`` module as ``ops``,
  heyoka's time as ``t`` and heyoka variables as ``y``;
* or, for a problem that gives no symbolic form, by *tracing* its ``rhs``: ``rhs`` is called once with the
  same arguments (``y`` an object array of variables). That works for a right-hand side written in plain
  arithmetic (``y[1]``, ``-y[0]``, ``0.04 * y1 * y2``, ``np.array([...])``) and fails, with a message, on
  anything else (``math.sin``, comparisons, NumPy ufuncs). A branch on a value could be traced silently
  down one side, so the traced form is compared with ``rhs`` at two points before it is used.

Either way the expressions are compared with ``problem.rhs`` at ``(t0, y0)`` and at a point off it (the
symbolic form evaluated with NumPy, the traced one by heyoka's compiled function ``cfunc``); a disagreement
fails the solve.
A problem with switches (a kink or jump of ``rhs``) and no symbolic form is unsupported: a Taylor series
does not step over a kink, and this wrapper does not stop at switches.

Tolerance. heyoka has one tolerance ε, and its error control is neither per component nor SciPy's
``rtol * |y_i| + atol_i``: the Taylor order is fixed by ε (about −ln ε / 2 + 1, e.g. 8 at 1e-6, 19 at 1e-15)
and each step size is chosen from the norms of the last two Taylor coefficients of the whole state, so
that the local error is at most about ε ‖y‖∞ when ‖y‖∞ > 1 and ε absolutely when ‖y‖∞ ≤ 1. We pass
``ε = min(rtol, min(atol))``: where ‖y‖∞ ≤ 1 the control is absolute, so ε must be the absolute tolerance
the other methods are held to (a pendulum's atol is 1e-2 rtol; with ε = rtol heyoka would run 100 times
looser than the methods beside it at the same setting). A component much smaller than the largest one
is still controlled only to ε ‖y‖∞ (rober's y2 ~ 1e-14 is not resolved relatively).

Counters (ours ← heyoka's):

=============  ==========================================================================================
``nsteps``     the steps of ``propagate_until`` (the last one cut at t_end)
``nreject``    0: a Taylor step is sized from its coefficients before it is taken, none is rejected
``nfev``       ``None``: heyoka evaluates its compiled expressions, never ``problem.rhs`` while it steps
               (our own calls, the two check points and the trace, are 2 or 3 per set-up); the
               ``compiled_rhs`` trait tells the runner, so a row's ``nfev`` is empty, not that count
``njev``       ``None`` (no Jacobian); ``nlu`` ``None``; ``nfev_backend`` ``None``
=============  ==========================================================================================

Set-up time and the cache. Building the integrator (expressions, LLVM compilation: 0.01–0.1 s for the
pendulum, dahlquist, vdpol and rober, up to 0.6 s for the gear pair's five harmonics at tol 1e-15, measured
cold; heyoka keeps compiled code in a disk cache of its own, ~/.cache/heyoka by default, so the same build in
a later process may cost less) is done once per (form, number of unknowns, tolerance) and kept in the method
instance, at most :data:`CACHE_SIZE` of them. That is a cache of compiled code only: before every solve
the integrator's time and state are reset to ``t0`` and ``y0``, so a solve's result does not depend on
what was solved before (the contract's "no state between calls" holds for results). Its cost is
``Solution.setup_seconds`` (the runner's ``setup_s``), reported by every solve that uses that integrator;
only the solve that built it paid it, which in the runner is the accuracy run, so the timed runs (and
``wall_median``) measure integration alone. The form's key is ``problem.symbolic`` (a pure function, see
:class:`gear_harness.core.Problem`), or for a traced problem its ``rhs`` seen through the harness's
counting wrapper.

Output. ``y_eval`` and ``dense`` come from heyoka's continuous output (the Taylor polynomial of each
step), of the method's own order; when a long run's polynomials would take more than
:data:`DENSE_MAX_BYTES`, ``dense`` is dropped (the grid values are still computed step by step). Events are
not located by the method (no ``events`` trait): the runner finds them on ``dense``.

The integration runs in chunks of :data:`CHUNK_STEPS` steps, so that the harness's time limit (a signal,
which Python handles between chunks) can stop it; the steps taken are those of one uninterrupted run.

Reference: F. Biscani and D. Izzo, "Revisiting high-order Taylor methods for astrodynamics and celestial
mechanics", MNRAS 504 (2021) 2614-2628; heyoka.py, https://github.com/bluescarni/heyoka.py
"""

from __future__ import annotations

import bisect
import inspect
import numbers
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gear_harness.core import Capabilities, Counters, Method, Problem, Request, Solution, Status

INSTALL_HINT = "install it with: pip install 'gear-harness[heyoka]' (it pins heyoka 7.13, the newest with wheels)"
#: compiled integrators kept per method instance (the oldest goes first)
CACHE_SIZE = 8
#: steps per call of heyoka, between which the harness's time limit can act
CHUNK_STEPS = 20_000
#: from this many unknowns on, heyoka compiles in compact mode (slower code, much faster compilation)
COMPACT_MODE_FROM = 16
#: the most unknowns a problem without a symbolic form is traced for (each component becomes its own code)
MAX_TRACED_UNKNOWNS = 200
#: the most memory the Taylor polynomials behind ``dense`` may take (8 bytes × steps × n × (order + 1))
DENSE_MAX_BYTES = 64 * 2**20
#: how closely the expressions must reproduce ``problem.rhs`` at the check points (relative to max |f|)
CHECK_RTOL = 1e-10
CITATION = ("F. Biscani and D. Izzo, Revisiting high-order Taylor methods for astrodynamics and celestial "
            "mechanics, MNRAS 504 (2021) 2614-2628; heyoka.py (https://github.com/bluescarni/heyoka.py)")

try:
    import heyoka as hy
except Exception as exc:  # noqa: BLE001 - any import failure (missing, broken LLVM) means "unavailable"
    hy = None
    _IMPORT_ERROR: Exception | None = exc
else:
    _IMPORT_ERROR = None


class FormError(Exception):
    """The problem's right-hand side could not be turned into heyoka expressions (the message says why)."""


@dataclass
class _Integrator:
    """A compiled heyoka integrator and what it cost to build."""

    ta: Any
    setup_seconds: float


def _variables(n: int) -> list[Any]:
    made = hy.make_vars(*(f"y{i}" for i in range(n)))
    return list(made) if n > 1 else [made]


def _as_expression(value: Any, where: str) -> Any:
    if isinstance(value, hy.expression):
        return value
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return hy.expression(float(value))
    raise FormError(f"{where} gave a {type(value).__name__} ({value!r:.60}), not an expression or a number")


def _expressions(form: Callable[..., Sequence[Any]], args: tuple, n: int, where: str) -> list[Any]:
    try:
        out = form(*args)
    except FormError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever the form does wrong is the message
        raise FormError(f"{where} failed on heyoka expressions: {type(exc).__name__}: {exc}") from exc
    items = list(np.asarray(out, dtype=object).ravel()) if not isinstance(out, (list, tuple)) else list(out)
    if len(items) != n:
        raise FormError(f"{where} returned {len(items)} components for {n} unknowns")
    return [_as_expression(item, where) for item in items]


def _disagreement(expected: np.ndarray, got: np.ndarray) -> float:
    """max |got − expected| relative to max(|expected|, 1e-300)."""
    scale = max(float(np.max(np.abs(expected))), 1e-300)
    return float(np.max(np.abs(got - expected))) / scale


def _check_points(problem: Problem) -> tuple[tuple[float, np.ndarray], ...]:
    """Where the expressions are compared with ``problem.rhs``: (t0, y0), and a point off y0 (y0 may sit where
    a wrong form happens to agree, as sin 0 = 0) a third into the span."""
    y0 = np.array(problem.y0, dtype=float)
    return (problem.t0, y0), (problem.t0 + (problem.t_end - problem.t0) / 3.0, y0 * (1.0 + 1e-3) + 1e-3)


class HeyokaTaylor(Method):
    """heyoka's adaptive Taylor integrator (see the module docstring for forms, tolerance and counters)."""

    def __init__(self) -> None:
        self.name = "heyoka"
        self.capabilities = Capabilities(adaptive=True, compiled_rhs=True)
        self.description = ("heyoka: adaptive Taylor method of order ~ -ln(tol)/2 + 1, LLVM-compiled from the "
                            "problem's symbolic right-hand side (tol = min(rtol, atol))")
        self.citation = CITATION
        self.version = "1"
        self._cache: OrderedDict[tuple, _Integrator] = OrderedDict()

    # -- what it can do ----------------------------------------------------------------------------

    def availability(self) -> str | None:
        if hy is None:
            return f"heyoka is not importable ({type(_IMPORT_ERROR).__name__}: {_IMPORT_ERROR}); {INSTALL_HINT}"
        return None

    def unsupported_reason(self, problem: Problem) -> str | None:
        if problem.symbolic is not None:
            return None
        if problem.switches:
            names = ", ".join(e.name for e in problem.switches)
            return (f"heyoka needs a smooth right-hand side as expressions: problem {problem.name!r} gives no "
                    f"symbolic form and its rhs is not smooth at its switches ({names}); a Taylor step does not "
                    "cross a kink, and this method does not stop at switches")
        if problem.n > MAX_TRACED_UNKNOWNS:
            return (f"heyoka needs the right-hand side as expressions: problem {problem.name!r} gives no symbolic "
                    f"form, and its rhs is not traced for {problem.n} unknowns (at most {MAX_TRACED_UNKNOWNS})")
        return None

    # -- the set-up --------------------------------------------------------------------------------

    def _integrator(self, problem: Problem, tol: float) -> _Integrator:
        """The compiled integrator for ``problem`` at ``tol``, from the cache or built now."""
        form = problem.symbolic if problem.symbolic is not None else inspect.unwrap(problem.rhs)
        key = (form, problem.n, tol)
        found = self._cache.get(key)
        if found is not None:
            self._cache.move_to_end(key)
            return found
        started = time.perf_counter()
        ta = compile_integrator(self._system(problem), problem, tol)
        built = _Integrator(ta=ta, setup_seconds=time.perf_counter() - started)
        self._cache[key] = built
        while len(self._cache) > CACHE_SIZE:
            self._cache.popitem(last=False)
        return built

    def _system(self, problem: Problem) -> list[tuple[Any, Any]]:
        """The ODE system as heyoka's ``[(variable, expression), ...]``, checked against ``problem.rhs``."""
        variables = _variables(problem.n)
        if problem.symbolic is not None:
            exprs = _expressions(problem.symbolic, (hy, hy.time, list(variables)), problem.n,
                                 f"the symbolic form of {problem.name!r}")
            for t, y in _check_points(problem):
                off = _disagreement(np.asarray(problem.rhs(t, y.copy()), dtype=float),
                                    np.asarray(problem.symbolic(np, t, list(y)), dtype=float))
                if not off <= CHECK_RTOL:
                    raise FormError(f"the symbolic form of {problem.name!r} disagrees with its rhs at t={t:g} by "
                                    f"{off:.3g} (relative): the two must be the same function")
            return list(zip(variables, exprs))
        state = np.empty(problem.n, dtype=object)
        state[:] = variables
        exprs = _expressions(problem.rhs, (hy.time, state), problem.n,
                             f"problem {problem.name!r} gives no symbolic form, and tracing its rhs")
        compiled = hy.cfunc(exprs, variables)
        for t, y in _check_points(problem):
            off = _disagreement(np.asarray(problem.rhs(t, y.copy()), dtype=float),
                                np.array(compiled(y, time=t), dtype=float))
            if not off <= CHECK_RTOL:
                raise FormError(f"problem {problem.name!r} gives no symbolic form, and its rhs traced with heyoka "
                                f"expressions disagrees with the rhs at t={t:g} by {off:.3g} (relative): it "
                                "branches on its arguments; give the problem a symbolic form")
        return list(zip(variables, exprs))

    # -- the solve ---------------------------------------------------------------------------------

    def solve(self, problem: Problem, request: Request) -> Solution:
        tol = float(request.rtol)
        if request.atol is not None and np.size(request.atol):
            atol = float(np.min(request.atol))
            if atol > 0.0:
                tol = min(tol, atol)
        if not (0.0 < tol < 1.0):
            return Solution.failure(Status.FAILED, f"heyoka needs 0 < min(rtol, atol) < 1 (its tolerance), "
                                                   f"got {tol!r}")
        try:
            built = self._integrator(problem, tol)
        except FormError as exc:
            return Solution.failure(Status.FAILED, str(exc))
        ta = built.ta
        ta.time = problem.t0
        ta.state[:] = problem.y0
        run = _propagate(ta, problem, request)
        counters = Counters(nsteps=run.nsteps, nreject=0)
        status, message = run.status, run.message
        y_final = np.array(ta.state, dtype=float)
        if status is Status.OK and not np.all(np.isfinite(y_final)):
            status, message = Status.DIVERGED, "non-finite state"
        return Solution(status=status, message=message, t_final=float(ta.time), y_final=y_final,
                        y_eval=run.y_eval, counters=counters, dense=run.dense, setup_seconds=built.setup_seconds)


def compile_integrator(system: list[tuple[Any, Any]], problem: Problem, tol: float) -> Any:
    """heyoka's ``taylor_adaptive`` for ``system`` at ``tol`` (the JIT compilation; tests count the calls)."""
    return hy.taylor_adaptive(system, np.array(problem.y0, dtype=float), time=problem.t0, tol=tol,
                              compact_mode=problem.n >= COMPACT_MODE_FROM)


@dataclass
class _Run:
    status: Status
    message: str
    nsteps: int
    y_eval: np.ndarray | None
    dense: Callable[[float], np.ndarray] | None


class _PiecewiseDense:
    """``dense(t)`` from heyoka's continuous outputs, one per chunk, each valid on its ``bounds``."""

    def __init__(self, pieces: list[Any]) -> None:
        self._pieces = pieces
        self._starts = [float(p.bounds[0]) for p in pieces]

    def __call__(self, t: float) -> np.ndarray:
        k = max(0, bisect.bisect_right(self._starts, float(t)) - 1)
        return np.array(self._pieces[k](float(t)), dtype=float)


def _propagate(ta: Any, problem: Problem, request: Request) -> _Run:
    """Integrate from the integrator's current (t0, y0) to t_end in chunks; the grid values from each
    chunk's continuous output."""
    want_grid = request.t_eval is not None
    t_eval = np.asarray(request.t_eval, dtype=float) if want_grid else None
    y_eval = np.full((t_eval.size, problem.n), np.nan) if want_grid else None
    if want_grid:
        at_start = t_eval == problem.t0
        y_eval[at_start] = problem.y0
    pieces: list[Any] | None = [] if want_grid else None
    stored = 0
    per_step = 8 * problem.n * (ta.order + 1)
    nsteps = 0
    outcomes = hy.taylor_outcome
    while True:
        budget = min(CHUNK_STEPS, request.max_steps - nsteps)
        outcome, _min_h, _max_h, taken, c_output, _cb = ta.propagate_until(
            problem.t_end, max_steps=max(1, budget), c_output=want_grid)
        nsteps += int(taken)
        if want_grid and c_output is not None and int(taken) > 0:
            lo, hi = (float(b) for b in c_output.bounds)
            inside = (t_eval >= lo) & (t_eval <= hi) & np.isnan(y_eval[:, 0])
            if np.any(inside):
                y_eval[inside] = np.array(c_output(t_eval[inside]), dtype=float).reshape(-1, problem.n)
            if pieces is not None:
                stored += int(taken) * per_step
                pieces = pieces + [c_output] if stored <= DENSE_MAX_BYTES else None
        if outcome == outcomes.time_limit:
            return _Run(Status.OK, "", nsteps, y_eval, _PiecewiseDense(pieces) if pieces else None)
        if outcome == outcomes.step_limit and nsteps < request.max_steps:
            continue
        if outcome == outcomes.step_limit:
            message = f"step limit of {request.max_steps} steps reached at t={float(ta.time):.6g}"
            return _Run(Status.FAILED, message, nsteps, y_eval, None)
        if outcome == outcomes.err_nf_state:
            return _Run(Status.DIVERGED, f"heyoka: non-finite state at t={float(ta.time):.6g} (err_nf_state)",
                        nsteps, y_eval, None)
        return _Run(Status.FAILED, f"heyoka stopped with outcome {outcome!r} at t={float(ta.time):.6g}",
                    nsteps, y_eval, None)


heyoka = HeyokaTaylor()

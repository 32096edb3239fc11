"""Step-size and order traces of the handwritten Gear: h and q along a solution, step by step.

Wang & Wen (2006, sec. 5) write that "GEAR method is an auto-adaptive algorithm which can select step size
automatically and change orders". :func:`step_trace` shows it: it builds the ``gear`` method's
:class:`scipy.integrate.OdeSolver` (``GearBDF`` of :mod:`gear_harness.methods.gear`) exactly as the
registered method's adapter does (:meth:`~gear_harness.methods.adapters.OdeSolverMethod.solver_options`:
rtol, atol and the problem's analytic ``jac``), calls ``step()`` while its status is ``"running"``, as the
adapter does, and records after each accepted step

- ``t``: the time reached (t_n);
- ``h``: the step just taken, t_n − t_{n−1} (``solver.t − solver.t_old``; the last step may be cut short to
  end on t_end);
- ``q``: the order of the BDF formula of that step (``solver.order`` after ``step()``: GearBDF changes the
  order only at the start of a step, in its ``_adjust`` phase).

``nsteps`` is the number of accepted steps recorded, the adapter's count (for GearBDF equal to its own
``nsteps``). Rejected attempts are not in the trace (``nreject`` counts them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import write_atomic
from ..core import Problem, Request
from ..figures import closing, save_png
from ..registry import get_method, get_problem
from ..styles import method_style
from ..text import one_line

#: the rtol of the traces: the middle of the range the harness's runs cover
DEFAULT_RTOL = 1e-6
DEFAULT_METHOD = "gear"
#: the problems of the figure: the paper's gear pair and the stiff Robertson problem, whose steps grow from
#: 1e-14 to 1e9 over t in [0, 1e11]
DEFAULT_PROBLEMS = ("gear-pair", "rober")
#: a time axis is logarithmic when at least LOG_TIME_SHARE of the steps end more than LOG_TIME_RATIO times
#: closer to t0 than t_end is (the steps crowd into the first decades, as on rober); the gear pair's start-up
#: steps are a few dozen of thousands, so its axis is linear
LOG_TIME_RATIO = 1e3
LOG_TIME_SHARE = 0.1
#: step limit of a trace (as ``Request.max_steps``)
MAX_STEPS = 1_000_000


@dataclass(frozen=True, eq=False)
class StepTrace:
    """The accepted steps of one solve: ``t`` (t_n), ``h`` (t_n − t_{n−1}) and ``q`` (the order used),
    one entry per accepted step, in order.

    ``problem``/``params``: what was solved; ``t_span``; ``method``/``rtol``/``atol``; ``nsteps`` (the
    accepted steps, ``len(t)``), ``nreject`` (rejected attempts, from the solver), ``status``
    (``"ok"``/``"failed"``) and ``message``; ``marks``: named times worth a line in a figure (the end of
    the gear pair's settling).
    """

    problem: str
    params: Mapping[str, object]
    t_span: tuple[float, float]
    method: str
    rtol: float
    atol: float | np.ndarray
    t: np.ndarray
    h: np.ndarray
    q: np.ndarray
    nsteps: int
    nreject: int | None
    status: str
    message: str
    marks: Mapping[str, float]

    @property
    def h_min(self) -> float:
        return float(np.min(self.h)) if self.nsteps else math.nan

    @property
    def h_max(self) -> float:
        return float(np.max(self.h)) if self.nsteps else math.nan

    @property
    def orders(self) -> tuple[int, ...]:
        """The distinct orders used, ascending."""
        return tuple(int(q) for q in np.unique(self.q))

    @property
    def order_fractions(self) -> dict[int, float]:
        """The fraction of the accepted steps taken at each order used."""
        values, counts = np.unique(self.q, return_counts=True)
        return {int(q): float(c) / self.nsteps for q, c in zip(values, counts, strict=True)}

    @property
    def order_changes(self) -> int:
        """How many times q differs from the previous step's q."""
        return int(np.count_nonzero(np.diff(self.q)))

    @property
    def log_time(self) -> bool:
        """Whether the steps crowd into the first decades of the span (:data:`LOG_TIME_SHARE` of them within
        1 / :data:`LOG_TIME_RATIO` of it, from t0 = 0): then their times are drawn on a log axis."""
        t0, t_end = self.t_span
        if t0 != 0 or t_end <= 0 or not self.nsteps:
            return False
        return bool(np.mean(self.t < t_end / LOG_TIME_RATIO) >= LOG_TIME_SHARE)

    def summary(self) -> dict[str, object]:
        """The trace's numbers as a flat dict (for a report's table)."""
        return {
            "problem": self.problem, "method": self.method, "rtol": self.rtol, "status": self.status,
            "nsteps": self.nsteps, "nreject": self.nreject, "h_min": self.h_min, "h_max": self.h_max,
            "h_ratio": self.h_max / self.h_min if self.nsteps else math.nan, "orders": self.orders,
            "order_fractions": self.order_fractions, "order_changes": self.order_changes,
        }


def step_trace(problem: Problem | str, *, rtol: float = DEFAULT_RTOL, method: str = DEFAULT_METHOD,
               atol: float | np.ndarray | None = None, max_steps: int = MAX_STEPS) -> StepTrace:
    """The trace of ``method`` (an :class:`~gear_harness.methods.adapters.OdeSolverMethod` whose solver has
    ``order``; ``gear`` by default) on ``problem`` (a Problem or a registry spec such as ``"rober"`` or
    ``"gear-pair:backlash=exact"``) at ``rtol`` and ``atol`` (default ``problem.atol_for(rtol)``).

    ``TypeError`` for a method that is not built on an OdeSolver with an ``order``; ``ValueError`` when the
    solver cannot be set up. A solver that fails or reaches ``max_steps`` gives a trace with status
    ``failed`` and the steps up to there.
    """
    if isinstance(problem, str):
        problem = get_problem(problem)
    solver_method = get_method(method)
    solver_class = getattr(solver_method, "solver_class", None)
    if solver_class is None or not hasattr(solver_method, "solver_options"):
        raise TypeError(f"method {method!r} is not built on a scipy OdeSolver (an OdeSolverMethod): it cannot be "
                        "traced step by step")
    atol = problem.atol_for(rtol) if atol is None else atol
    options = solver_method.solver_options(problem, Request(rtol=rtol, atol=atol))
    solver = solver_class(problem.rhs, problem.t0, np.array(problem.y0), problem.t_end, **options)
    if not hasattr(solver, "order"):
        raise TypeError(f"method {method!r}: {solver_class.__name__} has no attribute 'order' to trace")
    ts: list[float] = []
    hs: list[float] = []
    qs: list[int] = []
    status, message = "ok", ""
    while solver.status == "running":
        if len(ts) >= max_steps:
            status, message = "failed", f"step limit reached: max_steps={max_steps} at t={solver.t:.8g}"
            break
        failure = solver.step()
        if solver.status == "failed":
            status, message = "failed", failure or f"{solver_class.__name__} failed"
            break
        ts.append(float(solver.t))
        hs.append(float(solver.t - solver.t_old))
        qs.append(int(solver.order))
    settle = getattr(problem, "settle_time", 0.0)
    return StepTrace(
        problem=problem.name,
        params=dict(problem.params),
        t_span=(float(problem.t0), float(problem.t_end)),
        method=method,
        rtol=float(rtol),
        atol=atol,
        t=np.array(ts),
        h=np.array(hs),
        q=np.array(qs, dtype=int),
        nsteps=len(ts),
        nreject=getattr(solver, "nreject", None),
        status=status,
        message=message,
        marks={"end of settling": float(settle)} if settle > 0 else {},
    )


def step_traces(problems: Sequence[Problem | str] = DEFAULT_PROBLEMS, **options) -> list[StepTrace]:
    """:func:`step_trace` of each of ``problems`` with the same ``options``."""
    return [step_trace(problem, **options) for problem in problems]


#: inches of one trace's column and of the figure's height
COLUMN_WIDTH, FIGURE_HEIGHT = 5.0, 5.6


def time_label(trace: StepTrace) -> str:
    """The time axis's label: the gear pair's τ is dimensionless, the others' t in the problem's own unit."""
    if trace.problem == "gear-pair":
        return "τ = ω_n t (dimensionless; one mesh period is 2π/Ω)"
    return f"t ({trace.problem}'s time unit)"


def step_trace_figure(traces: Sequence[StepTrace], target: Path | str) -> Path:
    """Write the PNG of ``traces`` (one column each: h on a log axis above, q below) to ``target`` and return
    its path. The time axis is logarithmic when the steps crowd into the first decades of the span
    (:attr:`StepTrace.log_time`), linear otherwise. ``ValueError`` for no traces or a trace without steps.
    Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traces = list(traces)
    if not traces:
        raise ValueError("step_trace_figure needs at least one StepTrace; got none")
    if any(not isinstance(trace, StepTrace) for trace in traces):
        raise TypeError("step_trace_figure takes StepTrace objects (from step_trace)")
    empty = [trace.problem for trace in traces if trace.nsteps == 0]
    if empty:
        raise ValueError(f"no accepted steps to draw in the trace of {', '.join(empty)}")
    fig, axes = plt.subplots(2, len(traces), figsize=(COLUMN_WIDTH * len(traces), FIGURE_HEIGHT), sharex="col",
                             squeeze=False, layout="constrained", height_ratios=(3, 2))
    with closing(fig):
        for column, trace in enumerate(traces):
            top, bottom = axes[0][column], axes[1][column]
            style = {"color": method_style(trace.method)["color"], "linewidth": 0.9}
            top.plot(trace.t, trace.h, marker=".", markersize=1.5, **style)
            top.set_yscale("log")
            bottom.step(trace.t, trace.q, where="pre", **style)
            bottom.set_yticks(range(1, max(5, int(trace.q.max())) + 1))
            bottom.set_ylim(0.5, max(5, int(trace.q.max())) + 0.5)
            if trace.log_time:
                bottom.set_xscale("log")
            top.set_ylabel("step size h = t_n − t_(n−1)")
            bottom.set_ylabel("order q")
            bottom.set_xlabel(time_label(trace))
            fractions = ", ".join(f"q={q}: {share:.1%}" for q, share in trace.order_fractions.items())
            top.set_title(one_line(f"{trace.problem}: {trace.nsteps} steps, h from {trace.h_min:.2g} to "
                                   f"{trace.h_max:.2g}")
                          + "\n" + one_line(f"{trace.order_changes} order changes; {fractions}"), fontsize=8)
            for name, when in trace.marks.items():
                for ax in (top, bottom):
                    ax.axvline(when, color="0.45", linestyle="--", linewidth=0.8)
                top.annotate(name, (when, 0.0), xycoords=("data", "axes fraction"), xytext=(-3, 3),
                             textcoords="offset points", ha="right", va="bottom", fontsize=7, color="0.35")
            for ax in (top, bottom):
                ax.grid(True, which="major", alpha=0.35)
        methods = sorted({f"{trace.method} at rtol {trace.rtol:g}" for trace in traces})
        fig.suptitle(one_line(f"Step size and order chosen automatically by {', '.join(methods)}: "
                              "one point per accepted step"), fontsize=9)
        return write_atomic(target, lambda temporary: save_png(fig, temporary))


__all__ = ["DEFAULT_PROBLEMS", "DEFAULT_RTOL", "StepTrace", "step_trace", "step_trace_figure", "step_traces",
           "time_label"]

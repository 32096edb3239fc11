"""gear-harness: compare ODE solvers side by side on error, work and runtime.

The Python API::

    import gear_harness
    frame = gear_harness.run(problems=["pendulum"], methods=["cvode-bdf", "rk4"], rtol=[1e-6, 1e-8], h=[1e-3])
    gear_harness.write_report(name="pendulum")        # results/pendulum/report.md
    rows = gear_harness.load(problems=["pendulum"])   # the stored rows, read-only

Methods and problems are plugins (see :mod:`gear_harness.registry`); their contracts are in :mod:`gear_harness.core`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .core import (
    Capabilities,
    Counters,
    Event,
    ExactReference,
    Method,
    Parameter,
    Problem,
    ProblemFactory,
    PublishedReference,
    QuantityOfInterest,
    Request,
    SecondOrderForm,
    Setting,
    Solution,
    Status,
)
from .export import load
from .registry import get_method, get_problem, register_method, register_problem

__all__ = [
    "Capabilities", "Counters", "Event", "ExactReference", "Method", "Parameter", "Problem", "ProblemFactory",
    "PublishedReference", "QuantityOfInterest", "Request", "SecondOrderForm", "Setting", "Solution", "Status",
    "get_method", "get_problem", "list_methods", "list_problems", "load", "register_method", "register_problem",
    "run", "write_report",
]


def list_methods() -> list[str]:
    """The names of all registered methods (available or not), sorted."""
    from .registry import methods

    return sorted(methods())


def list_problems() -> list[str]:
    """The names of all registered problem families, sorted."""
    from .registry import problems

    return sorted(problems())


def run(
    problems: Sequence[str],
    methods: Sequence[str],
    rtol: Sequence[float] = (1e-4, 1e-6, 1e-8, 1e-10),
    h: Sequence[float] = (1e-2, 1e-3),
    atol: float | None = None,
    repeats: int = 5,
    time_budget: float = 2.0,
    time_limit: float = 120.0,
    jobs: int = 1,
    db: str | None = None,
    force: bool = False,
    progress: bool = False,
    **options: Any,
):
    """Run problems × methods × settings and return the tidy results DataFrame (one row per cell).

    ``problems`` are names or specs with parameters (``"gear-pair:backlash=poly7"``); ``rtol`` is the
    tolerance axis of adaptive methods and ``h`` the step axis of fixed-step ones; ``atol=None`` takes
    each problem's suggestion. Results go to the SQLite store ``db`` (default
    ``results/harness.sqlite``); finished cells are not run again unless ``force``. The frame's
    ``attrs`` say what the run did: ``"ran"``, ``"skipped"`` (already stored), ``"held"`` (by another run),
    lists of cell keys.
    """
    from .runner import Matrix, RunOptions, run_matrix
    from .validate import check_settings

    check_settings(rtol, h, atol, repeats)
    matrix = Matrix(problems=list(problems), methods=list(methods), rtols=list(rtol), steps=list(h), atol=atol)
    run_options = RunOptions(repeats=repeats, time_budget=time_budget, time_limit=time_limit, **options)
    return run_matrix(matrix, db=db, options=run_options, jobs=jobs, force=force, progress=progress)


def write_report(name: str, db: str | None = None, **kwargs: Any):
    """Write ``results/<name>/report.md`` (with its figures) from the store; returns the path.
    (The module :mod:`gear_harness.report` does the work; this is its entry point in the package.)"""
    from .report import write_report as write

    return write(name, db=db, **kwargs)

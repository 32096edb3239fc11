"""gear-harness: compare ODE solvers side by side on error, work and runtime.

The Python API::

    import gear_harness
    frame = gear_harness.run(problems=["pendulum"], methods=["cvode-bdf", "rk4"], rtol=[1e-6, 1e-8], h=[1e-3])
    gear_harness.write_report(name="pendulum")        # results/pendulum/report.md
    gear_harness.reproduce_study("wang-wen-2006")     # what `make reproduce` does: results/wang-wen-2006/report.md
    rows = gear_harness.load(problems=["pendulum"])   # the stored rows, read-only

Methods and problems are plugins (see :mod:`gear_harness.registry`); their contracts are in :mod:`gear_harness.core`.
The bases a plugin method builds on are here too (imported on first use): :class:`FixedStepMethod` (the author
writes one step), :class:`AdaptiveMethod` (one step and its error estimate) and :class:`OdeSolverMethod` (any
``scipy.integrate.OdeSolver`` subclass, in one line), and :func:`restarted_solve` / :class:`RestartedMethod`
(:mod:`gear_harness.switching`: a method with the ``terminal_events`` trait restarted at a problem's switches).
Importing the package registers ``"<name>+restart"`` with the registry (:func:`gear_harness.registry.register_variant`).
"""

from __future__ import annotations

import os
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
from .registry import Variant, get_method, get_problem, register_method, register_problem, register_variant
from .studies.sweep_store import load_sweep_points
from .switching import RESTART_SUFFIX, RestartedMethod, not_restartable

#: ``"<name>+restart"``: a method with the ``terminal_events`` trait restarted at the switches of each problem
#: (:mod:`gear_harness.switching`), made by the registry on first use (:func:`gear_harness.registry.get_method`)
register_variant(Variant(RESTART_SUFFIX, RestartedMethod, trait="terminal_events", refusal=not_restartable,
                         does="restart at the switches"))

__all__ = [
    "Capabilities", "Counters", "Event", "ExactReference", "Method", "Parameter", "Problem", "ProblemFactory",
    "PublishedReference", "QuantityOfInterest", "Request", "SecondOrderForm", "Setting", "Solution", "Status",
    "get_method", "get_problem", "list_methods", "list_problems", "load", "register_method", "register_problem",
    "run", "write_report", "reproduce_study", "FixedStepMethod", "AdaptiveMethod", "OdeSolverMethod",
    "restarted_solve", "RestartedMethod", "load_sweep_points",
]

#: the plugin bases, imported on first use (``gear_harness.OdeSolverMethod``): importing the package stays light
_LAZY = {
    "FixedStepMethod": "gear_harness.methods.fixed_step",
    "AdaptiveMethod": "gear_harness.methods.adaptive",
    "OdeSolverMethod": "gear_harness.methods.adapters",
    "restarted_solve": "gear_harness.switching",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'gear_harness' has no attribute {name!r}")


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


def write_report(
    name: str = "latest",
    *,
    problems: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    db: str | None = None,
    title: str | None = None,
    error: str | None = None,
    cost: Sequence[str] | None = None,
    targets: Sequence[float] | None = None,
    replace: bool = False,
    results_dir: str | os.PathLike = "results",
):
    """Write ``<results_dir>/<name>/report.md`` (with its figures and ``report.json``) from the store, as
    ``gear-harness report`` does with the same options; returns the path of report.md.

    ``problems``/``methods``: the rows used (names or specs; methods by name). When neither is given and
    ``results/<name>/report.json`` records a query, that query is made again (its problems and methods,
    and its title, error, cost and targets where these are not given); with no ``report.json``, every
    stored row is used. ``db``: the results database (default ``results/harness.sqlite``). ``title``:
    the report's title (default ``"gear-harness report: <name>"``). ``error``: the error column of the
    work-precision diagrams, the cost-to-accuracy and the order tables (err_final, err_traj, or a
    ``<qoi>_abs_err``/``<qoi>_pct_err``; default err_traj where a problem has it, else err_final).
    ``cost``: the cost columns of the diagrams and the cost-to-accuracy table, the first ranks it
    (wall_median, nfev, nsteps, njev, nlu; default wall_median, nfev). ``targets``: the error targets of
    that table (default 1e-3, 1e-6, 1e-9, those inside each problem's measured errors).
    ``replace``: replace a report of another query in the folder (default: ``ValueError``).
    ``results_dir``: the folder the report folder is made in (default ``results``). The studies' sections
    are added where they apply (:data:`gear_harness.studies.table1.REPORT_SECTIONS`: the paper's Table 1
    beside the pendulum's rows), as ``gear-harness report`` adds them.

    ``ValueError`` (:class:`gear_harness.report.ReportOptionError` for a column or target not allowed,
    naming the allowed ones) when the report cannot be made; the store is only read."""
    from .report import write_report as write
    from .studies.table1 import REPORT_SECTIONS

    return write(name, db=db, problems=problems, methods=methods, title=title, replace=replace, error=error,
                 cost=cost, targets=targets, results_dir=results_dir, sections=REPORT_SECTIONS)


def reproduce_study(study: str = "wang-wen-2006", *, db: str | None = None, jobs: int = 1, force: bool = False,
                    results_dir: str | os.PathLike = "results"):
    """Run a study's stages (finished cells are kept unless ``force``) and write
    ``<results_dir>/<study>/report.md``, as ``gear-harness reproduce STUDY`` does; returns its path.
    ``ValueError`` for an unknown study (naming the known ones). See :mod:`gear_harness.studies.reproduce`."""
    from .studies import catalog, reproduce

    chosen = catalog.get_study(study)
    reproduce.run_study(chosen, db=db, jobs=jobs, force=force)
    return reproduce.write_study_report(chosen, db=db, results_dir=results_dir)

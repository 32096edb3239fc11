"""What every command of the command line shares: the exit codes, the one-line error, :class:`BadInput`, the
argparse readers of numbers and lists, and the checks of names and values made before anything runs.

Numbers are read as ASCII literals (:mod:`gear_harness.validate`); their ranges are checked here, by the command
that takes them, so that each message names the option, its value and what is allowed.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .. import registry
from ..registry import UnknownNameError
from ..text import clean_text
from ..validate import number_text, parse_float

PROG = "gear-harness"
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

#: the most cells run at once, per CPU: more only makes them compete for the CPUs (and memory)
JOBS_PER_CPU = 4
#: the largest ``--memory-limit`` in GiB (1 PiB): any machine's memory, and a value RLIMIT_AS can hold
MAX_MEMORY_GIB = 2**20
#: seconds a built-in or run-time registered problem may take to build for :func:`check_steps` without a time limit
DEFAULT_CHECK_LIMIT = 120.0
#: the shortest ``--time-limit`` in seconds: the smallest problems take about a millisecond to solve
MIN_TIME_LIMIT = 1e-3


class BadInput(Exception):
    """Input the user can fix; printed without a traceback, exit code 2."""


def one_line(text: str) -> str:
    """``text`` printable as one line: clean (:func:`gear_harness.text.clean_text`), line breaks escaped."""
    text = clean_text(str(text))
    for char, shown in (("\n", "\\n"), ("\t", " "), ("\u2028", "\\u2028"), ("\u2029", "\\u2029")):
        text = text.replace(char, shown)
    return text


def error(message: str, code: int) -> int:
    """Print ``gear-harness: error: <message>`` (one line) on stderr and return ``code``."""
    print(f"{PROG}: error: {one_line(message)}", file=sys.stderr)
    return code


# ---------------------------------------------------------------------------------------------
# Options: numbers read as ASCII literals (the ranges are checked by the command)
# ---------------------------------------------------------------------------------------------


def number(name: str, parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse ``type`` reading option ``name`` with ``parse``; its error names the value and what is allowed."""

    def convert(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{name}={text!r} {exc}") from None

    convert.__name__ = name
    return convert


def numbers(name: str) -> Callable[[str], list[float]]:
    """An argparse ``type`` reading a comma-separated list of numbers (``--rtol``, ``--h``)."""

    def convert(text: str) -> list[float]:
        values = []
        for item in text.split(","):
            try:
                values.append(any_float(item))
            except ValueError as exc:
                where = f" in {text!r}" if item != text else ""
                raise argparse.ArgumentTypeError(f"{name}={item!r}{where} {exc}, separated by commas") from None
        return values

    convert.__name__ = name
    return convert


def names(name: str) -> Callable[[str], list[str]]:
    """An argparse ``type`` reading a comma-separated list of names (``--cost``); the report checks them."""

    def convert(text: str) -> list[str]:
        return [item.strip() for item in text.split(",")]

    convert.__name__ = name
    return convert


def any_float(text: str) -> float:
    """An ASCII float literal; ``nan`` and ``inf`` are read too, for the range checks to name them."""
    return parse_float(text, finite=False)


# ---------------------------------------------------------------------------------------------
# Checks: BadInput naming the value and what is allowed
# ---------------------------------------------------------------------------------------------


def check_spec(spec: str) -> None:
    """The problem name and its parameters are valid; the problem is not built (a factory that raises while
    building valid parameters costs its own rows, not the run). ``RuntimeError`` for an unavailable plugin."""
    try:
        name, params = registry.parse_spec(spec)
        registry.available_problem_factory(name).values(**params)
    except (UnknownNameError, ValueError, TypeError) as exc:
        raise BadInput(str(exc)) from None


def check_names(problems: Sequence[str], methods: Sequence[str]) -> None:
    """Every problem spec (:func:`check_spec`) and every method name is known; an unknown one is bad input,
    with the closest names."""
    for spec in problems:
        check_spec(spec)
    for name in methods:
        try:
            registry.get_method(name)
        except UnknownNameError as exc:
            raise BadInput(str(exc)) from None


def _bound_text(value: float, *, up: bool) -> str:
    """A short text of ``value`` rounded up (``up``) or down, so that the number typed back stays in range."""
    for digits in (4, 6, 10):
        text = number_text(float(f"{value:.{digits}g}"))
        if (float(text) >= value) if up else (float(text) <= value):
            return text
    return repr(value)


def check_steps(problems: Sequence[str], steps: Sequence[float], max_steps: int | None,
                fixed_step: Sequence[str], time_limit: float | None = None, memory_limit: int = 0) -> None:
    """Each step h fits each problem's span: h ≤ span, and at most ``max_steps`` steps (what a solve may take;
    ``None``: not checked, the runner's rows say so). ``fixed_step``: the methods that take the steps, named
    in the message.

    The problems are built by :func:`gear_harness.options.build_problem` (a plugin's factory judged in a sandboxed
    child first, under ``time_limit`` seconds and ``memory_limit`` bytes): one that cannot be built is not checked
    (the cells' rows say why). Without ``time_limit`` a plugin's problem is not built here at all (its cells' rows
    say when a step does not fit): only the run knows how long a factory may take."""
    from ..options import BuildFailure, build_problem

    for spec in problems:
        try:
            name, params = registry.parse_spec(spec)
            if time_limit is None and registry.from_plugin("problem", name):
                continue
        except Exception:  # noqa: BLE001 - a bad spec is check_spec's to refuse
            continue
        problem = build_problem(name, params, time_limit=time_limit or DEFAULT_CHECK_LIMIT, memory_limit=memory_limit)
        if isinstance(problem, BuildFailure):  # valid parameters whose build fails: the cells' rows say why
            continue
        span = problem.t_end - problem.t0
        from ..runner import RunOptions

        least = _bound_text(span / (max_steps or RunOptions.max_steps), up=True)
        allowed = (f"allowed: {least} ≤ h ≤ {_bound_text(span, up=False)} "
                   f"(at most max_steps={max_steps or RunOptions.max_steps} steps), or leave out the fixed-step "
                   f"methods ({', '.join(fixed_step)})")
        for h in steps:
            if h > span:
                raise BadInput(f"h={h!r} is longer than the span {span:g} of problem {spec!r}; {allowed}")
            count = span / h
            if max_steps is not None and count > max_steps:
                count_text = f"{count:.3g}" if math.isfinite(count) else "more than 1e308"
                raise BadInput(f"h={h!r} would take {count_text} steps over the span {span:g} of problem {spec!r}, "
                               f"more than a solve may take; {allowed}")


def memory_limit_bytes(gib: float | None) -> int | None:
    """``--memory-limit`` (GiB) as RunOptions' ``memory_limit`` in bytes (``None``: the default share)."""
    from ..runner import MIN_MEMORY_LIMIT

    if gib is None:
        return None
    least = MIN_MEMORY_LIMIT / 2**30
    if not (math.isfinite(gib) and (gib == 0 or least <= gib <= MAX_MEMORY_GIB)):
        raise BadInput(f"memory-limit={gib!r} is not allowed: give 0 (no limit) or GiB of address space per cell "
                       f"with {number_text(least)} ≤ memory-limit ≤ {MAX_MEMORY_GIB}")
    return int(gib * 2**30)


def check_jobs(jobs: int) -> None:
    """``--jobs`` from 1 to :data:`JOBS_PER_CPU` × the CPUs of this machine."""
    cpus = os.cpu_count() or 1
    most = JOBS_PER_CPU * cpus
    if not (1 <= jobs <= most):
        raise BadInput(f"jobs={jobs!r} is not allowed; allowed: 1 ≤ jobs ≤ {most} ({JOBS_PER_CPU} × the {cpus} "
                       "CPUs of this machine)")


def check_executor(args: argparse.Namespace) -> None:
    """``--scheduler`` only with ``--executor dask``, as an address without blanks."""
    if args.scheduler is None:
        return
    if args.executor != "dask":
        raise BadInput(f"scheduler={args.scheduler!r} needs --executor dask (executor={args.executor!r}); allowed: "
                       "--scheduler ADDRESS only with --executor dask")
    if not args.scheduler.strip() or any(char.isspace() for char in args.scheduler):
        raise BadInput(f"scheduler={args.scheduler!r} is not an address; allowed: a Dask scheduler's address such "
                       "as tcp://host:8786")


def check_db(db: str | None) -> None:
    """``--db``, when given, is the path of a file (not empty, not a folder)."""
    if db is None:
        return
    if not db.strip():
        raise BadInput(f"db={db!r} is empty: give the path of a results database file")
    if Path(db).is_dir():
        raise BadInput(f"db={db!r} is a folder: give the path of a results database file")

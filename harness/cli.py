"""The command line: ``gear-harness list|run|report|reproduce|export`` (also ``python -m gear_harness``).

Exit codes: 0 success; 1 a run or report could not be made (an empty store, a store the environment keeps
from being used, an unavailable problem) or an internal error; 2 bad input (an unknown name, with the closest
names suggested, or an invalid number or option, named in the message with what is allowed); 130 interrupted.
Every error is one line on stderr, ``gear-harness: error: …``; ``--debug`` shows the traceback of an
unexpected error instead.

Numbers are read as ASCII literals (:mod:`gear_harness.validate`): ``1_0e-5``, ``١e-4`` or ``１`` are refused.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import registry
from .registry import Unavailable, UnknownNameError
from .store import StoreError
from .text import clean_text
from .validate import number_text, parse_float, parse_int

PROG = "gear-harness"
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

#: the paper's comparison (Wang & Wen 2006, Table 1): the pendulum, every built-in method, tolerances and steps
#: the study `reproduce` runs when none is named
DEFAULT_STUDY = "wang-wen-2006"
#: the steps of fixed-step methods when ``--h`` is not given
DEFAULT_STEPS = (1e-2, 1e-3)
#: the most cells run at once, per CPU: more only makes them compete for the CPUs (and memory)
JOBS_PER_CPU = 4
#: the largest ``--memory-limit`` in GiB (1 PiB): any machine's memory, and a value RLIMIT_AS can hold
MAX_MEMORY_GIB = 2**20
#: the shortest ``--time-limit`` in seconds: the smallest problems take about a millisecond to solve
MIN_TIME_LIMIT = 1e-3
#: seconds between two progress lines on stderr when it is not a terminal (a terminal gets a progress bar)
PROGRESS_INTERVAL = 10.0


class BadInput(Exception):
    """Input the user can fix; printed without a traceback, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are :class:`BadInput` (one line, exit code 2, no usage block) instead of
    a ``SystemExit`` printed by argparse, so that :func:`main` returns the exit code in-process too."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise BadInput(f"{message} (see `{self.prog} --help`)")


def _one_line(text: str) -> str:
    """``text`` printable as one line: clean (:func:`gear_harness.text.clean_text`), line breaks escaped."""
    text = clean_text(str(text))
    for char, shown in (("\n", "\\n"), ("\t", " "), ("\u2028", "\\u2028"), ("\u2029", "\\u2029")):
        text = text.replace(char, shown)
    return text


def _error(message: str, code: int) -> int:
    print(f"{PROG}: error: {_one_line(message)}", file=sys.stderr)
    return code


# ---------------------------------------------------------------------------------------------
# Options: numbers read as ASCII literals (the ranges are checked by the command)
# ---------------------------------------------------------------------------------------------


def _number(name: str, parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse ``type`` reading option ``name`` with ``parse``; its error names the value and what is allowed."""

    def convert(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{name}={text!r} {exc}") from None

    convert.__name__ = name
    return convert


def _numbers(name: str) -> Callable[[str], list[float]]:
    """An argparse ``type`` reading a comma-separated list of numbers (``--rtol``, ``--h``)."""

    def convert(text: str) -> list[float]:
        values = []
        for item in text.split(","):
            try:
                values.append(_any_float(item))
            except ValueError as exc:
                where = f" in {text!r}" if item != text else ""
                raise argparse.ArgumentTypeError(f"{name}={item!r}{where} {exc}, separated by commas") from None
        return values

    convert.__name__ = name
    return convert


def _names(name: str) -> Callable[[str], list[str]]:
    """An argparse ``type`` reading a comma-separated list of names (``--cost``); the report checks them."""

    def convert(text: str) -> list[str]:
        return [item.strip() for item in text.split(",")]

    convert.__name__ = name
    return convert


def _any_float(text: str) -> float:
    """An ASCII float literal; ``nan`` and ``inf`` are read too, for the range checks to name them."""
    return parse_float(text, finite=False)


# ---------------------------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------------------------


def _list(args: argparse.Namespace) -> int:
    if args.what == "methods":
        rows = []
        for name, method in sorted(registry.methods().items()):
            if isinstance(method, Unavailable):
                rows.append((name, "unavailable", "", method.reason))
                continue
            reason = method.availability()
            traits = ", ".join(
                f"{k}={v}" if not isinstance(v, bool) else k for k, v in method.capabilities.as_dict().items() if v
            )
            rows.append((name, "unavailable" if reason else "available", traits, reason or method.description))
        _print_table(("method", "status", "capabilities", "description"), rows)
    else:
        blocks = []
        for name, factory in sorted(registry.problems().items()):
            if isinstance(factory, Unavailable):
                blocks.append((f"{name}: unavailable", [factory.reason]))
                continue
            try:
                problem = factory()
            except Exception as exc:  # noqa: BLE001 - a broken plugin is listed with its error
                blocks.append((f"{name}: unavailable", [f"{type(exc).__name__}: {exc}"]))
                continue
            params = ", ".join(f"{p.name}={p.default:.6g}" if isinstance(p.default, float) else f"{p.name}={p.default}"
                               for p in factory.parameters)
            blocks.append((f"{name} (n={problem.n}; {', '.join(sorted(problem.tags))})",
                           [f"suggested atol: {_atol_rule(problem)}", f"parameters (defaults): {params or 'none'}",
                            f"{_shorten(factory.summary or problem.description, 200)} "
                            f"[{_shorten(problem.citation, 120)}]"]))
        _print_blocks(blocks)
    return 0


def _print_blocks(blocks: Sequence[tuple[str, Sequence[str]]]) -> None:
    """Each ``(heading, lines)`` as the heading, then its lines indented, every line wrapped to the terminal
    (``COLUMNS``, else 100; at least :data:`MIN_LIST_WIDTH`)."""
    import textwrap

    width = max(shutil.get_terminal_size((100, 24)).columns, MIN_LIST_WIDTH)
    for heading, lines in blocks:
        print(textwrap.fill(_one_line(heading), width=width, subsequent_indent="    "))
        for line in lines:
            print(textwrap.fill(_one_line(line), width=width, initial_indent="    ", subsequent_indent="      "))


def _atol_rule(problem) -> str:
    """The problem's suggested atol as a rule of rtol: its ``atol_rule`` text when it has one; else, when
    ``suggested_atol`` is proportional to rtol (the same at rtol 1e-4 and 1e-8), ``"k·rtol"`` (a range of k
    when it differs per component); else its value at rtol=1e-6."""
    rule = getattr(problem, "atol_rule", None)
    if isinstance(rule, str) and rule.strip():
        return _shorten(rule, 60)
    try:
        loose, tight, middle = (np.asarray(problem.suggested_atol(r), dtype=float).ravel() for r in (1e-4, 1e-8, 1e-6))
    except Exception as exc:  # noqa: BLE001 - a broken plugin is listed with its error
        return f"unknown ({type(exc).__name__})"
    if loose.shape == tight.shape and np.allclose(loose / 1e-4, tight / 1e-8, rtol=1e-9, atol=0):
        k = loose / 1e-4
        if np.all(k == k[0]):
            return "atol = rtol" if k[0] == 1 else f"atol = {_exp(k[0])}·rtol"
        return f"atol = ({_exp(k.min())}…{_exp(k.max())})·rtol per component"
    if np.all(middle == middle[0]):
        return f"atol(1e-6) = {_exp(middle[0])}"
    return f"atol(1e-6) = {_exp(middle.min())}…{_exp(middle.max())} per component"


def _exp(value: float) -> str:
    """``value`` to 3 significant digits, an exponent without leading zeros (``1e-6``, not ``1e-06``)."""
    return re.sub(r"e([+-])0+(\d)", r"e\1\2", f"{value:.3g}")


def _shorten(text: str, limit: int) -> str:
    """``text`` cut to at most ``limit`` characters, at a word boundary, with an ellipsis."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1].rsplit(" ", 1)[0] + " …"


#: the narrowest a listing is made, whatever the terminal says
MIN_LIST_WIDTH = 60
#: the widest a wrapped middle column of a listing may be
MAX_COLUMN_WIDTH = 24


def _print_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    """``rows`` as a plain table no wider than the terminal (``COLUMNS``, else 100; at least
    :data:`MIN_LIST_WIDTH`): the first two columns as they are, the middle ones wrapped at
    :data:`MAX_COLUMN_WIDTH`, the last (the description) wrapped in what is left."""
    from tabulate import tabulate

    width = max(shutil.get_terminal_size((100, 24)).columns, MIN_LIST_WIDTH)
    natural = [max([len(str(h))] + [len(str(r[i])) for r in rows]) for i, h in enumerate(header)]
    middle = [min(w, MAX_COLUMN_WIDTH) for w in natural[2:-1]]
    last = max(width - natural[0] - natural[1] - sum(middle) - 2 * (len(header) - 1), 12)
    while True:
        text = tabulate(rows, headers=header, tablefmt="simple", maxcolwidths=[None, None, *middle, last])
        widest = max(len(line) for line in text.splitlines())
        if widest <= width or last <= 12:
            break
        last = max(last - (widest - width), 12)
    print(text)


def _check_spec(spec: str) -> None:
    """The problem name and its parameters are valid; the problem is not built (a factory that raises while
    building valid parameters costs its own rows, not the run). ``RuntimeError`` for an unavailable plugin."""
    try:
        name, params = registry.parse_spec(spec)
        registry.available_problem_factory(name).values(**params)
    except (UnknownNameError, ValueError, TypeError) as exc:
        raise BadInput(str(exc)) from None


def _check_names(problems: Sequence[str], methods: Sequence[str]) -> None:
    for spec in problems:
        _check_spec(spec)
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


def _check_steps(problems: Sequence[str], steps: Sequence[float], max_steps: int | None,
                 fixed_step: Sequence[str]) -> None:
    """Each step h fits each problem's span: h ≤ span, and at most ``max_steps`` steps (what a solve may take;
    ``None``: not checked, the runner's rows say so). ``fixed_step``: the methods that take the steps, named
    in the message."""
    for spec in problems:
        try:
            problem = registry.get_problem(spec)
        except Exception:  # noqa: BLE001 - valid parameters whose build fails: the cells' rows say why
            continue
        span = problem.t_end - problem.t0
        from .runner import RunOptions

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


def _memory_limit(gib: float | None) -> int | None:
    """``--memory-limit`` (GiB) as RunOptions' ``memory_limit`` in bytes (``None``: the default share)."""
    from .runner import MIN_MEMORY_LIMIT

    if gib is None:
        return None
    least = MIN_MEMORY_LIMIT / 2**30
    if not (math.isfinite(gib) and (gib == 0 or least <= gib <= MAX_MEMORY_GIB)):
        raise BadInput(f"memory-limit={gib!r} is not allowed: give 0 (no limit) or GiB of address space per cell "
                       f"with {number_text(least)} ≤ memory-limit ≤ {MAX_MEMORY_GIB}")
    return int(gib * 2**30)


def _check_jobs(jobs: int) -> None:
    cpus = os.cpu_count() or 1
    most = JOBS_PER_CPU * cpus
    if not (1 <= jobs <= most):
        raise BadInput(f"jobs={jobs!r} is not allowed; allowed: 1 ≤ jobs ≤ {most} ({JOBS_PER_CPU} × the {cpus} "
                       "CPUs of this machine)")


def _check_executor(args: argparse.Namespace) -> None:
    """``--scheduler`` only with ``--executor dask``, as an address without blanks."""
    if args.scheduler is None:
        return
    if args.executor != "dask":
        raise BadInput(f"scheduler={args.scheduler!r} needs --executor dask (executor={args.executor!r}); allowed: "
                       "--scheduler ADDRESS only with --executor dask")
    if not args.scheduler.strip() or any(char.isspace() for char in args.scheduler):
        raise BadInput(f"scheduler={args.scheduler!r} is not an address; allowed: a Dask scheduler's address such "
                       "as tcp://host:8786")


@contextlib.contextmanager
def _executor(args: argparse.Namespace):
    """The executor of ``--executor``: ``None`` (the runner's own: serial, or ``--jobs`` threads with a child
    process each) for local; for dask, a Dask executor (its cluster starts at the first cell it runs)."""
    if args.executor != "dask":
        yield None
        return
    from .executors import ExecutorUnavailable, check_available, dask_executor

    try:
        check_available()
    except ExecutorUnavailable as exc:
        raise BadInput(str(exc)) from None
    with dask_executor(args.scheduler, args.jobs) as executor:
        yield executor


def _check_db(db: str | None) -> None:
    if db is None:
        return
    if not db.strip():
        raise BadInput(f"db={db!r} is empty: give the path of a results database file")
    if Path(db).is_dir():
        raise BadInput(f"db={db!r} is a folder: give the path of a results database file")


def _run_options(args: argparse.Namespace):
    """The RunOptions of the command's options; ``BadInput`` naming a value the runner cannot take."""
    from .runner import RunOptions

    memory_limit = _memory_limit(args.memory_limit)
    if 0 < args.time_limit < MIN_TIME_LIMIT:
        raise BadInput(f"time-limit={args.time_limit!r} is too short: every solve would time out; allowed: "
                       f"time-limit ≥ {number_text(MIN_TIME_LIMIT)} (seconds)")
    try:
        return RunOptions(repeats=args.repeats, time_budget=args.time_budget, time_limit=args.time_limit,
                          memory_limit=memory_limit, rounds=args.rounds)
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def _run(args: argparse.Namespace, problems: Sequence[str], methods: Sequence[str], rtols: Sequence[float],
         steps: Sequence[float], check_count: bool = True) -> int:
    from . import runner
    from .validate import check_settings

    try:
        check_settings(rtols, steps, args.atol, args.repeats)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    _check_jobs(args.jobs)
    _check_executor(args)
    _check_db(args.db)
    options = _run_options(args)
    _check_names(problems, methods)
    fixed_step = [m for m in methods if getattr(registry.get_method(m), "capabilities", None)
                  and registry.get_method(m).capabilities.fixed_step]
    if fixed_step:
        _check_steps(problems, steps, options.max_steps if check_count else None, fixed_step)
    matrix = runner.Matrix(problems=list(problems), methods=list(methods), rtols=list(rtols), steps=list(steps),
                           atol=args.atol)
    tty = sys.stderr.isatty()
    with _executor(args) as executor:
        frame = runner.run_matrix(matrix, db=args.db, options=options, jobs=args.jobs, force=args.force,
                                  executor=executor, progress=tty,
                                  on_progress=None if tty else _progress_lines(_progress_unit([options.rounds])))
    print(_summary(frame, args.db))
    unavailable = _all_unavailable(frame)
    if unavailable:
        return _error(f"no cell could run: every method is unavailable here ({unavailable})", EXIT_FAILED)
    return 0


def _progress_unit(rounds: Sequence[int]) -> str:
    """What the progress lines count: cells, or cell rounds when a cell is timed in more than one round."""
    return "cells" if max(rounds) == 1 else "cell rounds"


def _progress_lines(unit: str = "cells") -> Callable[[int, int], None]:
    """A progress callback printing ``k/N <unit>, elapsed`` to stderr at most every :data:`PROGRESS_INTERVAL`
    seconds (for a log file or a pipe, where a progress bar would be noise)."""
    start = time.monotonic()
    last = [start]

    def show(done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL:
            last[0] = now
            try:
                print(f"{PROG}: {done}/{total} {unit}, {now - start:.0f} s elapsed", file=sys.stderr, flush=True)
            except (OSError, ValueError):  # a closed stderr costs the progress lines, not the run
                pass

    return show


def _summary(frame, db: str | None) -> str:
    """``N cells in DB: S already stored, R run (k ok, j failed)[, H held by another run]`` (what the run did,
    from :func:`gear_harness.runner.run_matrix`'s ``attrs``)."""
    ran = list(frame.attrs.get("ran", []))
    skipped = list(frame.attrs.get("skipped", []))
    held = list(frame.attrs.get("held", []))
    total = len(ran) + len(skipped) + len(held)
    counts: dict[str, int] = {}
    if ran and not frame.empty:
        counts = frame[frame["key"].isin(ran)]["status"].value_counts().to_dict()
    cells = "cell" if total == 1 else "cells"
    text = f"{total} {cells} in {db or 'results/harness.sqlite'}: {len(skipped)} already stored, {len(ran)} run"
    if counts:
        text += " (" + ", ".join(f"{n} {s}" for s, n in sorted(counts.items(), key=lambda i: (-i[1], i[0]))) + ")"
    if held:
        text += f", {len(held)} held by another run"
    return text


def _all_unavailable(frame) -> str | None:
    """The distinct reasons, shortened, when every cell of the run is unavailable; else ``None``."""
    total = sum(len(frame.attrs.get(k, [])) for k in ("ran", "skipped", "held"))
    if frame.empty or len(frame) != total or not (frame["status"] == "unavailable").all():
        return None
    reasons = dict.fromkeys(_shorten(str(m), 100) for m in frame["message"].fillna(""))
    return "; ".join(r for r in reasons if r) or "no reason given"


def _all_methods() -> list[str]:
    return sorted(registry.methods())


def _cmd_run(args: argparse.Namespace) -> int:
    problems = args.problem or ["pendulum"]
    methods = args.method or _all_methods()
    # the default steps may not suit every problem: those cells become rows that say why; steps the user
    # gives must suit every problem of the run
    steps, given = (args.h, True) if args.h is not None else (list(DEFAULT_STEPS), False)
    if args.restart_at_switches:
        methods = _with_restarted(methods)
    return _run(args, problems, methods, args.rtol, steps, check_count=given)


def _with_restarted(methods: Sequence[str]) -> list[str]:
    """``methods`` and, beside each that can stop at an event (the ``terminal_events`` trait), its restarted
    form ``<name>+restart`` (:mod:`gear_harness.switching`); bad input when none of them can."""
    from .switching import RESTART_SUFFIX

    _check_names([], methods)
    out = []
    for name in methods:
        out.append(name)
        method = registry.get_method(name)
        caps = getattr(method, "capabilities", None)
        if caps is not None and caps.terminal_events and not name.endswith(RESTART_SUFFIX):
            out.append(name + RESTART_SUFFIX)
    if len(out) == len(methods):
        allowed = ", ".join(registry.terminal_event_methods())
        raise BadInput(f"--restart-at-switches: none of the methods {', '.join(methods)} can stop at the switches; "
                       f"allowed: methods with the terminal_events trait ({allowed})")
    return list(dict.fromkeys(out))


def _check_selection(args: argparse.Namespace) -> None:
    """``--db`` and the ``-p``/``-m`` names of a command that reads stored rows (report, export)."""
    _check_db(args.db)
    _check_names(args.problem or (), args.method or ())


def _cmd_report(args: argparse.Namespace) -> int:
    from . import report

    try:
        report.check_name(args.name)
        report.check_options(args.error, args.cost, args.targets)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    _check_selection(args)
    options = {"error": args.error, "cost": args.cost, "targets": args.targets}
    query, recorded = report.resolve_query(args.name, args.db, args.problem, args.method, args.title, **options)
    if recorded:
        print(f"no -p/-m given: making the query recorded in {report.RESULTS_DIR / args.name / report.QUERY_FILE} "
              f"again ({_one_line(report.report_command(query))}); give -p or -m to choose other rows")
    try:
        path = report.write_report(args.name, db=args.db, problems=args.problem, methods=args.method,
                                   title=args.title, replace=getattr(args, "replace", False), **options)
    except report.ReportOptionError as exc:  # a column the selected rows do not hold
        raise BadInput(str(exc)) from None
    except ValueError as exc:  # no rows (an empty store, a filter that matches none, all stale), another report
        return _error(str(exc), EXIT_FAILED)
    print(f"wrote {path}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    """``gear-harness sweep``: see :func:`gear_harness.studies.dynamics.cmd_sweep` (bad input: exit 2, one line)."""
    from .studies import dynamics

    _check_names([], [args.method])  # an unknown name is bad input, with the closest names
    _check_jobs(args.jobs)
    _check_executor(args)
    try:
        with _executor(args) as executor:
            return dynamics.cmd_sweep(args, executor)
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def _cmd_dynamics(args: argparse.Namespace) -> int:
    """``gear-harness dynamics``: see :func:`gear_harness.studies.dynamics.cmd_dynamics`."""
    from .studies import dynamics

    _check_jobs(args.jobs)
    _check_executor(args)
    with _executor(args) as executor:
        return dynamics.cmd_dynamics(args, executor)


def _cmd_export(args: argparse.Namespace) -> int:
    from . import export

    _check_selection(args)
    if args.format == "parquet":
        try:
            export.parquet_engine()
        except export.ExportUnavailable as exc:
            raise BadInput(str(exc)) from None
    frame = export.load(args.db, problems=args.problem, methods=args.method)
    if frame.empty:
        return _error(f"no stored results in {args.db or 'results/harness.sqlite'} for problems={args.problem!r}, "
                      f"methods={args.method!r}; nothing written", EXIT_FAILED)
    path = export.export(frame, args.out, args.format)
    print(f"wrote {len(frame)} rows to {path}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    """A study in one command (default: the paper's, wang-wen-2006): run its stages with the built-in methods
    (an installed plugin neither runs here nor enters the report), then write results/<study>/report.md.
    Finished cells are kept, so a second run only writes the report again (``--force`` reruns them)."""
    from .studies import reproduce

    try:
        study = reproduce.get_study(args.study)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    _check_jobs(args.jobs)
    _check_executor(args)
    _check_db(args.db)
    memory_limit = _memory_limit(args.memory_limit)
    tty = sys.stderr.isatty()

    def announce(stage, cells: int) -> None:
        print(f"{PROG}: {study.name}: stage {stage.name}: {cells} cell{'s' if cells != 1 else ''}", file=sys.stderr,
              flush=True)

    started = time.monotonic()
    from .runner import use_executor

    with _executor(args) as executor, use_executor(executor):
        lines = None if tty else _progress_lines(_progress_unit([stage.rounds for stage in study.stages]))
        frames = reproduce.run_study(study, db=args.db, jobs=args.jobs, force=args.force, memory_limit=memory_limit,
                                     progress=tty, on_stage=announce, on_progress=lines)
    for name, frame in frames.items():
        print(f"{name}: {_summary(frame, args.db)}")
    ran = [frame for frame in frames.values() if not frame.empty]
    if ran and all(_all_unavailable(frame) for frame in ran):
        return _error("no cell could run: every method is unavailable here", EXIT_FAILED)
    try:
        path = reproduce.write_study_report(study, db=args.db)
    except ValueError as exc:
        return _error(str(exc), EXIT_FAILED)
    print(f"wrote {path} ({time.monotonic() - started:.0f} s in all)")
    return 0


def _common_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--atol", type=_number("atol", _any_float), default=None,
                   help="absolute tolerance, a number ≥ 0 (default: each problem's suggestion)")
    p.add_argument("--repeats", type=_number("repeats", parse_int), default=5,
                   help="largest number of timing runs per cell, ≥ 1 (default 5)")
    p.add_argument("--time-budget", type=_number("time-budget", _any_float), default=2.0,
                   help="seconds the timing runs of a cell may take, > 0 (default 2)")
    p.add_argument("--rounds", type=_number("rounds", parse_int), default=1,
                   help="timing rounds per cell, ≥ 1: the repeats and the time budget of each cell are shared "
                        "over them, and each round times every cell once before the next begins, so that a change "
                        "of load on the machine falls on all the cells alike (default 1: each cell timed at once)")
    p.add_argument("--time-limit", type=_number("time-limit", _any_float), default=120.0,
                   help=f"seconds one solve may take before it times out, ≥ {number_text(MIN_TIME_LIMIT)} "
                        "(default 120)")
    _dispatch_options(p)


def _dispatch_options(p: argparse.ArgumentParser) -> None:
    """The options of where cells run and are stored: ``run`` and ``reproduce`` (whose stages fix the rest)."""
    p.add_argument("--memory-limit", type=_number("memory-limit", _any_float), default=None, metavar="GIB",
                   help="GiB of address space each cell may take, ≥ 1; 0: no limit (default: 75%% of the machine's "
                        "memory shared by the jobs)")
    p.add_argument("--jobs", type=_number("jobs", parse_int), default=1,
                   help=f"cells run at once, 1 to {JOBS_PER_CPU} × the CPUs (default 1, best for timing)")
    p.add_argument("--db", default=None, help="results database (default results/harness.sqlite)")
    p.add_argument("--force", action="store_true",
                   help="rerun cells that are already in the database (default: finished cells are kept)")


def _sweep_dispatch_options(p: argparse.ArgumentParser) -> None:
    """Where sweep points run and are stored: ``sweep`` and ``dynamics``."""
    p.add_argument("--jobs", type=_number("jobs", parse_int), default=1,
                   help=f"points run at once, 1 to {JOBS_PER_CPU} × the CPUs: the sweeps side by side, and the points "
                        "of a sweep without continuation (default 1)")
    p.add_argument("--db", default=None, help="sweep database (default results/sweeps.sqlite)")
    _executor_options(p)


def _executor_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="where the cells run: local (this machine: --jobs cells at once, each in a child process) "
                        "or dask (Dask distributed, needs gear-harness[distributed]: a LocalCluster of --jobs "
                        "workers on 127.0.0.1, or the cluster of --scheduler) (default local)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --executor dask: the address of an existing Dask scheduler, e.g. tcp://host:8786; "
                        "--jobs cells are in flight at once (default: a LocalCluster of --jobs workers)")


def _report_options(p: argparse.ArgumentParser) -> None:
    from .tables import COST_COLUMNS, DEFAULT_COSTS, DEFAULT_TARGETS

    p.add_argument("--error", default=None, metavar="COLUMN",
                   help="error column of the work-precision diagrams, the cost-to-accuracy and the order tables: "
                        "err_final, err_traj, or a quantity of interest's <qoi>_abs_err or <qoi>_pct_err, e.g. "
                        "peak_angle_pct_err (default: err_traj where a problem has it, else err_final)")
    p.add_argument("--cost", type=_names("cost"), default=None, metavar="COLUMN[,COLUMN]",
                   help=f"comma-separated cost columns of the diagrams and the cost-to-accuracy table, the first "
                        f"ranks it; allowed: {', '.join(COST_COLUMNS)} (default {','.join(DEFAULT_COSTS)})")
    p.add_argument("--targets", type=_numbers("targets"), default=None, metavar="E[,E]",
                   help="comma-separated error targets of the cost-to-accuracy table, each > 0 (default "
                        f"{','.join(_exp(t) for t in DEFAULT_TARGETS)}, those inside each problem's measured "
                        "errors)")


def _debug_option(p: argparse.ArgumentParser, default: Any) -> None:
    p.add_argument("--debug", action="store_true", default=default,
                   help="show the traceback of an unexpected error (default: one line on stderr)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0])
    _debug_option(parser, False)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list methods or problems")
    p.add_argument("what", choices=("methods", "problems"),
                   help="methods (capabilities, availability) or problems (size, parameters with defaults, "
                        "suggested atol); required, no default")
    p.set_defaults(func=_list)

    p = sub.add_parser("run", help="run problems x methods x settings into the database")
    p.add_argument("--problem", "-p", action="append",
                   help="problem, with parameters as name:key=value,key=value (repeatable; default pendulum)")
    p.add_argument("--method", "-m", action="append", help="method name (repeatable; default: all)")
    p.add_argument("--rtol", type=_numbers("rtol"), default="1e-4,1e-6,1e-8,1e-10",
                   help="comma-separated relative tolerances of adaptive methods, each in [1e-14, 1) "
                        "(default 1e-4,1e-6,1e-8,1e-10)")
    p.add_argument("--h", "--step", dest="h", type=_numbers("h"), default=None,
                   help="comma-separated steps of fixed-step methods, each > 0 and at most the span "
                        "(default 1e-2,1e-3)")
    p.add_argument("--restart-at-switches", action="store_true",
                   help="also run, beside each method that can stop at an event, its form <method>+restart, "
                        "restarted at every crossing of a problem's switches (the kinks of the exact backlash), "
                        "to compare the two (default: off)")
    _common_run_options(p)
    _executor_options(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("report", help="write results/<name>/report.md from the database",
                       description="Write results/<name>/report.md, its figures and report.json (the query) from "
                                   "the database. With neither -p nor -m, a folder whose report.json records a "
                                   "query makes that query again; without one, every stored row is used.")
    p.add_argument("--name", default="latest", help="report folder under results/ (default 'latest')")
    p.add_argument("--problem", "-p", action="append",
                   help="only these problems (repeatable; default: the problems of the query recorded in "
                        "results/<name>/report.json, else all)")
    p.add_argument("--method", "-m", action="append",
                   help="only these methods (repeatable; default: the methods of the query recorded in "
                        "results/<name>/report.json, else all)")
    p.add_argument("--title", default=None, help="the report's title (default 'gear-harness report: <name>')")
    p.add_argument("--db", default=None, help="results database (default results/harness.sqlite)")
    p.add_argument("--replace", action="store_true",
                   help="replace a report of another query in results/<name>/ (default: refuse)")
    _report_options(p)
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("export", help="write the stored rows to a CSV, JSON or Parquet file")
    p.add_argument("--format", choices=("csv", "json", "parquet"), default="csv",
                   help="file format; parquet needs pyarrow or fastparquet installed (default csv)")
    p.add_argument("--out", required=True, help="the file to write (replaced atomically; required)")
    p.add_argument("--problem", "-p", action="append", help="only these problems (repeatable; default: all)")
    p.add_argument("--method", "-m", action="append", help="only these methods (repeatable; default: all)")
    p.add_argument("--db", default=None, help="results database, read only (default results/harness.sqlite)")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("reproduce", help="a paper's study, run and reported: results/<study>/report.md",
                       description="Run a study's stages (its problems, methods, tolerances and steps are fixed) "
                                   "with the built-in methods, then write results/<study>/report.md. Finished cells "
                                   "are kept: a second run only writes the report again.")
    p.add_argument("study", nargs="?", default=DEFAULT_STUDY,
                   help=f"the study (default {DEFAULT_STUDY}: Wang & Wen 2006, Table 1, Figure 3 and its claims)")
    _dispatch_options(p)
    _executor_options(p)
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("sweep", help="sweep the gear pair's mesh frequency Ω with continuation (results/sweeps.sqlite)",
                       description="Sweep gear-pair over Omega, each point from the previous point's end state, and "
                                   "print the regimes, periods and (with --direction both) the jumps. Each point is "
                                   "stored as it ends: a rerun resumes.")
    p.add_argument("--from", dest="start", type=_number("from", _any_float), default=0.4,
                   help="first Omega of the range (default 0.4)")
    p.add_argument("--to", dest="stop", type=_number("to", _any_float), default=1.2,
                   help="last Omega of the range (default 1.2)")
    p.add_argument("--step", type=_number("step", _any_float), default=0.002, help="Omega step, > 0 (default 0.002)")
    p.add_argument("--direction", choices=("up", "down", "both"), default="both",
                   help="up-sweep, down-sweep or both (default both)")
    p.add_argument("--settle", type=_number("settle", parse_int), default=150,
                   help="forcing periods of settling per point (default 150)")
    p.add_argument("--periods", type=_number("periods", parse_int), default=64,
                   help="forcing periods measured per point (default 64)")
    p.add_argument("--method", "-m", default="cvode-bdf", help="the method (default cvode-bdf)")
    p.add_argument("--rtol", type=_number("rtol", _any_float), default=1e-6, help="its rtol (default 1e-6)")
    p.add_argument("--param", "-P", action="append", metavar="KEY=VALUE",
                   help="another gear-pair parameter, e.g. backlash=exact (repeatable; default: the preset's)")
    p.add_argument("--no-continuation", action="store_true",
                   help="start every point from the problem's own initial state instead of the previous point's end "
                        "state: the points are independent and run side by side with --jobs (default: off)")
    _sweep_dispatch_options(p)
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("dynamics", help="the frequency-response report: results/gear-dynamics/report.md",
                       description="Run (or resume) the sweeps of the frequency-response report (both backlash "
                                   "models, four F_ah with constant stiffness, and the solver comparison), then write "
                                   "results/gear-dynamics/report.md.")
    _sweep_dispatch_options(p)
    p.set_defaults(func=_cmd_dynamics)

    for command in sub.choices.values():  # `gear-harness run --debug …` as well as `gear-harness --debug run …`
        _debug_option(command, argparse.SUPPRESS)
    return parser


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush into a closed pipe stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor (a captured stdout in tests)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``) and return the exit code; never raises for bad
    input (with ``--debug``, an unexpected error is raised with its traceback)."""
    debug = False
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help: argparse has printed it
            return exc.code if isinstance(exc.code, int) else 0
        debug = bool(getattr(args, "debug", False))
        return args.func(args)
    except BadInput as exc:
        return _error(str(exc), EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished cells are stored, run again to finish the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    except StoreError as exc:
        if debug:
            raise
        return _error(str(exc), getattr(exc, "exit_code", EXIT_FAILED))
    except BrokenPipeError:  # the reader went away (`gear-harness list methods | head`): not an error
        _silence_stdout()
        return 0
    except (RuntimeError, OSError) as exc:  # an unavailable problem, a file the system refuses
        if debug:
            raise
        return _error(f"{type(exc).__name__}: {exc}", EXIT_FAILED)
    except Exception as exc:  # noqa: BLE001 - the last resort: one line, never a traceback
        if debug:
            raise
        print(f"{PROG}: internal error: {_one_line(f'{type(exc).__name__}: {exc}')} (run with --debug for the "
              "traceback)", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""The command line: gear-harness list|run|report|export|reproduce|sweep|dynamics (also python -m gear_harness).

Exit codes: 0 success; 1 a run or report could not be made (an empty store, a store the environment keeps
from being used, an unavailable problem) or an internal error; 2 bad input (an unknown name, with the closest
names suggested, or an invalid number or option, named in the message with what is allowed; a ``--db`` that
is not a store file, such as ``:memory:``; a Dask scheduler that cannot be used); 130 interrupted (SIGINT);
143 terminated (SIGTERM: ended as an interrupt is, the finished cells stored and this run's claims released).
Every error is one line on stderr, ``gear-harness: error: …``; ``--debug`` shows the traceback of an
unexpected error instead.

Numbers are read as ASCII literals (:mod:`gear_harness.validate`): ``1_0e-5``, ``١e-4`` or ``１`` are refused.

This module holds the parser (:func:`build_parser`: every command and its options) and :func:`main`; the
commands are in the modules beside it: :mod:`~gear_harness.cli.checks` (the exit codes, :class:`BadInput`, the
readers and checks of the input), :mod:`~gear_harness.cli.listing` (``list``), :mod:`~gear_harness.cli.run`
(``run``, and the executor, progress and summary a run of cells shares), :mod:`~gear_harness.cli.output`
(``report``, ``export``) and :mod:`~gear_harness.cli.studies` (``reproduce``, ``sweep``, ``dynamics``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from ..sqlite_file import RESULTS, SWEEPS, Kind, StoreError, check_target
from ..validate import number_text, parse_int
from .checks import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    JOBS_PER_CPU,
    MAX_MEMORY_GIB,
    MIN_TIME_LIMIT,
    PROG,
    BadInput,
    any_float,
    error,
    names,
    number,
    numbers,
    one_line,
)
from .listing import exp_text, list_command
from .output import export_command, report_command
from .run import DEFAULT_STEPS, run_command
from .studies import DEFAULT_STUDY, dynamics_command, reproduce_command, sweep_command

__all__ = ["DEFAULT_STEPS", "DEFAULT_STUDY", "EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED", "JOBS_PER_CPU",
           "EXIT_TERMINATED", "MAX_MEMORY_GIB", "MIN_TIME_LIMIT", "PROG", "BadInput", "Terminated", "build_parser",
           "main"]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are :class:`BadInput` (one line, exit code 2, no usage block) instead of
    a ``SystemExit`` printed by argparse, so that :func:`main` returns the exit code in-process too."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise BadInput(f"{message} (see `{self.prog} --help`)")


# ---------------------------------------------------------------------------------------------
# The parser: the option groups the commands share, then every command
# ---------------------------------------------------------------------------------------------


def _db_path(kind: Kind) -> Callable[[str], str]:
    """The ``type`` of a ``--db`` option: the path as given, when it can name a store file of ``kind``
    (:func:`~gear_harness.sqlite_file.check_target`: not empty, not ``:memory:``, not a ``file:`` URI, since
    nothing would be kept); bad input naming it otherwise, before anything runs."""

    def db_path(text: str) -> str:
        try:
            check_target(text, kind)
        except StoreError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    db_path.__name__ = "db"
    return db_path


def _common_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--atol", type=number("atol", any_float), default=None,
                   help="absolute tolerance, a number ≥ 0 (default: each problem's suggestion)")
    p.add_argument("--repeats", type=number("repeats", parse_int), default=5,
                   help="largest number of timing runs per cell, ≥ 1 (default 5)")
    p.add_argument("--time-budget", type=number("time-budget", any_float), default=2.0,
                   help="seconds the timing runs of a cell may take, > 0 (default 2)")
    p.add_argument("--rounds", type=number("rounds", parse_int), default=1,
                   help="timing rounds per cell, ≥ 1: the repeats and the time budget of each cell are shared "
                        "over them, and each round times every cell once before the next begins, so that a change "
                        "of load on the machine falls on all the cells alike (default 1: each cell timed at once)")
    p.add_argument("--time-limit", type=number("time-limit", any_float), default=120.0,
                   help=f"seconds one solve may take before it times out, ≥ {number_text(MIN_TIME_LIMIT)} "
                        "(default 120)")
    _dispatch_options(p)


def _dispatch_options(p: argparse.ArgumentParser) -> None:
    """The options of where cells run and are stored: ``run`` and ``reproduce`` (whose stages fix the rest)."""
    p.add_argument("--memory-limit", type=number("memory-limit", any_float), default=None, metavar="GIB",
                   help="GiB of address space each cell may take, ≥ 1; 0: no limit (default: 75%% of the machine's "
                        "memory shared by the jobs)")
    p.add_argument("--jobs", type=number("jobs", parse_int), default=1,
                   help=f"cells run at once, 1 to {JOBS_PER_CPU} × the CPUs (default 1, best for timing)")
    p.add_argument("--db", type=_db_path(RESULTS), default=None,
                   help="results database file, not :memory: (default results/harness.sqlite)")
    p.add_argument("--force", action="store_true",
                   help="rerun cells that are already in the database (default: finished cells are kept)")


def _sweep_dispatch_options(p: argparse.ArgumentParser) -> None:
    """Where sweep points run and are stored: ``sweep`` and ``dynamics``."""
    p.add_argument("--jobs", type=number("jobs", parse_int), default=1,
                   help=f"points run at once, 1 to {JOBS_PER_CPU} × the CPUs: the sweeps side by side, and the points "
                        "of a sweep without continuation (default 1)")
    p.add_argument("--db", type=_db_path(SWEEPS), default=None,
                   help="sweep store file, not :memory: (default results/sweeps.sqlite)")
    _executor_options(p)


def _executor_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="where the cells run: local (this machine: --jobs cells at once, each in a child process) "
                        "or dask (Dask distributed, needs gear-harness[distributed]: a LocalCluster of --jobs "
                        "workers on 127.0.0.1, or the cluster of --scheduler) (default local)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --executor dask: the address of an existing Dask scheduler, e.g. tcp://host:8786; "
                        "--jobs cells are in flight at once (default: a LocalCluster of --jobs workers)")
    p.add_argument("--scheduler-timeout", type=number("scheduler-timeout", any_float), default=None,
                   metavar="SECONDS",
                   help="with --scheduler: seconds the scheduler has to accept the connection and answer Dask's "
                        "handshake, > 0; one that does not is an error naming it, before anything is stored "
                        "(default 30)")


def _report_options(p: argparse.ArgumentParser) -> None:
    from ..tables import COST_COLUMNS, DEFAULT_COSTS, DEFAULT_TARGETS

    p.add_argument("--error", default=None, metavar="COLUMN",
                   help="error column of the work-precision diagrams, the cost-to-accuracy and the order tables: "
                        "err_final, err_traj, or a quantity of interest's <qoi>_abs_err or <qoi>_pct_err, e.g. "
                        "peak_angle_pct_err (default: err_traj where a problem has it, else err_final)")
    p.add_argument("--cost", type=names("cost"), default=None, metavar="COLUMN[,COLUMN]",
                   help=f"comma-separated cost columns of the diagrams and the cost-to-accuracy table, the first "
                        f"ranks it; allowed: {', '.join(COST_COLUMNS)} (default {','.join(DEFAULT_COSTS)})")
    p.add_argument("--targets", type=numbers("targets"), default=None, metavar="E[,E]",
                   help="comma-separated error targets of the cost-to-accuracy table, each > 0 (default "
                        f"{','.join(exp_text(t) for t in DEFAULT_TARGETS)}, those inside each problem's measured "
                        "errors)")


def _debug_option(p: argparse.ArgumentParser, default: Any) -> None:
    p.add_argument("--debug", action="store_true", default=default,
                   help="show the traceback of an unexpected error (default: one line on stderr)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0])
    _debug_option(parser, False)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list methods or problems")
    p.add_argument("what", nargs="?", choices=("methods", "problems"), default=None,
                   help="methods (capabilities, availability) or problems (size, parameters with defaults, "
                        "suggested atol) (default: both, methods first)")
    p.set_defaults(func=list_command)

    p = sub.add_parser("run", help="run problems x methods x settings into the database")
    p.add_argument("--problem", "-p", action="append",
                   help="problem, with parameters as name:key=value,key=value (repeatable; default pendulum)")
    p.add_argument("--method", "-m", action="append", help="method name (repeatable; default: all)")
    p.add_argument("--rtol", type=numbers("rtol"), default="1e-4,1e-6,1e-8,1e-10",
                   help="comma-separated relative tolerances of adaptive methods, each in [1e-14, 1) "
                        "(default 1e-4,1e-6,1e-8,1e-10)")
    p.add_argument("--h", "--step", dest="h", type=numbers("h"), default=None,
                   help="comma-separated steps of fixed-step methods, each > 0 and at most the span "
                        "(default 1e-2,1e-3)")
    p.add_argument("--restart-at-switches", action="store_true",
                   help="also run, beside each method that can stop at an event, its form <method>+restart, "
                        "restarted at every crossing of a problem's switches (the kinks of the exact backlash), "
                        "to compare the two (default: off)")
    _common_run_options(p)
    _executor_options(p)
    p.set_defaults(func=run_command)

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
    p.add_argument("--db", type=_db_path(RESULTS), default=None,
                   help="results database file (default results/harness.sqlite)")
    p.add_argument("--replace", action="store_true",
                   help="replace a report of another query in results/<name>/ (default: refuse)")
    _report_options(p)
    p.set_defaults(func=report_command)

    p = sub.add_parser("export", help="write the stored rows to a CSV, JSON or Parquet file",
                       description="Write the stored rows to a CSV, JSON or Parquet file: one row per cell of a "
                                   "results database, or one row per point of a sweep store (its sweep's method, "
                                   "rtol or h, direction, … then the swept value, status, message, amplitude, "
                                   "regime, period, …).")
    p.add_argument("--format", choices=("csv", "json", "parquet"), default="csv",
                   help="file format; parquet needs pyarrow or fastparquet installed (default csv)")
    p.add_argument("--out", required=True, help="the file to write (replaced atomically; required)")
    p.add_argument("--problem", "-p", action="append", help="only these problems (repeatable; default: all)")
    p.add_argument("--method", "-m", action="append", help="only these methods (repeatable; default: all)")
    p.add_argument("--db", type=_db_path(RESULTS), default=None,
                   help="results database or sweep store (results/sweeps.sqlite), read only "
                        "(default results/harness.sqlite)")
    p.set_defaults(func=export_command)

    p = sub.add_parser("reproduce", help="a paper's study, run and reported: results/<study>/report.md",
                       description="Run a study's stages (its problems, methods, tolerances and steps are fixed) "
                                   "with the built-in methods, then write results/<study>/report.md. Finished cells "
                                   "are kept: a second run only writes the report again.")
    p.add_argument("study", nargs="?", default=DEFAULT_STUDY,
                   help=f"the study (default {DEFAULT_STUDY}: Wang & Wen 2006, Table 1, Figure 3 and its claims)")
    _dispatch_options(p)
    _executor_options(p)
    p.set_defaults(func=reproduce_command)

    p = sub.add_parser("sweep", help="sweep the gear pair's mesh frequency Ω with continuation (results/sweeps.sqlite)",
                       description="Sweep gear-pair over Omega, each point from the previous point's end state, and "
                                   "print the regimes, periods and (with --direction both) the jumps. Each point is "
                                   "stored as it ends: a rerun resumes. Progress on stderr (a bar on a terminal, "
                                   "k/N points lines otherwise). A fixed-step method needs --h. Exit 1 when a point "
                                   "is not solved (the first one's reason is printed) or a sweep is incomplete; "
                                   "export the points with `gear-harness export --db results/sweeps.sqlite`.")
    p.add_argument("--from", dest="start", type=number("from", any_float), default=0.4,
                   help="first Omega of the range (default 0.4)")
    p.add_argument("--to", dest="stop", type=number("to", any_float), default=1.2,
                   help="last Omega of the range (default 1.2)")
    p.add_argument("--step", type=number("step", any_float), default=0.002, help="Omega step, > 0 (default 0.002)")
    p.add_argument("--direction", choices=("up", "down", "both"), default="both",
                   help="up-sweep, down-sweep or both (default both)")
    p.add_argument("--settle", type=number("settle", parse_int), default=150,
                   help="forcing periods of settling per point (default 150)")
    p.add_argument("--periods", type=number("periods", parse_int), default=64,
                   help="forcing periods measured per point (default 64)")
    p.add_argument("--method", "-m", default="cvode-bdf", help="the method (default cvode-bdf)")
    p.add_argument("--rtol", type=number("rtol", any_float), default=1e-6,
                   help="its rtol, for an adaptive method (default 1e-6)")
    p.add_argument("--h", dest="h", type=number("h", any_float), default=None,
                   help="the step of a fixed-step method (rk4, gear-k, …): required for one, refused for an adaptive "
                        "one (default: none)")
    p.add_argument("--param", "-P", action="append", metavar="KEY=VALUE",
                   help="another gear-pair parameter, e.g. backlash=exact (repeatable; default: the preset's)")
    p.add_argument("--no-continuation", action="store_true",
                   help="start every point from the problem's own initial state instead of the previous point's end "
                        "state: the points are independent and run side by side with --jobs (default: off)")
    _sweep_dispatch_options(p)
    p.set_defaults(func=sweep_command)

    p = sub.add_parser("dynamics", help="the frequency-response report: results/gear-dynamics/report.md",
                       description="Run (or resume) the sweeps of the frequency-response report (both backlash "
                                   "models, four F_ah with constant stiffness, and the solver comparison), then write "
                                   "results/gear-dynamics/report.md.")
    _sweep_dispatch_options(p)
    p.set_defaults(func=dynamics_command)

    for command in sub.choices.values():  # `gear-harness run --debug …` as well as `gear-harness --debug run …`
        _debug_option(command, argparse.SUPPRESS)
    return parser


#: the exit code of a command ended by SIGTERM (128 + the signal, as a shell reports it)
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM received by the command: raised in the main thread, it ends the command as an interrupt does (the
    cells in flight killed, the finished ones stored, the claims released), with :data:`EXIT_TERMINATED`."""


_HANDLER_PID: list[int] = []  # the process whose SIGTERM handler is :func:`_terminate` (not its forked children)


def _terminate(signum: int, frame: Any) -> None:
    if _HANDLER_PID and os.getpid() != _HANDLER_PID[0]:  # a forked child that kept the handler: die as before
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    raise Terminated()  # each time: one caught on the way (say, inside a plugin's import) must not make it immune


def _unraisable(previous: Callable[[Any], None]) -> Callable[[Any], None]:
    """A ``sys.unraisablehook`` that delivers SIGTERM again when :class:`Terminated` was raised where Python can
    only print an exception and go on (an at-fork callback, a ``__del__``): the command must still end, so the
    signal is sent anew, from another thread a moment later (sent from here, it would be raised inside this hook,
    and dropped again), and raised in the main thread. Every other one goes to ``previous``."""

    def hook(unraisable: Any) -> None:
        if isinstance(unraisable.exc_type, type) and issubclass(unraisable.exc_type, Terminated):
            again = threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM))
            again.daemon = True
            again.start()
            return
        previous(unraisable)

    return hook


def _default_in_child() -> None:
    """After a fork: the child dies of SIGTERM at once, as it did before :func:`_on_sigterm` (no Python handler
    that would wait for the child's C code to return)."""
    with contextlib.suppress(ValueError, OSError):
        if signal.getsignal(signal.SIGTERM) is _terminate:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def _on_sigterm():
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread, so that the command ends through
    its ``finally`` blocks (a run releases its claims) instead of dying where it stands; raised where Python drops
    it (an at-fork callback of the fork that starts a cell), it is delivered again (:func:`_unraisable`). Nothing
    changes outside the main thread or when SIGTERM already has a handler other than the default."""
    try:
        installed = signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
        if installed:
            previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        installed = False
    if not installed:
        yield
        return
    if not _HANDLER_PID:
        os.register_at_fork(after_in_child=_default_in_child)
    _HANDLER_PID[:] = [os.getpid()]
    previous_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(previous_hook)
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        with contextlib.suppress(ValueError):
            signal.signal(signal.SIGTERM, previous)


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
        with _on_sigterm():
            return args.func(args)
    except BadInput as exc:
        return error(str(exc), EXIT_BAD_INPUT)
    except Terminated:
        print(f"{PROG}: terminated (SIGTERM); finished cells are stored, run again to finish the rest", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished cells are stored, run again to finish the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    except StoreError as exc:
        if debug:
            raise
        return error(str(exc), getattr(exc, "exit_code", EXIT_FAILED))
    except BrokenPipeError:  # the reader went away (`gear-harness list methods | head`): not an error
        _silence_stdout()
        return 0
    except (RuntimeError, OSError) as exc:  # an unavailable problem, a file the system refuses
        if debug:
            raise
        code = getattr(exc, "exit_code", None)  # an error that knows its exit code says what is wrong itself
        if isinstance(code, int):
            return error(str(exc), code)
        return error(f"{type(exc).__name__}: {exc}", EXIT_FAILED)
    except Exception as exc:  # noqa: BLE001 - the last resort: one line, never a traceback
        if debug:
            raise
        print(f"{PROG}: internal error: {one_line(f'{type(exc).__name__}: {exc}')} (run with --debug for the "
              "traceback)", file=sys.stderr)
        return EXIT_FAILED

"""``gear-harness run``: problems × methods × settings into the results store, and what a run of cells shares
with ``reproduce``: the executor of ``--executor``, the progress lines on stderr, the summary line of a run."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable, Sequence

from .. import registry
from ..validate import number_text
from .checks import (
    EXIT_FAILED,
    MIN_TIME_LIMIT,
    PROG,
    BadInput,
    check_db,
    check_executor,
    check_jobs,
    check_names,
    check_steps,
    error,
    memory_limit_bytes,
)
from .listing import shorten

#: the steps of fixed-step methods when ``--h`` is not given
DEFAULT_STEPS = (1e-2, 1e-3)
#: seconds between two progress lines on stderr when it is not a terminal (a terminal gets a progress bar)
PROGRESS_INTERVAL = 10.0


def run_command(args: argparse.Namespace) -> int:
    """``gear-harness run``: the matrix of the options (default: the pendulum, every method, the default steps)
    run into ``--db``, then its summary line; exit 1 when every cell is unavailable."""
    problems = args.problem or ["pendulum"]
    methods = args.method or _all_methods()
    # the default steps may not suit every problem: those cells become rows that say why; steps the user
    # gives must suit every problem of the run
    steps, given = (args.h, True) if args.h is not None else (list(DEFAULT_STEPS), False)
    if args.restart_at_switches:
        methods = _with_restarted(methods)
    return _run(args, problems, methods, args.rtol, steps, check_count=given)


@contextlib.contextmanager
def executor_for(args: argparse.Namespace):
    """The executor of ``--executor``: ``None`` (the runner's own: serial, or ``--jobs`` threads with a child
    process each) for local; for dask, a Dask executor (its cluster starts at the first cell it runs; an existing
    scheduler of ``--scheduler`` is checked first, within ``--scheduler-timeout`` seconds). Bad input (exit 2,
    before anything is stored): dask.distributed missing, a ``--scheduler-timeout`` that is not > 0, a scheduler
    that cannot be used (a malformed address, nothing listening, no answer to Dask's handshake in time, another
    protocol: :class:`~gear_harness.executors.SchedulerUnavailable`)."""
    timeout = getattr(args, "scheduler_timeout", None)
    if timeout is not None and (args.executor != "dask" or args.scheduler is None):
        raise BadInput(f"scheduler-timeout={timeout!r} needs --executor dask --scheduler ADDRESS (executor="
                       f"{args.executor!r}, scheduler={args.scheduler!r}); allowed: --scheduler-timeout only with "
                       "the address of an existing scheduler")
    if args.executor != "dask":
        yield None
        return
    from ..executors import CONNECT_TIMEOUT, ExecutorUnavailable, check_available, check_timeout, dask_executor

    try:
        timeout = check_timeout(CONNECT_TIMEOUT if timeout is None else timeout)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    with contextlib.ExitStack() as stack:
        try:
            check_available()
            executor = stack.enter_context(dask_executor(args.scheduler, args.jobs, timeout))
        except ExecutorUnavailable as exc:
            raise BadInput(str(exc)) from None
        yield executor


def _run_options(args: argparse.Namespace):
    """The RunOptions of the command's options; ``BadInput`` naming a value the runner cannot take."""
    from ..runner import RunOptions

    memory_limit = memory_limit_bytes(args.memory_limit)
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
    from .. import runner
    from ..validate import check_settings

    try:
        check_settings(rtols, steps, args.atol, args.repeats)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    check_jobs(args.jobs)
    check_executor(args)
    check_db(args.db)
    options = _run_options(args)
    check_names(problems, methods)
    fixed_step = [m for m in methods if registry.has_trait(registry.get_method(m), "fixed_step")]
    if fixed_step:
        check_steps(problems, steps, options.max_steps if check_count else None, fixed_step,
                    time_limit=options.time_limit, memory_limit=options.memory_limit or 0)
    matrix = runner.Matrix(problems=list(problems), methods=list(methods), rtols=list(rtols), steps=list(steps),
                           atol=args.atol)
    tty = sys.stderr.isatty()
    with executor_for(args) as executor:
        frame = runner.run_matrix(matrix, db=args.db, options=options, jobs=args.jobs, force=args.force,
                                  executor=executor, progress=tty,
                                  on_progress=None if tty else progress_lines(progress_unit([options.rounds])))
    print(summary(frame, args.db))
    unavailable = all_unavailable(frame)
    if unavailable:
        return error(f"no cell could run: every method is unavailable here ({unavailable})", EXIT_FAILED)
    return 0


def progress_unit(rounds: Sequence[int]) -> str:
    """What the progress lines count: cells, or cell rounds when a cell is timed in more than one round."""
    return "cells" if max(rounds) == 1 else "cell rounds"


def progress_lines(unit: str = "cells") -> Callable[[int, int], None]:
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


def summary(frame, db: str | None) -> str:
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


def all_unavailable(frame) -> str | None:
    """The distinct reasons, shortened, when every cell of the run is unavailable; else ``None``."""
    total = sum(len(frame.attrs.get(k, [])) for k in ("ran", "skipped", "held"))
    if frame.empty or len(frame) != total or not (frame["status"] == "unavailable").all():
        return None
    reasons = dict.fromkeys(shorten(str(m), 100) for m in frame["message"].fillna(""))
    return "; ".join(r for r in reasons if r) or "no reason given"


def _all_methods() -> list[str]:
    return sorted(registry.methods())


def _with_restarted(methods: Sequence[str]) -> list[str]:
    """``methods`` and, beside each that can stop at an event (the ``terminal_events`` trait), its restarted
    form ``<name>+restart`` (:mod:`gear_harness.switching`); bad input when none of them can."""
    from ..switching import RESTART_SUFFIX

    check_names([], methods)
    out = []
    for name in methods:
        out.append(name)
        if registry.has_trait(registry.get_method(name), "terminal_events") and not name.endswith(RESTART_SUFFIX):
            out.append(name + RESTART_SUFFIX)
    if len(out) == len(methods):
        allowed = ", ".join(registry.terminal_event_methods())
        raise BadInput(f"--restart-at-switches: none of the methods {', '.join(methods)} can stop at the switches; "
                       f"allowed: methods with the terminal_events trait ({allowed})")
    return list(dict.fromkeys(out))

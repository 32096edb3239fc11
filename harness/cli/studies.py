"""The commands of the studies wing (:mod:`gear_harness.studies`): ``gear-harness reproduce`` (a paper's study,
run and reported), ``sweep`` (the gear pair's mesh frequency Ω swept with continuation) and ``dynamics`` (the
frequency-response report). They read the options and print; the studies do the work."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from concurrent.futures import Executor
from typing import TYPE_CHECKING

from .checks import (
    EXIT_FAILED,
    PROG,
    BadInput,
    check_db,
    check_executor,
    check_jobs,
    check_names,
    error,
    memory_limit_bytes,
)
from .run import all_unavailable, executor_for, progress_lines, progress_unit, summary

if TYPE_CHECKING:
    from ..studies.sweep import SweepSpec

#: the paper's comparison (Wang & Wen 2006, Table 1): the pendulum, every built-in method, tolerances and steps
#: the study `reproduce` runs when none is named
DEFAULT_STUDY = "wang-wen-2006"


def reproduce_command(args: argparse.Namespace) -> int:
    """A study in one command (default: the paper's, wang-wen-2006): run its stages with the built-in methods
    (an installed plugin neither runs here nor enters the report), then write results/<study>/report.md.
    Finished cells are kept, so a second run only writes the report again (``--force`` reruns them)."""
    from ..studies import reproduce
    from ..studies.catalog import get_study

    try:
        study = get_study(args.study)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    check_jobs(args.jobs)
    check_executor(args)
    check_db(args.db)
    memory_limit = memory_limit_bytes(args.memory_limit)
    tty = sys.stderr.isatty()

    def announce(stage, cells: int) -> None:
        print(f"{PROG}: {study.name}: stage {stage.name}: {cells} cell{'s' if cells != 1 else ''}", file=sys.stderr,
              flush=True)

    started = time.monotonic()
    from ..runner import use_executor

    with executor_for(args) as executor, use_executor(executor):
        lines = None if tty else progress_lines(progress_unit([stage.rounds for stage in study.stages]))
        frames = reproduce.run_study(study, db=args.db, jobs=args.jobs, force=args.force, memory_limit=memory_limit,
                                     progress=tty, on_stage=announce, on_progress=lines)
    for name, frame in frames.items():
        print(f"{name}: {summary(frame, args.db)}")
    ran = [frame for frame in frames.values() if not frame.empty]
    if ran and all(all_unavailable(frame) for frame in ran):
        return error("no cell could run: every method is unavailable here", EXIT_FAILED)
    try:
        path = reproduce.write_study_report(study, db=args.db)
    except ValueError as exc:
        return error(str(exc), EXIT_FAILED)
    print(f"wrote {path} ({time.monotonic() - started:.0f} s in all)")
    return 0


# ---------------------------------------------------------------------------------------------
# `gear-harness sweep` and `gear-harness dynamics`
# ---------------------------------------------------------------------------------------------


def sweep_command(args: argparse.Namespace) -> int:
    """``gear-harness sweep``: run the sweeps of :func:`sweep_specs` (side by side with ``--jobs``/``--executor``),
    each point stored as it ends (a rerun resumes), and print what they found: per sweep its points, regimes and
    periods; with both directions, where the branches part. Bad input (a ``ValueError``): exit 2, one line."""
    check_names([], [args.method])  # an unknown name is bad input, with the closest names
    check_jobs(args.jobs)
    check_executor(args)
    try:
        with executor_for(args) as executor:
            return _sweep(args, executor)
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def _sweep(args: argparse.Namespace, executor: Executor | None) -> int:
    from ..studies.dynamics import period_text, regime_text, solved
    from ..studies.sweep import DEFAULT_SWEEP_DB, SweepStore, detect_jumps, run_sweeps

    specs = sweep_specs(args)
    with SweepStore(args.db or DEFAULT_SWEEP_DB) as store:
        results = run_sweeps(specs, db=store, jobs=args.jobs, executor=executor)
    for spec, points in zip(specs, results):
        ok = solved(points)
        print(f"{spec.direction}-sweep {spec.parameter} {spec.start:g} → {spec.stop:g} step {spec.step:g}"
              f"{'' if spec.continuation else ' (each point from rest)'}: {len(points)} points, {len(ok)} ok; "
              f"regimes: {regime_text(points) or 'none'}; periods: {period_text(points) or 'none'}")
    if len(results) == 2:
        jumps = detect_jumps(*results)
        for j in jumps:
            print(f"branches part on Ω ∈ [{j.low:g}, {j.high:g}]"
                  + (f"; up-sweep jumps between {j.up_change.before:g} and {j.up_change.after:g}" if j.up_change
                     else "")
                  + (f"; down-sweep jumps between {j.down_change.before:g} and {j.down_change.after:g}"
                     if j.down_change else ""))
        if not jumps:
            print("the up- and down-sweep branches do not part (no hysteresis at this step)")
    return 0


def _fixed(items: Sequence[str] | None) -> dict[str, str]:
    """``KEY=VALUE`` items as a mapping; ``ValueError`` naming a malformed or repeated one."""
    fixed: dict[str, str] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--param {item!r} is not KEY=VALUE (e.g. --param backlash=exact)")
        if key in fixed:
            raise ValueError(f"--param {key} is given twice; allowed: each parameter once")
        fixed[key.strip()] = value.strip()
    return fixed


def sweep_specs(args: argparse.Namespace) -> list[SweepSpec]:
    """The sweeps ``gear-harness sweep`` asks for: up, down or both, over [from, to] (``ValueError`` on bad input;
    the problem's own parameter checks run when the sweep starts). With ``--no-continuation`` "both" is the
    up-sweep alone: the points do not depend on the order they are solved in."""
    from gear_harness.problems.gear_pair import gear_pair

    from ..studies.sweep import SweepSpec

    given = _fixed(args.param)
    values = gear_pair.values(**given)  # unknown names and bad values named, with what is allowed
    fixed = {key: values[key] for key in given}
    low, high = min(args.start, args.stop), max(args.start, args.stop)
    common = dict(fixed=fixed, settle_periods=args.settle, measured_periods=args.periods, method=args.method,
                  rtol=args.rtol, continuation=not args.no_continuation)
    specs = []
    if args.direction in ("up", "both"):
        specs.append(SweepSpec(low, high, args.step, "up", **common))
    if args.direction == "down" or (args.direction == "both" and not args.no_continuation):
        specs.append(SweepSpec(high, low, args.step, "down", **common))
    # without continuation the two directions are the same independent points: one sweep holds them
    return specs


def dynamics_command(args: argparse.Namespace) -> int:
    """``gear-harness dynamics``: run (or resume) the report's sweeps (side by side with ``--jobs``/``--executor``)
    and write results/gear-dynamics/report.md."""
    from ..studies.dynamics import run_dynamics, write_dynamics_report
    from ..studies.sweep import DEFAULT_SWEEP_DB

    check_jobs(args.jobs)
    check_executor(args)
    with executor_for(args) as executor:
        started = time.monotonic()
        run_dynamics(args.db or DEFAULT_SWEEP_DB, jobs=args.jobs, executor=executor)
        path = write_dynamics_report(args.db or DEFAULT_SWEEP_DB)
        print(f"wrote {path} ({time.monotonic() - started:.0f} s in all)")
        return 0

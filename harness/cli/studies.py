"""The commands of the studies wing (:mod:`gear_harness.studies`): ``gear-harness reproduce`` (a paper's study,
run and reported), ``sweep`` (the gear pair's mesh frequency Ω swept with continuation) and ``dynamics`` (the
frequency-response report). They read the options and print; the studies do the work."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Iterator, Sequence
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
from .run import PROGRESS_INTERVAL, all_unavailable, executor_for, progress_lines, progress_unit, summary

if TYPE_CHECKING:
    from ..studies.sweep import SweepPoint, SweepSpec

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


#: without a terminal, a progress line at least every this fraction of a run's points (so every point when there
#: are 10 or fewer), and after :data:`~gear_harness.cli.run.PROGRESS_INTERVAL` seconds without one
PROGRESS_FRACTION = 0.1


class PointProgress:
    """The progress of a run of sweep points on stderr, as ``run`` shows its cells': a tqdm bar on a terminal;
    otherwise (a log, a pipe) lines ``gear-harness: k/N points[, F not solved], S s elapsed``: one before the first
    solve, then one every :data:`PROGRESS_FRACTION` of the points or :data:`~gear_harness.cli.run.PROGRESS_INTERVAL`
    seconds, whichever comes first, and one at the last point. Called as ``on_progress(done, total)`` of
    :func:`gear_harness.studies.sweep.run_sweeps`; :meth:`point` is its ``on_point`` (it counts the points not
    solved). Nothing is shown when every point is stored already (``total`` 0). Several runs in a row (a study
    that calls ``run_sweeps`` more than once) add up: each ``done`` 0 starts one, whose points are added to the
    total, and ``k`` counts the points of all of them."""

    def __init__(self, tty: bool):
        self.tty = tty
        self.bar = None
        self.not_solved = 0
        self.start = self.last_time = time.monotonic()
        self.last_done = -1
        self.before = 0  # the points of the runs before this one
        self.current = 0  # the points done in this one

    def point(self, spec: SweepSpec, point: SweepPoint) -> None:
        if not point.ok:
            self.not_solved += 1

    def __call__(self, done: int, total: int) -> None:
        if done == 0:  # a run begins: the points done so far are its offset
            self.before += self.current
        self.current = done
        done, total = self.before + done, self.before + total
        if total == self.before and self.current == 0:  # nothing to solve in this run
            return
        if self.tty:
            if self.bar is None:
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit="point", dynamic_ncols=True, file=sys.stderr)
            elif self.bar.total != total:
                self.bar.total = total
            if self.not_solved:
                self.bar.set_postfix_str(f"{self.not_solved} not solved", refresh=False)
            self.bar.update(done - self.bar.n)
            return
        now = time.monotonic()
        every = max(1, math.ceil(total * PROGRESS_FRACTION))
        due = done - self.last_done >= every or now - self.last_time >= PROGRESS_INTERVAL
        if self.current == 0 or done == total or due:
            self.last_done, self.last_time = done, now
            failed = f", {self.not_solved} not solved" if self.not_solved else ""
            try:
                print(f"{PROG}: {done}/{total} points{failed}, {now - self.start:.0f} s elapsed", file=sys.stderr,
                      flush=True)
            except (OSError, ValueError):  # a closed stderr costs the progress lines, not the sweep
                pass

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


@contextlib.contextmanager
def point_progress() -> Iterator[PointProgress]:
    """A :class:`PointProgress` for stderr (a bar when it is a terminal), its bar closed however the block ends."""
    progress = PointProgress(sys.stderr.isatty())
    try:
        yield progress
    finally:
        progress.close()


def sweep_command(args: argparse.Namespace) -> int:
    """``gear-harness sweep``: run the sweeps of :func:`sweep_specs` (side by side with ``--jobs``/``--executor``),
    each point stored as it ends (a rerun resumes), and print what they found: per sweep its points, regimes and
    periods, and what the points not solved say; with both directions, where the branches part. Bad input (a
    ``ValueError``: a value out of range, too many points, :func:`sweep_specs`): exit 2, one line, before the
    store is opened. Progress on stderr as the points end (:class:`PointProgress`). A sweep that ends without all
    its points (a point's process killed, a worker lost) is named with its missing points, no conclusion is drawn
    from the branches, and the exit code is 1; a rerun solves only the missing points. A sweep with points not
    solved (a failed or diverged solve, a value the problem refuses) exits 1 too, after its summary, with one line:
    how many points are not solved and the first one's status and message (a rerun keeps them: they are the
    result of this method and setting)."""
    check_names([], [args.method])  # an unknown name is bad input, with the closest names
    check_jobs(args.jobs)
    check_executor(args)
    try:
        specs = sweep_specs(args)
        with executor_for(args) as executor:
            return _sweep(args, specs, executor)
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def _sweep(args: argparse.Namespace, specs: Sequence[SweepSpec], executor: Executor | None) -> int:
    from ..studies.dynamics import failure_text, period_text, regime_text, solved
    from ..studies.sweep import DEFAULT_SWEEP_DB, SweepStore, Unfinished, detect_jumps, run_sweeps

    unfinished: list[Unfinished] = []
    with SweepStore(args.db or DEFAULT_SWEEP_DB) as store, point_progress() as progress:
        results = run_sweeps(specs, db=store, jobs=args.jobs, executor=executor, on_unfinished=unfinished.append,
                             on_point=progress.point, on_progress=progress)
    for spec, points in zip(specs, results):
        ok = solved(points)
        total = len(spec.values())
        count = f"{len(points)} points" if len(points) == total else f"{len(points)} of {total} points (incomplete)"
        print(f"{spec.direction}-sweep {spec.parameter} {spec.start:g} → {spec.stop:g} step {spec.step:g}"
              f"{'' if spec.continuation else ' (each point from rest)'}: {count}, {len(ok)} ok; "
              f"regimes: {regime_text(points) or 'none'}; periods: {period_text(points) or 'none'}")
        failures = failure_text(points, spec.parameter)
        if failures:  # what a failed point's message says (a breach of the method contract, …), not just a count
            print(f"  not solved: {failures}")
    if unfinished:
        # a partial branch says nothing of where the branches part: no comparison, and the run has failed
        stopped = "; ".join(f"the {s.spec.direction}-sweep has {s.total - len(s.missing)} of {s.total} points "
                            f"({s.reason}), missing {s.missing_text()}" for s in unfinished)
        compared = ", so the branches are not compared" if len(results) == 2 else ""
        return error(f"incomplete: {stopped}{compared}; run the same command again to solve the missing points "
                     "(the stored ones are kept)", EXIT_FAILED)
    refusal = not_solved_text(specs, results)
    if len(results) == 2 and all(solved(points) for points in results):
        jumps = detect_jumps(*results)
        for j in jumps:
            print(f"branches part on Ω ∈ [{j.low:g}, {j.high:g}]"
                  + (f"; up-sweep jumps between {j.up_change.before:g} and {j.up_change.after:g}" if j.up_change
                     else "")
                  + (f"; down-sweep jumps between {j.down_change.before:g} and {j.down_change.after:g}"
                     if j.down_change else ""))
        if not jumps:
            print("the up- and down-sweep branches do not part (no hysteresis at this step"
                  f"{', on the solved points' if refusal else ''})")
    elif len(results) == 2:
        print("the branches are not compared: a branch has no solved point")
    return 0 if refusal is None else error(refusal, EXIT_FAILED)


def not_solved_text(specs: Sequence[SweepSpec], results: Sequence[Sequence[SweepPoint]]) -> str | None:
    """Why a sweep run failed when some of its points are not solved (status not ok: a failed, diverged or
    timed-out solve, an ``"invalid"`` value): ``"2 of 6 points not solved; the first, up-sweep Omega 0.6 (rk4 h 5):
    diverged: non-finite state at t=20; …"``; None when every point is solved."""
    bad = [(spec, p) for spec, points in zip(specs, results) for p in points if not p.ok]
    if not bad:
        return None
    total = sum(len(points) for points in results)
    spec, first = bad[0]
    setting = f"h {spec.h:g}" if spec.h is not None else f"rtol {spec.rtol:g}"
    return (f"{len(bad)} of {total} points not solved; the first, {spec.direction}-sweep {spec.parameter} "
            f"{first.value:g} ({spec.method} {setting}): {first.status}: {first.message or 'no message'}; a rerun "
            "keeps these points (they are what this method and setting give): try another --method, --rtol or --h")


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
    """The sweeps ``gear-harness sweep`` asks for: up, down or both, over [from, to]. ``ValueError`` naming the
    value and what is allowed: the parameters, ``--from`` and ``--to`` with the periods (the factory's checks, as
    ``run`` checks a problem's parameters), the spec's rules (:class:`SweepSpec`: rtol as ``run`` allows it, at
    most MAX_POINTS points, …) and the factory's checks of the last Ω swept
    (:func:`~gear_harness.studies.sweep_spec.check_ends`). With ``--no-continuation`` "both" is the
    up-sweep alone: the points do not depend on the order they are solved in."""
    from gear_harness.problems.gear_pair import gear_pair

    from ..studies.sweep import SweepSpec
    from ..studies.sweep_spec import DEFAULT_PARAMETER, check_ends

    given = _fixed(args.param)
    values = gear_pair.values(**given)  # unknown names and bad values named, with what is allowed
    fixed = {key: values[key] for key in given}
    periods = {"settle_periods": args.settle, "periods": args.periods}
    gear_pair.values(**fixed, **periods)  # the periods alone first: their own message, not one of an end's
    if args.periods < 2:  # the factory allows 1; a sweep's period detection needs two (SweepSpec.measured_periods)
        raise ValueError(f"periods={args.periods!r} is not allowed: a sweep measures at least 2 forcing periods a "
                         "point (--periods ≥ 2), to tell the period of the response")
    for name, value in (("from", args.start), ("to", args.stop)):
        if not math.isfinite(value):  # before min() and max(), which would drop a NaN
            raise ValueError(f"{name}={value!r} is not allowed: give a finite Omega > 0")
        try:  # the range's ends as run checks a parameter (Ω and the span it gives), before the spec counts points
            gear_pair.values(**{**fixed, DEFAULT_PARAMETER: value, **periods})
        except ValueError as exc:
            raise ValueError(f"--{name} {value!r}: {exc}") from None
    h = _step_for(args.method, getattr(args, "h", None))
    low, high = min(args.start, args.stop), max(args.start, args.stop)
    common = dict(fixed=fixed, settle_periods=args.settle, measured_periods=args.periods, method=args.method,
                  rtol=args.rtol, h=h, continuation=not args.no_continuation)
    specs = []
    if args.direction in ("up", "both"):
        specs.append(SweepSpec(low, high, args.step, "up", **common))
    if args.direction == "down" or (args.direction == "both" and not args.no_continuation):
        specs.append(SweepSpec(high, low, args.step, "down", **common))
    # without continuation the two directions are the same independent points: one sweep holds them
    for spec in specs:
        check_ends(spec)  # Ω, the periods and the span as run checks a problem's parameters: before any solve
    return specs


def _step_for(method: str, h: float | None) -> float | None:
    """The step a sweep of ``method`` takes: ``h`` for a fixed-step method (the ``fixed_step`` trait), which needs
    one; ``None`` for an adaptive one, which refuses one. ``ValueError`` naming the method and what is allowed. An
    unknown or unavailable method is left to the sweep (its points say why)."""
    from .. import registry

    try:
        fixed = registry.has_trait(registry.get_method(method), "fixed_step")
    except (KeyError, ValueError):
        return h
    if fixed and h is None:
        raise ValueError(f"--method {method} is a fixed-step method: give its step with --h (a number > 0, e.g. "
                         "--h 0.05)")
    if not fixed and h is not None:
        raise ValueError(f"--h {h!r} is not allowed with --method {method}: it chooses its own steps (use --rtol); "
                         "--h is for fixed-step methods")
    if h is not None and not (math.isfinite(h) and h > 0):
        raise ValueError(f"--h {h!r} is not allowed: the step must be a finite number > 0")
    return h


def _timing_round(done: int, rounds: int) -> None:
    """The progress of the comparison's interleaved timing, one line on stderr per round."""
    what = "warm-up" if done == 0 else f"round {done}/{rounds} done"
    print(f"{PROG}: timing the comparison's picks interleaved: {what}", file=sys.stderr, flush=True)


def dynamics_command(args: argparse.Namespace) -> int:
    """``gear-harness dynamics``: run (or resume) the report's sweeps (side by side with ``--jobs``/``--executor``,
    their progress on stderr as the points end: :class:`PointProgress`) and write results/gear-dynamics/report.md;
    when a sweep ends without all its points, no report, its missing points named and exit 1 (a rerun solves
    them)."""
    from ..studies.dynamics import run_dynamics, write_dynamics_report
    from ..studies.sweep import DEFAULT_SWEEP_DB, Unfinished, sweep_progress

    check_jobs(args.jobs)
    check_executor(args)
    unfinished: list[Unfinished] = []
    with executor_for(args) as executor:
        started = time.monotonic()
        with point_progress() as progress, sweep_progress(progress):  # run_sweeps reports to it
            run_dynamics(args.db or DEFAULT_SWEEP_DB, on_point=progress.point, jobs=args.jobs, executor=executor,
                         on_unfinished=unfinished.append, on_round=_timing_round)
        if unfinished:  # the report needs every point of every sweep
            return error(f"incomplete: {'; '.join(s.describe() for s in unfinished)}; no report written; run the "
                         "same command again to solve the missing points (the stored ones are kept)", EXIT_FAILED)
        path = write_dynamics_report(args.db or DEFAULT_SWEEP_DB)
        print(f"wrote {path} ({time.monotonic() - started:.0f} s in all)")
        return 0

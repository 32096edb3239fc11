"""The solver comparison on the gear pair's frequency response, over a ladder of settings per method.

The comparison (a part of ``results/gear-dynamics/report.md``, :mod:`gear_harness.studies.dynamics`) sweeps the
exact dead zone of the paper's example over :data:`COMPARISON_RANGE`, up and down, with every method of
:data:`LADDER_METHODS`, and holds each sweep pair to the engineer's rule against the :data:`REFERENCE_OPTIONS`
sweep (:func:`compare_with_reference`, :func:`rule_failures`). This module holds the three steps that answer
"which solver, at which setting?":

1. **The ladder** (:class:`LadderMethod`): per method a ladder of settings from loose to tight, the rtols of
   :data:`ADAPTIVE_RTOLS` for an adaptive method, the steps of :data:`FIXED_STEPS` for a fixed-step one.
2. **The pick** (:func:`walk_ladders`): each method's ladder is walked from its loosest setting and stops at
   the first setting that passes the rule; that setting, *the loosest passing one*, is the method's pick, taken
   as its cheapest adequate setting (a looser setting is cheaper but fails; a tighter one is not run, so one that
   happens to be cheaper is not looked for). A method that passes at no setting of its ladder has no pick. The
   walk runs a rung of every method still walking at once (side by side), and resumes from the sweep store.
3. **The timing** (:func:`time_picks`): the picks timed against each other in one run, interleaved as the
   runner's rounds are: each round solves every pick's :data:`TIMING_OMEGAS` points once (both branches, from
   the reference's stored start states, so every method solves the same problems) before the next round
   begins; BLAS/OpenMP pools held at one thread, the garbage collector off during a solve, one warm-up solve
   per pick first. A pick's cost is the median over the rounds of its round's summed solve seconds; the
   fastest pick is recommended, and another whose cost is inside the noise of it ties (:func:`is_tie`). The
   timing is stored beside the sweep store (:func:`timing_path`), for the report to read.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import socket
import statistics
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

from ..timing import limited_threads
from .sweep import (
    SweepPoint,
    SweepSpec,
    SweepStore,
    Unfinished,
    canonical,
    current_points,
    detect_jumps,
    run_sweeps,
    solve_point,
)

#: the comparison: the exact dead zone of the paper's example over the main resonance's hysteresis, both of its
#: jumps inside (the up-sweep's near 0.79, the down-sweep's near 0.53)
COMPARISON_RANGE = (0.5, 0.85)
COMPARISON_STEP = 0.01
COMPARISON_FIXED = {"backlash": "exact"}
#: the reference sweep: DOP853 at rtol 1e-10, restarted at every crossing of the kinks x = ±1
REFERENCE_LABEL = "reference: scipy-dop853, rtol 1e-10, restarted at the kinks"
REFERENCE_OPTIONS = {"method": "scipy-dop853", "rtol": 1e-10, "restart_at_switches": True}
#: the engineer's rule: a setting passes when it leaves no point unsolved, misclassifies no point (regime or
#: period), finds every jump of the reference at the reference's sweep step and no other, and stays within this
#: relative amplitude error of the reference on both branches
RECOMMEND_AMPLITUDE = 0.01
#: the ladders, loose to tight: the rtols of an adaptive method, the steps h of a fixed-step one
ADAPTIVE_RTOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
FIXED_STEPS = (0.1, 0.05, 0.02, 0.01)
#: the suffix of a label whose method is restarted at the kinks, beside the label without it
RESTARTED = ", restarted at the kinks"
#: the timing: the Ω of the points timed on each branch, the rounds, and the least median ratio that is not a tie
TIMING_OMEGAS = (0.6, 0.75)
TIMING_ROUNDS = 5
TIE_FLOOR = 0.05
#: the schema version of the stored timing (:func:`timing_path`)
TIMING_SCHEMA = 1


def rtol_text(rtol: float) -> str:
    """``1e-4`` for 0.0001 (one significant digit, as the ladder's rtols are written)."""
    return f"{rtol:.0e}".replace("e-0", "e-")


@dataclass(frozen=True)
class LadderMethod:
    """A method of the comparison and its ladder: the registered ``method``, restarted at the kinks or not
    (``restart_at_switches``, the ``<method>+restart`` form), and whether it is fixed-step (its ladder is
    :data:`FIXED_STEPS`, its setting the step h) or adaptive (:data:`ADAPTIVE_RTOLS`, its setting the rtol)."""

    method: str
    restart_at_switches: bool = False
    fixed_step: bool = False

    @property
    def label(self) -> str:
        """``"gear"``, ``"gear, restarted at the kinks"``."""
        return self.method + (RESTARTED if self.restart_at_switches else "")

    @property
    def settings(self) -> tuple[float, ...]:
        """The ladder, loose to tight."""
        return FIXED_STEPS if self.fixed_step else ADAPTIVE_RTOLS

    def setting_text(self, setting: float) -> str:
        """``"rtol 1e-4"``, or a step ``"h 0.05"``."""
        return f"h {setting:g}" if self.fixed_step else f"rtol {rtol_text(setting)}"

    def spec(self, setting: float, window: SweepSpec) -> SweepSpec:
        """The up-sweep of ``window`` (its range, step, problem and fixed parameters) with this method at
        ``setting``."""
        if setting not in self.settings:
            raise ValueError(f"{self.label}: setting {setting!r} is not on its ladder {self.settings}")
        chosen = {"h": setting} if self.fixed_step else {"rtol": setting}
        return dataclasses.replace(window, method=self.method, restart_at_switches=self.restart_at_switches,
                                   **chosen)


#: the methods compared: the adaptive codes, each stepping across the kinks and restarted at them where it can
#: be, and fixed-step methods (RK4 and two of the paper's rows)
LADDER_METHODS = (
    LadderMethod("gear"), LadderMethod("gear-python"), LadderMethod("gear", restart_at_switches=True),
    LadderMethod("cvode-bdf"), LadderMethod("cvode-bdf", restart_at_switches=True),
    LadderMethod("scipy-lsoda"), LadderMethod("scipy-lsoda", restart_at_switches=True),
    LadderMethod("scipy-dop853"), LadderMethod("scipy-dop853", restart_at_switches=True),
    LadderMethod("rk4", fixed_step=True), LadderMethod("gear-k", fixed_step=True),
    LadderMethod("state-space", fixed_step=True),
)


def comparison_window() -> SweepSpec:
    """The up-sweep of the comparison's range, step and fixed parameters (its method is set per rung)."""
    low, high = COMPARISON_RANGE
    return SweepSpec(low, high, COMPARISON_STEP, "up", fixed=COMPARISON_FIXED)


def reference_specs(window: SweepSpec | None = None) -> tuple[SweepSpec, SweepSpec]:
    """The reference's up- and down-sweep over ``window`` (default :func:`comparison_window`)."""
    up = dataclasses.replace(window or comparison_window(), **REFERENCE_OPTIONS)
    return up, up.reversed()


# ---------------------------------------------------------------------------------------------
# The rule
# ---------------------------------------------------------------------------------------------


def jump_points(up: Sequence[SweepPoint], down: Sequence[SweepPoint]) -> list[tuple[str, float]]:
    """Where each branch jumps: ("up", Ω after the jump) and ("down", …), from the hysteresis intervals."""
    out = []
    for j in detect_jumps(up, down):
        if j.up_change:
            out.append(("up", j.up_change.after))
        if j.down_change:
            out.append(("down", j.down_change.after))
    return out


def compare_with_reference(reference: tuple, candidate: tuple) -> dict:
    """How a method's sweep pair differs from the reference's: the error of each jump frequency (NaN: a jump
    of the reference it does not find; ``extra``: jumps it finds that the reference does not), the largest
    relative amplitude error along each branch, the points whose regime or period differ, the points not
    solved, and its cost (solve seconds, nfev)."""
    ref_jumps, jumps = jump_points(*reference), jump_points(*candidate)
    errors = []
    for branch, where in ref_jumps:
        mine = [w for b, w in jumps if b == branch]
        errors.append(min((abs(w - where) for w in mine), default=math.nan))
    extra = max(0, len(jumps) - sum(1 for e in errors if math.isfinite(e)))
    amplitude, misclassified, failed = {}, 0, 0
    for name, ref_branch, branch in zip(("up", "down"), reference, candidate):
        ref = {round(p.value, 9): p for p in ref_branch}
        worst = 0.0
        for p in branch:
            r = ref.get(round(p.value, 9))
            if p.status != "ok":
                failed += 1
                continue
            if r is None or r.status != "ok":
                continue
            worst = max(worst, abs(p.amplitude - r.amplitude) / max(r.amplitude, 1e-12))
            misclassified += int(p.regime != r.regime or p.period != r.period)
        amplitude[name] = worst
    points = (*candidate[0], *candidate[1])
    return {"jump_errors": errors, "extra_jumps": extra, "amplitude": amplitude, "misclassified": misclassified,
            "failed": failed, "wall": sum(p.wall_s for p in points if math.isfinite(p.wall_s)),
            "nfev": sum(p.nfev or 0 for p in points), "points": len(points)}


def rule_text(step: float = COMPARISON_STEP) -> str:
    """The engineer's rule, as the report states it."""
    return (f"no point unsolved, no point's contact regime or period other than the reference's, every jump of the "
            f"reference found at its sweep step (within {step / 2:g} in Ω) and no other jump, and the amplitude "
            f"within {RECOMMEND_AMPLITUDE:.0%} of the reference's at every point of both branches")


def rule_failures(c: dict, step: float = COMPARISON_STEP) -> list[str]:
    """Why a comparison (:func:`compare_with_reference`) fails the engineer's rule (:func:`rule_text`), one short
    reason each; ``[]`` when it passes."""
    out = []
    if c["failed"]:
        out.append(f"{c['failed']} not solved")
    if c["misclassified"]:
        out.append(f"{c['misclassified']} misclassified")
    missed = sum(1 for e in c["jump_errors"] if not math.isfinite(e))
    if missed:
        out.append(f"{missed} jump{'s' * (missed > 1)} not found")
    off = [e for e in c["jump_errors"] if math.isfinite(e) and e > step / 2]
    if off:
        out.append(f"jump off by {max(off):.2g}")
    if c["extra_jumps"]:
        out.append(f"{c['extra_jumps']} extra jump{'s' * (c['extra_jumps'] > 1)}")
    worst = max(c["amplitude"].values(), default=0.0)
    if not worst <= RECOMMEND_AMPLITUDE:
        out.append(f"amplitude off by {worst:.2g}")
    return out


# ---------------------------------------------------------------------------------------------
# The walk
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rung:
    """One setting of a method tried: its up-sweep spec, the comparison with the reference, why it fails the
    rule (empty: it passes)."""

    setting: float
    spec: SweepSpec
    comparison: dict
    failures: tuple[str, ...]

    @property
    def passed(self) -> bool:
        return not self.failures


@dataclass(frozen=True)
class Outcome:
    """A method's walk up its ladder: the rungs tried, loose to tight. ``pick``: the last rung when it passes
    (the loosest passing setting); ``None`` when the method passes nowhere on its ladder, or its walk stopped at a
    rung whose sweeps are unfinished (``unfinished``, the rung's setting; a rerun resumes it)."""

    method: LadderMethod
    rungs: tuple[Rung, ...]
    unfinished: float | None = None

    @property
    def pick(self) -> Rung | None:
        return self.rungs[-1] if self.rungs and self.rungs[-1].passed else None


#: gives the stored or computed points of each up-sweep spec and its reversal, ``(up, down)`` per spec, ``None``
#: for a spec whose sweeps are not complete
PointsOf = Callable[[Sequence[SweepSpec]], list[tuple[list, list] | None]]


def walk_ladders(methods: Sequence[LadderMethod], reference: tuple, points_of: PointsOf,
                 window: SweepSpec | None = None) -> list[Outcome]:
    """Walk every method's ladder from loose to tight (module docstring, step 2), a rung of every method still
    walking at once: ``points_of`` gets the up-sweep specs of those rungs and gives their sweep pairs; a method
    stops at its first rung that passes the rule, at a rung whose pair is ``None`` (unfinished), or at the end of
    its ladder. The outcomes, in the order of ``methods``."""
    window = window or comparison_window()
    rungs: dict[int, list[Rung]] = {i: [] for i in range(len(methods))}
    unfinished: dict[int, float] = {}
    walking = list(range(len(methods)))
    while walking:
        chosen = [(i, methods[i].settings[len(rungs[i])]) for i in walking]
        specs = [methods[i].spec(setting, window) for i, setting in chosen]
        still = []
        for (i, setting), spec, pair in zip(chosen, specs, points_of(specs)):
            if pair is None:
                unfinished[i] = setting
                continue
            c = compare_with_reference(reference, pair)
            rung = Rung(setting, spec, c, tuple(rule_failures(c, window.step)))
            rungs[i].append(rung)
            if not rung.passed and len(rungs[i]) < len(methods[i].settings):
                still.append(i)
        walking = still
    return [Outcome(m, tuple(rungs[i]), unfinished.get(i)) for i, m in enumerate(methods)]


def stored_points_of(store: SweepStore) -> PointsOf:
    """A :data:`PointsOf` that reads the stored, current points of ``store`` (``None`` for an incomplete pair)."""
    def points_of(specs: Sequence[SweepSpec]) -> list[tuple[list, list] | None]:
        out = []
        for up in specs:
            branches = []
            for spec in (up, up.reversed()):
                points = current_points(spec, store.points(spec))
                branches.append([points[i] for i in sorted(points)] if len(points) == len(spec.values()) else None)
            out.append(None if None in branches else tuple(branches))
        return out

    return points_of


def running_points_of(store: SweepStore, *, jobs: int = 1, executor: Executor | None = None,
                      on_point: Callable[[SweepSpec, SweepPoint], None] | None = None,
                      on_unfinished: Callable[[Unfinished], None] | None = None) -> PointsOf:
    """A :data:`PointsOf` that runs (or resumes) the sweeps of the specs side by side into ``store``
    (:func:`gear_harness.studies.sweep.run_sweeps`), ``None`` for a pair that ended unfinished."""
    def points_of(specs: Sequence[SweepSpec]) -> list[tuple[list, list] | None]:
        missed: list[Unfinished] = []

        def note(u: Unfinished) -> None:
            missed.append(u)
            if on_unfinished is not None:
                on_unfinished(u)

        both = [s for up in specs for s in (up, up.reversed())]
        branches = run_sweeps(both, db=store, on_point=on_point, jobs=jobs, executor=executor, on_unfinished=note)
        lost = {u.spec.key for u in missed}
        out = []
        for k, up in enumerate(specs):
            pair = (branches[2 * k], branches[2 * k + 1])
            done = all(canonical(s).key not in lost for s in (up, up.reversed()))
            out.append(pair if done else None)
        return out

    return points_of


# ---------------------------------------------------------------------------------------------
# The timing
# ---------------------------------------------------------------------------------------------


def timing_points(reference: tuple, omegas: Sequence[float] = TIMING_OMEGAS) -> list[tuple[str, int, float, tuple]]:
    """The points timed: ``(direction, index, Ω, start state)`` at each of ``omegas`` on both branches of the
    reference sweep pair, from the state the reference's point started at (its continued state). ``ValueError``
    when an Ω is not a value of the sweep, or the reference's point there is not solved."""
    out = []
    for direction, branch in zip(("up", "down"), reference):
        by_value = {round(p.value, 9): p for p in branch}
        for omega in omegas:
            p = by_value.get(round(omega, 9))
            if p is None or p.status != "ok":
                raise ValueError(f"timing point Ω={omega!r}: the reference's {direction}-sweep has "
                                 f"{'no such value' if p is None else 'no solved point there'}")
            out.append((direction, p.index, p.value, tuple(p.start_state) if p.continued else None))
    return out


def _timed_solve(spec: SweepSpec, point: tuple) -> tuple[float, str]:
    """One solve of a timing point, the garbage collector off: its solve seconds and status."""
    direction, index, value, start = point
    spec = spec if direction == spec.direction else spec.reversed()
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    try:
        solved = solve_point(spec, index, value, start)
    finally:
        if enabled:
            gc.enable()
    return solved.wall_s, solved.status


def time_picks(picks: Sequence[tuple[str, SweepSpec]], points: Sequence[tuple], rounds: int = TIMING_ROUNDS,
               thread_limit: int = 1, warm_up: bool = True,
               solve: Callable[[SweepSpec, tuple], tuple[float, str]] = _timed_solve,
               on_round: Callable[[int, int], None] | None = None) -> dict:
    """Time the ``picks`` (label, up-sweep spec) interleaved, here, serially: a warm-up solve of each pick's first
    point (``warm_up``), then ``rounds`` rounds, each solving every pick's ``points`` (:func:`timing_points`)
    once, pick after pick, before the next round begins; the BLAS/OpenMP pools at ``thread_limit`` threads.
    Gives the stored form (:func:`timing_path`): per label the seconds of each round (its points' solve seconds
    summed; NaN for a round in which a point did not solve), with the host, the rounds and the points.
    ``on_round(done, rounds)``: called with 0 before the warm-up, then after each round (for progress output)."""
    if not (isinstance(rounds, int) and rounds >= 1):
        raise ValueError(f"rounds={rounds!r} must be an integer ≥ 1")
    samples: dict[str, list[float]] = {label: [] for label, _ in picks}
    began = time.perf_counter()
    if on_round is not None:
        on_round(0, rounds)
    with limited_threads(thread_limit):
        if warm_up and points:
            for _, spec in picks:
                solve(spec, points[0])
        for done in range(1, rounds + 1):
            for label, spec in picks:
                total = 0.0
                for point in points:
                    seconds, status = solve(spec, point)
                    total = total + seconds if status == "ok" else math.nan
                samples[label].append(total)
            if on_round is not None:
                on_round(done, rounds)
    return {"schema": TIMING_SCHEMA, "host": socket.gethostname(), "rounds": rounds, "thread_limit": thread_limit,
            "points": [list(p[:3]) + [list(p[3]) if p[3] is not None else None] for p in points],
            "specs": {label: spec.key for label, spec in picks}, "samples": samples,
            "wall_s": time.perf_counter() - began, "when": time.strftime("%Y-%m-%d %H:%M")}


def is_tie(best: Sequence[float], other: Sequence[float]) -> bool:
    """Whether ``other``'s rounds are inside the noise of ``best``'s (both timed in the same rounds): its median
    is within :data:`TIE_FLOOR` of the best's, or in at least one round it was no slower than the best."""
    ratio = statistics.median(other) / statistics.median(best)
    return ratio <= 1 + TIE_FLOOR or any(o <= b for b, o in zip(best, other))


def timing_path(db: str | Path) -> Path:
    """Where the timing of the picks is stored: ``<db stem>-ladder-timing.json`` beside the sweep store."""
    db = Path(db)
    return db.with_name(f"{db.stem}-ladder-timing.json")


def run_ladder(db: str | Path, *, jobs: int = 1, executor: Executor | None = None,
               on_point: Callable[[SweepSpec, SweepPoint], None] | None = None,
               on_unfinished: Callable[[Unfinished], None] | None = None,
               methods: Sequence[LadderMethod] = LADDER_METHODS, window: SweepSpec | None = None,
               omegas: Sequence[float] = TIMING_OMEGAS, rounds: int = TIMING_ROUNDS,
               on_round: Callable[[int, int], None] | None = None) -> list[Outcome]:
    """Run (or resume) the comparison into the sweep store ``db``: the reference's sweeps, the walk up every
    ladder (:func:`walk_ladders`, rungs side by side with ``jobs``/``executor``), then, when every walk ended, the
    interleaved timing of the picks (:func:`time_picks`, serial), stored at :func:`timing_path` (atomically). The
    outcomes; nothing is timed when a sweep ended unfinished (given to ``on_unfinished``). ``on_round``: the
    timing's progress (:func:`time_picks`)."""
    from ..atomic import write_atomic

    window = window or comparison_window()
    with SweepStore(db) as store:
        run = running_points_of(store, jobs=jobs, executor=executor, on_point=on_point, on_unfinished=on_unfinished)
        (reference,) = run([reference_specs(window)[0]])
        if reference is None:
            return []
        outcomes = walk_ladders(methods, reference, run, window)
    if any(o.unfinished is not None for o in outcomes):
        return outcomes
    picks = [(o.method.label, o.pick.spec) for o in outcomes if o.pick is not None]
    timing = time_picks(picks, timing_points(reference, omegas), rounds, on_round=on_round)
    text = json.dumps(timing, indent=1) + "\n"
    write_atomic(timing_path(db), lambda t: t.write_text(text, encoding="utf-8"))
    return outcomes


# ---------------------------------------------------------------------------------------------
# The report's part
# ---------------------------------------------------------------------------------------------


def stored_ladder(db: str | Path, methods: Sequence[LadderMethod] = LADDER_METHODS,
                  window: SweepSpec | None = None) -> tuple[tuple, list[Outcome], dict | None]:
    """The reference's stored pair, the walks as the stored points give them, and the stored timing (``None``
    when there is none); ``ValueError`` when the reference or a rung the walk reaches is not stored whole and
    current."""
    window = window or comparison_window()
    with SweepStore(db) as store:
        read = stored_points_of(store)
        (reference,) = read([reference_specs(window)[0]])
        if reference is None:
            raise ValueError(f"the comparison's reference sweeps are not stored whole and current in {db}; run "
                             "`gear-harness dynamics` to finish them")
        outcomes = walk_ladders(methods, reference, read, window)
    for o in outcomes:
        if o.unfinished is not None:
            raise ValueError(f"the comparison's sweeps of {o.method.label} at {o.method.setting_text(o.unfinished)} "
                             f"are not stored whole and current in {db}; run `gear-harness dynamics` to finish them")
    path = timing_path(db)
    try:
        timing = json.loads(path.read_text(encoding="utf-8")) if path.exists() else None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"the comparison's timing {path} cannot be read ({exc}); delete it and run "
                         "`gear-harness dynamics` to time the picks again") from exc
    return reference, outcomes, timing


def _cost_text(c: dict) -> str:
    return f"{c['wall']:.1f} s, {c['nfev']} nfev"


def ladder_table(outcomes: Sequence[Outcome]) -> list[str]:
    """One row per method: each setting tried, loose to tight, with why it failed, and the pick."""
    lines = ["| method | settings tried, loose to tight (why each failed) | pick: the loosest passing setting | "
             "its largest amplitude error (up / down) | its sweeps' solve time as stored (not interleaved), nfev |",
             "|---|---|---|---|---|"]
    for o in outcomes:
        tried = "; ".join(f"{o.method.setting_text(r.setting)}: {'passes' if r.passed else ', '.join(r.failures)}"
                          for r in o.rungs) or "–"
        pick = o.pick
        if pick is None:
            lines.append(f"| {o.method.label} | {tried} | **passes nowhere on its ladder** | – | – |")
            continue
        a = pick.comparison["amplitude"]
        lines.append(f"| {o.method.label} | {tried} | **{o.method.setting_text(pick.setting)}** | "
                     f"{a['up']:.2g} / {a['down']:.2g} | {_cost_text(pick.comparison)} |")
    return lines


def recommendation(outcomes: Sequence[Outcome], timing: dict | None) -> list[str]:
    """The picks ranked by their interleaved median cost, and the recommendation: the fastest pick, with the
    picks that tie with it (:func:`is_tie`); or why there is none."""
    picks = {o.method.label: o for o in outcomes if o.pick is not None}
    nowhere = [o.method.label for o in outcomes if o.pick is None]
    never = f" Passing nowhere on its ladder (not recommended): {', '.join(nowhere)}." if nowhere else ""
    if not picks:
        return [f"No method passes the rule at any setting of its ladder.{never}"]
    expected = {label: o.pick.spec.key for label, o in picks.items()}
    if timing is None or timing.get("schema") != TIMING_SCHEMA or timing.get("specs") != expected:
        why = "not timed" if timing is None else "timed for other picks than these (or in another format)"
        return [f"The picks are {why}: run `gear-harness dynamics` to time them.{never}"]
    samples = {label: timing["samples"][label] for label in picks}
    medians = {label: statistics.median(s) for label, s in samples.items()}
    timed = sorted((label for label in picks if math.isfinite(medians[label])), key=lambda label: medians[label])
    untimed = [label for label in picks if label not in timed]
    if not timed:
        return [f"No pick solved every timing point in every round.{never}"]
    best = timed[0]
    ties = [label for label in timed[1:] if is_tie(samples[best], samples[label])]
    points = timing["points"]
    lines = [f"Timed interleaved in one run on {timing['host']} ({timing['when']}): {timing['rounds']} rounds, each "
             f"solving every pick's {len(points)} timing points once (Ω "
             f"{', '.join(sorted({f'{p[2]:g}' for p in points}))} on both branches, from the reference's start "
             f"states) before the next; BLAS at {timing['thread_limit']} thread; cost: the median over the rounds "
             f"of a round's summed solve seconds. A tie: a median within {TIE_FLOOR:.0%} of the fastest, or a round "
             "in which it was no slower.", "",
             "| rank | method at its pick | median [s] (rounds: min … max) | ratio to the fastest | |",
             "|---|---|---|---|---|"]
    for rank, label in enumerate(timed, 1):
        s = samples[label]
        note = "fastest" if label == best else ("tie" if label in ties else "")
        setting = picks[label].method.setting_text(picks[label].pick.setting)
        lines.append(f"| {rank} | {label}, {setting} | {medians[label]:.3g} ({min(s):.3g} … {max(s):.3g}) | "
                     f"{medians[label] / medians[best]:.2f} | {note} |")
    def pick_text(label: str) -> str:
        return f"{label} at {picks[label].method.setting_text(picks[label].pick.setting)}"

    sentence = (f"**For a gear engineer** (each method at its loosest setting that passes the rule, then the least "
                f"interleaved solve time): **{pick_text(best)}**, {medians[best]:.3g} s for the {len(points)} "
                f"timing points")
    if ties:
        tied = ", ".join(f"{pick_text(t)} ({medians[t] / medians[best]:.2f}×)" for t in ties)
        sentence += f"; it **ties** with {tied}, inside the timing noise"
    sentence += "."
    if untimed:
        sentence += f" Not timed (a timing point failed): {', '.join(untimed)}."
    return [*lines, "", sentence + never]


def restart_part(results: dict[str, dict]) -> list[str]:
    """With and without the restart at the kinks, per method that has both rows: what the restart changes in
    the largest amplitude error and in the cost (``results``: :func:`compare_with_reference` by label)."""
    pairs = [(label, label + RESTARTED) for label in results if label + RESTARTED in results]
    if not pairs:
        return []
    lines = ["", "With and without the restart at the kinks (`restart_at_switches`: the method's `<method>+restart` "
             "form stops at every crossing of x = ±1 and starts afresh from the state there, so that no step "
             "carries a kink), each form at its own pick:", "",
             "| method | largest amplitude error, stepping across → restarted | misclassified | solve time [s] "
             "(ratio) | nfev (ratio) |", "|---|---|---|---|---|"]
    for plain, restarted in pairs:
        a, b = results[plain], results[restarted]
        lines.append(f"| {plain} | {max(a['amplitude'].values()):.2g} → {max(b['amplitude'].values()):.2g} | "
                     f"{a['misclassified']} → {b['misclassified']} | {a['wall']:.1f} → {b['wall']:.1f} "
                     f"({b['wall'] / a['wall'] if a['wall'] else math.nan:.2g}×) | {a['nfev']} → {b['nfev']} "
                     f"({b['nfev'] / a['nfev'] if a['nfev'] else math.nan:.2g}×) |")
    return lines


def comparison_part(reference: tuple, outcomes: Sequence[Outcome], timing: dict | None,
                    window: SweepSpec | None = None) -> list[str]:
    """The report's solver comparison: the rule, each method's ladder and pick, the reference's cost, the timing
    of the picks and the recommendation."""
    window = window or comparison_window()
    ref_jumps = jump_points(*reference)
    ref_cost = compare_with_reference(reference, reference)
    rtols = ", ".join(rtol_text(r) for r in ADAPTIVE_RTOLS)
    ladders = f"rtol {rtols} for an adaptive method, h {', '.join(f'{h:g}' for h in FIXED_STEPS)} for a fixed-step one"
    lines = ["## Which solver gets the frequency response right, and how fast?", "",
             f"The exact dead zone of the paper's example over Ω = {window.start:g} … {window.stop:g} in steps of "
             f"{window.step:g}, up and down, each method against the {REFERENCE_LABEL} "
             f"({ref_cost['wall']:.1f} s, {ref_cost['nfev']} nfev, {ref_cost['failed']} not solved). The reference's "
             "jumps: " + (", ".join(f"{b}-sweep at Ω = {w:g}" for b, w in ref_jumps) or "none") + ".", "",
             f"**The rule** a setting must pass: {rule_text(window.step)}. Each method's ladder ({ladders}) is "
             "walked from loose to tight and stops at the first setting that passes: the method's pick is its "
             "**loosest passing setting**, taken as its cheapest adequate one (every looser setting failed; the "
             "tighter ones are not run, so a tighter setting that happens to be cheaper would not be seen).", "",
             *ladder_table(outcomes)]
    lines += restart_part({o.method.label: o.pick.comparison for o in outcomes if o.pick is not None})
    return [*lines, "", *recommendation(outcomes, timing), ""]


__all__ = [
    "ADAPTIVE_RTOLS", "COMPARISON_FIXED", "COMPARISON_RANGE", "COMPARISON_STEP", "FIXED_STEPS", "LADDER_METHODS",
    "RECOMMEND_AMPLITUDE", "REFERENCE_LABEL", "REFERENCE_OPTIONS", "RESTARTED", "TIE_FLOOR", "TIMING_OMEGAS",
    "TIMING_ROUNDS", "LadderMethod", "Outcome", "PointsOf", "Rung", "compare_with_reference", "comparison_part",
    "comparison_window", "is_tie", "jump_points", "ladder_table", "recommendation", "reference_specs",
    "restart_part", "rtol_text", "rule_failures", "rule_text", "run_ladder", "running_points_of", "stored_ladder",
    "stored_points_of", "time_picks", "timing_path", "timing_points",
]

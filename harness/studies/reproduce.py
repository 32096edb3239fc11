"""A study: a paper's method comparison, run and reported whole (``gear-harness reproduce <study>``).

A :class:`Study` is a fixed list of :class:`Stage` s, each an ordinary run of the harness (a problems ×
methods matrix over tolerances and steps, with its own limits), and a writer that turns the stored rows of
those stages into one report. Running a study is resumable like any run: finished cells are kept in the
store, so a second ``reproduce`` only writes the report again. The methods of a stage are the built-in
ones (those the gear-harness distribution registers): an installed plugin never enters a study.

A study is given to :func:`run_study` and :func:`write_study_report`; which studies there are, by name, is
:mod:`gear_harness.studies.catalog`'s (this module knows none of them). The one study today is
:data:`gear_harness.studies.paper.WANG_WEN_2006` (``make reproduce``): every row of the paper's Table 1 beside
our measurement, the work-precision question the table is meant to answer, its Figure 3 and a verdict on each
claim, derived from the rows.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .. import registry

#: the distribution whose methods are "built in" (a study runs only those)
BUILTIN_DISTRIBUTION = "gear-harness"
#: the timing rounds of a stage unless it says otherwise: each cell's repeats and budget are shared over them
STUDY_ROUNDS = 3


def builtin_methods() -> list[str]:
    """The methods gear-harness itself registers, sorted (installed plugins and run-time registrations
    left out)."""
    return sorted(name for name in registry.methods()
                  if (registry.distribution("method", name) or "").split(" ")[0] == BUILTIN_DISTRIBUTION)


@dataclass(frozen=True)
class Stage:
    """One run of a study: ``problems`` (specs) × ``methods`` over ``rtols`` (adaptive methods) and
    ``steps`` (fixed-step ones), each cell with ``time_limit`` seconds per solve and ``max_steps`` steps,
    timed up to ``repeats`` times within ``time_budget`` seconds, shared over ``rounds`` interleaved timing
    rounds (:class:`gear_harness.runner.RunOptions`: every cell of the stage is timed once in a round before the
    next round begins, so a change of load falls on all of them alike). ``methods`` None: every built-in method
    but those in ``exclude``. ``why`` says in the report what the stage is for."""

    name: str
    problems: tuple[str, ...]
    rtols: tuple[float, ...]
    steps: tuple[float, ...]
    why: str
    methods: tuple[str, ...] | None = None
    exclude: tuple[str, ...] = ()
    time_limit: float = 60.0
    max_steps: int = 1_000_000
    repeats: int = 5
    time_budget: float = 1.0
    rounds: int = STUDY_ROUNDS

    def method_names(self) -> list[str]:
        """The methods this stage runs here: its own list, or the built-in ones but ``exclude``."""
        if self.methods is not None:
            return list(self.methods)
        return [m for m in builtin_methods() if m not in self.exclude]

    def matrix(self):
        from ..runner import Matrix

        return Matrix(problems=list(self.problems), methods=self.method_names(), rtols=list(self.rtols),
                      steps=list(self.steps))

    def options(self, memory_limit: int | None = None):
        from ..runner import RunOptions

        return RunOptions(repeats=self.repeats, time_budget=self.time_budget, time_limit=self.time_limit,
                          max_steps=self.max_steps, memory_limit=memory_limit, rounds=self.rounds)

    def settings_text(self) -> str:
        """The stage's axes and limits in one line, for the report."""
        rtols = ", ".join(f"{r:g}" for r in self.rtols)
        steps = ", ".join(f"{h:g}" for h in self.steps)
        axes = [f"rtol ∈ {{{rtols}}} (atol: each problem's suggestion)" if rtols else "",
                f"h ∈ {{{steps}}}" if steps else ""]
        return (", ".join(a for a in axes if a) + "; at most "
                f"{self.time_limit:g} s and {self.max_steps:g} steps per solve; up to {self.repeats} timing runs "
                f"in {self.time_budget:g} s" + (f", shared over {self.rounds} rounds interleaved over the stage's "
                                               "cells, each round after one warm-up" if self.rounds > 1 else
                                               " after one warm-up") + ", BLAS at one thread")


@dataclass(frozen=True)
class Study:
    """A named list of stages and the function that writes its report from their rows:
    ``write(study, frames, out_dir, db) -> Path`` with ``frames`` the current rows of each stage by name."""

    name: str
    title: str
    stages: tuple[Stage, ...]
    write: Callable[..., Path] = field(repr=False)
    summary: str = ""

    def stage(self, name: str) -> Stage:
        return next(s for s in self.stages if s.name == name)


def stage_rows(stage: Stage, db: str | Path | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The stored rows of ``stage``'s cells: ``(current, stale)`` (stale: computed from other definitions
    than today's, see :func:`gear_harness.report.stale_reasons`)."""
    from ..report import stale_reasons
    from ..store import DEFAULT_DB, Store

    keys = [cell.key for cell in stage.matrix().cells()]
    with Store(db or DEFAULT_DB, readonly=True) as store:
        frame = store.frame(keys=keys)
    if not frame.empty:
        stale = stale_reasons(frame) != ""
        frame, old = frame[~stale], frame[stale]
    else:
        old = frame
    frame.attrs["cells"] = len(keys)  # the stage's cell count, for the report (building the cells builds problems)
    return frame, old


def run_study(study: Study, db: str | Path | None = None, *, jobs: int = 1, force: bool = False,
              memory_limit: int | None = None, progress: bool = False,
              on_stage: Callable[[Stage, int], None] | None = None,
              on_progress: Callable[[int, int], None] | None = None) -> dict[str, pd.DataFrame]:
    """Run every stage of ``study`` into the store at ``db`` (finished cells are kept unless ``force``) and
    return each stage's rows by name. ``on_stage(stage, cells)`` is called before each stage."""
    from ..runner import run_matrix

    frames = {}
    for stage in study.stages:
        matrix = stage.matrix()
        if on_stage is not None:
            on_stage(stage, len(matrix.cells()))
        started = time.monotonic()
        frame = run_matrix(matrix, db=db, options=stage.options(memory_limit), jobs=jobs, force=force,
                           progress=progress, on_progress=on_progress)
        frame.attrs["seconds"] = time.monotonic() - started
        frames[stage.name] = frame
    return frames


def write_study_report(study: Study, db: str | Path | None = None,
                       results_dir: str | Path = "results") -> Path:
    """Write ``<results_dir>/<study.name>/report.md`` (and its figures) from the stored rows of the study's
    stages; ``ValueError`` when a stage has no current rows (run the study first)."""
    frames = {}
    for stage in study.stages:
        current, _ = stage_rows(stage, db)
        if current.empty:
            raise ValueError(f"stage {stage.name!r} of study {study.name!r} has no current rows in the store "
                             f"{db or 'results/harness.sqlite'}: run `gear-harness reproduce {study.name}` first")
        frames[stage.name] = current
    out_dir = Path(results_dir) / study.name
    return study.write(study, frames, out_dir, db)


def stage_summary(frames: dict[str, pd.DataFrame], stages: Sequence[Stage]) -> list[str]:
    """A markdown table of what each stage ran: problems, methods, settings and the rows' statuses."""
    lines = ["| stage | problems | methods | settings | rows (of the stage's cells) | statuses |",
             "|---|---|---|---|---|---|"]
    for stage in stages:
        frame = frames.get(stage.name, pd.DataFrame())
        statuses = ", ".join(f"{n} {s}" for s, n in frame["status"].value_counts().items()) if not frame.empty else ""
        methods = frame["method"].nunique() if not frame.empty else 0
        cells = frame.attrs.get("cells") if "cells" in frame.attrs else len(stage.matrix().cells())
        count = f"{len(frame)} of {cells}" + ("" if len(frame) == cells else " (**some missing**: run again)")
        lines.append(f"| {stage.name} | {', '.join(f'`{p}`' for p in stage.problems)} | {methods} | "
                     f"{stage.settings_text()} | {count} | {statuses} |")
    return lines

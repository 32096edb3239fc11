"""Timing a cell: the thread pools held, the timed runs of a round, and the timing columns of a row over its rounds.

A round of timing runs (:func:`timed_runs`) is an optional warm-up, then guarded solves with the garbage
collector off, until the round's share of the repeats and the time budget is used (:func:`round_share`); the BLAS
and OpenMP pools are held at the run's ``thread_limit`` (:func:`limited_threads`). It gives a
:class:`TimingRound`; :func:`timing_columns` turns samples into a row's columns, and :func:`add_round` adds a later
round to a row (:func:`rounds_left`, :func:`later_round_warm_up`).
"""

from __future__ import annotations

import contextlib
import functools
import gc
import json
import os
import socket
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .core import Method, Problem, Request, Status
from .instrument import CallCounter
from .options import RunOptions
from .solve import guarded_solve, short

#: the environment variables that size the BLAS and OpenMP pools of a library loaded (or a process started) after
#: they are set; the pools already loaded are limited through threadpoolctl
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def round_share(options: RunOptions, planned: int, number: int) -> tuple[int, float]:
    """``(repeats, seconds)`` for timing round ``number`` (1-based) of ``planned``: ``options.repeats`` shared as
    evenly as the rounds allow (the first rounds take the remainder; at least one run each) and an equal share
    of ``options.time_budget``."""
    base, extra = divmod(options.repeats, planned)
    return max(1, base + (1 if number <= extra else 0)), options.time_budget / planned


@functools.cache
def pools():
    """This process's ``threadpoolctl.ThreadpoolController``: the BLAS and OpenMP pools loaded, found once
    (finding them reads every loaded library, tens of milliseconds) by the process that forks the cells
    (:func:`gear_harness.cell.run_cell_isolated`), so that each child inherits it. A pool loaded later is not in
    it: the environment variables of :func:`limited_threads` size it as it loads."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextlib.contextmanager
def limited_threads(limit: int | None):
    """The block with the BLAS and OpenMP pools of this process held at ``limit`` threads (threadpoolctl, on
    the pools of :func:`pools`) and :data:`THREAD_ENV` set to ``limit`` for the libraries loaded, and the
    processes started, within it; all restored on leaving it. ``None``: nothing is changed."""
    if limit is None:
        yield
        return
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    os.environ.update({name: str(limit) for name in THREAD_ENV})
    try:
        with pools().limit(limits=limit):
            yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def pool_threads() -> int | None:
    """The most threads a BLAS or OpenMP pool of :func:`pools` may use now; ``None`` when there is none, or
    threadpoolctl cannot tell."""
    try:
        return max((int(pool["num_threads"]) for pool in pools().info()), default=None)
    except Exception:  # noqa: BLE001 - provenance is never a reason to lose a row
        return None


@dataclass(frozen=True)
class TimingRound:
    """What one timing round of a cell gave: the wall and CPU seconds of each timed solve in the order taken,
    the most threads a BLAS/OpenMP pool had after them (:func:`pool_threads`) and the machine that took them;
    or, with no samples, ``message``: why the round gave none (``interrupted``: it was killed from outside or
    its executor lost it, and a resumed run runs it again)."""

    walls: tuple[float, ...] = ()
    cpus: tuple[float, ...] = ()
    blas_threads: int | None = None
    host: str = ""
    message: str = ""
    interrupted: bool = False


def timed_runs(method: Method, problem: Problem, counter: CallCounter, request: Request, options: RunOptions,
               share: tuple[int, float], warm_up: bool) -> TimingRound:
    """One round of timing runs: a warm-up when ``warm_up``, then timed solves until ``share`` (``(repeats,
    seconds)``, :func:`round_share`) is used (at least one); the first that does not end ok ends the round
    without samples."""
    repeats, budget = share
    walls: list[float] = []
    cpus: list[float] = []
    if warm_up:
        guarded_solve(method, problem, counter, request, options.time_limit)
    started = time.perf_counter()
    gc_was_enabled = gc.isenabled()
    try:
        while len(walls) < repeats and (not walls or time.perf_counter() - started < budget):
            gc.collect()
            gc.disable()
            c0, w0 = time.process_time(), time.perf_counter()
            solution = guarded_solve(method, problem, counter, request, options.time_limit)
            w1, c1 = time.perf_counter(), time.process_time()
            if gc_was_enabled:
                gc.enable()
            if solution.status is not Status.OK:
                return TimingRound(blas_threads=pool_threads(), host=socket.gethostname(),
                                   message=short(f"a timing run ended with {solution.status}: {solution.message}"))
            walls.append(w1 - w0)
            cpus.append(c1 - c0)
    finally:
        if gc_was_enabled:
            gc.enable()
    return TimingRound(tuple(walls), tuple(cpus), pool_threads(), socket.gethostname())


def timing_columns(walls: Sequence[float], cpus: Sequence[float]) -> dict[str, Any]:
    """The timing columns of a row from every sample it holds: median, minimum and interquartile range of the
    wall seconds, median CPU seconds, their count (``repeats``), and the samples themselves as JSON lists."""
    q1, q3 = np.percentile(walls, [25, 75])
    return {
        "wall_median": statistics.median(walls),
        "wall_min": min(walls),
        "wall_iqr": float(q3 - q1),
        "cpu_median": statistics.median(cpus),
        "repeats": len(walls),
        "timer": "perf_counter",
        "wall_samples": json.dumps([float(w) for w in walls]),
        "cpu_samples": json.dumps([float(c) for c in cpus]),
    }


def first_round_columns(timing: TimingRound, options: RunOptions) -> dict[str, Any]:
    """The columns round 1 gives a row: its samples as :func:`timing_columns`, ``rounds`` 1 of ``rounds_planned``
    (``options.rounds``), ``blas_threads``; or the ``timing_message`` of a round that gave none."""
    if timing.message:
        return {"timing_message": timing.message, "blas_threads": timing.blas_threads}
    return {**timing_columns(timing.walls, timing.cpus), "rounds": 1, "rounds_planned": options.rounds,
            "blas_threads": timing.blas_threads}


def rounds_left(row: dict[str, Any]) -> int:
    """How many timing rounds ``row`` has still to run: its ``rounds_planned`` less the ``rounds`` it holds, for
    an ok row with samples and no ``timing_message``; 0 for any other (a row made before rounds included)."""
    rounds, planned = row.get("rounds"), row.get("rounds_planned")
    if row.get("status") != str(Status.OK) or row.get("timing_message") or not rounds or not planned:
        return 0
    return max(0, int(planned) - int(rounds))


def add_round(row: dict[str, Any], timing: TimingRound, number: int) -> dict[str, Any]:
    """``row`` (ok, holding rounds 1 to ``number`` - 1) with round ``number``'s samples added and its timing
    columns computed over all of them, ``blas_threads`` the most of every round's. A round without samples, or
    one timed on another machine than the row's (timings of two machines are never mixed), leaves the samples
    as they are and says why in ``timing_message``, which ends the row's rounds. An interrupted round is
    :func:`gear_harness.runner.execute`'s to handle (the row is left as it is, for a resumed run to go on)."""
    where = f"timing round {number} of {row['rounds_planned']}"
    kept = f"the samples of round{'s 1 to' if number > 2 else ''} {number - 1} are kept"
    if timing.message:
        return {**row, "timing_message": short(f"{where}: {timing.message}; {kept}")}
    if timing.host != row.get("host"):
        return {**row, "timing_message": short(f"{where} ran on {timing.host!r}, the earlier rounds on "
                                               f"{row.get('host')!r}: its samples are left out (the timings of "
                                               f"two machines are not mixed); {kept}")}
    walls = json.loads(row["wall_samples"]) + list(timing.walls)
    cpus = json.loads(row["cpu_samples"]) + list(timing.cpus)
    threads = [t for t in (row.get("blas_threads"), timing.blas_threads) if t is not None]
    return {**row, **timing_columns(walls, cpus), "rounds": number, "blas_threads": max(threads, default=None)}


def needs_warm_up(seconds: float, options: RunOptions) -> bool:
    """Whether a solve that took ``seconds`` is timed after a warm-up: one that takes half the time budget or
    more is not (a warm-up would double its cost, and what it warms is small beside it)."""
    return seconds < options.time_budget / 2


def later_round_warm_up(row: dict[str, Any], options: RunOptions) -> bool:
    """Whether a later timing round of ``row`` begins with a warm-up: in a fresh process, when its solve is short
    (:func:`needs_warm_up`, on its median so far) or its method has a set-up of its own (``setup_s``: a compiled
    integrator, kept per process, which the first solve would otherwise pay)."""
    return needs_warm_up(row["wall_median"], options) or row.get("setup_s") is not None

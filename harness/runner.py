"""Running the matrix problems × methods × settings, one isolated cell at a time.

A *cell* is one (problem with its parameters, method, setting). For each cell the runner does

1. an **accuracy run**: the solve with ``t_eval`` (the trajectory grid) and the events of the problem's
   quantities of interest; the metrics of :mod:`gear_harness.metrics` come from it;
2. **timing runs** with error computation off (no grid, no events): one warm-up, then repeats until
   ``repeats`` runs or ``time_budget`` seconds, whichever comes first (at least one); median, minimum
   and interquartile range of the wall time (``time.perf_counter``) and the median CPU time
   (``time.process_time``) are recorded with the repeat count and every sample (``wall_samples``,
   ``cpu_samples``). The garbage collector is off while a run is timed, and the BLAS and OpenMP pools
   are held at ``thread_limit`` threads (one by default) in every solve of the cell (:func:`limited_threads`).

With ``rounds`` R > 1 the timing is interleaved over the matrix, as asv does: round 1 is the cell's run
above with its share of the repeats and the budget (:func:`round_share`); once every cell has had its
round 1, round 2 times again each cell whose row is ok, in the same order, each in a process of its own
(a warm-up unless the solve is long, :func:`later_round_warm_up`, then its share), and so on to round R.
A change of load on the machine then falls on the samples of every cell alike, instead of on the cells
that happened to run during it. Each round's samples are added to the row (:func:`add_round`), which is
handed on (stored) after every round, so a finished round is never lost; a later round that fails keeps
the row with a ``timing_message``.

Every cell is isolated: by default it runs in a forked child process, so an exception, a NaN, a step
limit, a time limit or even a crash of a C extension becomes a row with a status and a message, and the
run goes on. The cells are dispatched through a ``concurrent.futures.Executor`` (serial by default, the
best for timing; ``jobs > 1`` runs that many cells at once), so another engine can be plugged in
(:mod:`gear_harness.executors`: Dask distributed).
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import gc
import json
import math
import multiprocessing
import os
import signal
import socket
import statistics
import threading
import time
import traceback
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import metrics, references
from .core import Counters, Method, Problem, Reference, Request, Setting, Solution, Status
from .fingerprint import (
    CurrentFingerprints,
    Fingerprints,
    changed,
    definition_hashes,
    reference_identity_of,
    unbuilt_fingerprint,
)
from .instrument import CallCounter, CellTimeout, instrument
from .interpolate import hermite_dense, locate_events
from .registry import Unavailable, available_problem_factory, distribution, get_method, get_problem, parse_spec
from .text import clean_text

#: seconds a killed child is given to go before it is killed for good
KILL_GRACE = 5.0
#: distinct warning messages kept in a row
MAX_WARNINGS = 5
#: the longest wait the platform can do: ``Connection.poll`` and ``select`` take milliseconds in a C int
MAX_WAIT = min(threading.TIMEOUT_MAX, (2**31 - 1) / 1000.0)
#: the most timing runs a cell may be asked for (the time budget ends them sooner anyway)
MAX_REPEATS = 10_000
#: the most timing rounds a run may be asked for (each is a process per cell)
MAX_ROUNDS = 100
#: the environment variables that size the BLAS and OpenMP pools of a library loaded (or a process started) after
#: they are set; the pools already loaded are limited through threadpoolctl
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: the smallest memory limit a cell may be given: Python with NumPy and SciPy loaded needs about this much
MIN_MEMORY_LIMIT = 2**30
#: the share of the machine's memory the cells in flight may take together, by default
MEMORY_SHARE = 0.75
#: the environment variable that turns :data:`FREEZE_BEFORE_FORK` off ("0") or on (anything else), read at import
#: (so that it reaches processes that import the runner themselves, such as Dask workers)
FREEZE_ENV = "GEAR_HARNESS_GC_FREEZE"
#: whether :func:`_in_child` calls ``gc.freeze()`` right before it forks a cell's (or a reference's) child and
#: ``gc.unfreeze()`` in the parent right after: the child starts with the parent's objects in the collector's
#: permanent generation, so its collections (one before each timing run) neither walk them nor write their GC
#: headers, which would copy the parent's memory pages into the child (copy-on-write); the parent collects as
#: before. It changes no result, only the cost of starting and timing a cell (results/benchmarks/executors.md).
FREEZE_BEFORE_FORK = os.environ.get(FREEZE_ENV, "1").strip() != "0"


def physical_memory() -> int | None:
    """Bytes of physical memory of this machine, or ``None`` when the platform does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def default_memory_limit(jobs: int = 1) -> int | None:
    """The address space each cell's process may take by default: :data:`MEMORY_SHARE` of the machine's
    memory shared by ``jobs`` cells, or ``None`` (no limit) when the machine's memory is unknown."""
    total = physical_memory()
    return None if total is None else max(MIN_MEMORY_LIMIT, int(MEMORY_SHARE * total / max(1, jobs)))


def _is_int(value: Any) -> bool:
    """An integer, not a bool."""
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class RunOptions:
    """How cells are run. ``time_limit`` bounds each single solve (seconds); ``repeats`` is the largest
    number of timing runs and ``time_budget`` the seconds they may take together; ``max_steps`` is
    passed to every method; ``isolate`` runs each cell in a child process (turn off only to debug).
    ``memory_limit``: bytes of address space a cell's process may add to what it has when it starts
    (``RLIMIT_AS`` set to the two together; a cell past it fails with "memory limit"); ``None`` takes
    :func:`default_memory_limit`, ``0`` sets no limit. Only an isolated cell is limited.

    ``rounds``: how many interleaved timing rounds the repeats and the budget are shared over (see the module
    docstring; 1: every cell timed at once after its accuracy run). ``thread_limit``: the threads the BLAS and
    OpenMP pools may use in a cell's solves (:func:`limited_threads`); ``None`` leaves them as they are (to time
    threaded BLAS). Each row records it, and the most threads a pool had while it was timed (``blas_threads``).

    The limits must fit what the platform can wait for: the hard limit (:attr:`hard_limit`) at most
    :data:`MAX_WAIT` seconds."""

    repeats: int = 5
    time_budget: float = 2.0
    time_limit: float = 120.0
    max_steps: int = 1_000_000
    isolate: bool = True
    memory_limit: int | None = None
    rounds: int = 1
    thread_limit: int | None = 1

    def __post_init__(self) -> None:
        if not (_is_int(self.repeats) and 1 <= self.repeats <= MAX_REPEATS):
            raise ValueError(f"repeats={self.repeats!r} is not allowed: it must be an integer with "
                             f"1 ≤ repeats ≤ {MAX_REPEATS}")
        if not (_is_int(self.rounds) and 1 <= self.rounds <= MAX_ROUNDS):
            raise ValueError(f"rounds={self.rounds!r} is not allowed: it must be an integer with "
                             f"1 ≤ rounds ≤ {MAX_ROUNDS}")
        if self.thread_limit is not None and not (_is_int(self.thread_limit) and self.thread_limit >= 1):
            raise ValueError(f"thread_limit={self.thread_limit!r} is not allowed: it must be an integer ≥ 1, or None "
                             "(the BLAS and OpenMP pools left as they are)")
        for name in ("time_budget", "time_limit"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
                    and math.isfinite(value)):
                raise ValueError(f"{name}={value!r} must be a finite number > 0")
        if self.hard_limit > MAX_WAIT:
            most = (MAX_WAIT - 30.0 - self.time_budget) / 2.0
            raise ValueError(
                f"time_limit={self.time_limit!r} with time_budget={self.time_budget!r} is more than this platform "
                f"can wait for (2 × time_limit + time_budget + 30 s must be ≤ {MAX_WAIT:.0f} s); "
                + (f"allowed: time_limit ≤ {most:.0f}" if most > 0 else f"allowed: time_budget < {MAX_WAIT - 30:.0f}")
            )
        if not (_is_int(self.max_steps) and self.max_steps >= 1):
            raise ValueError(f"max_steps={self.max_steps!r} must be an integer ≥ 1")
        if self.memory_limit is not None and not (
            _is_int(self.memory_limit) and (self.memory_limit == 0 or self.memory_limit >= MIN_MEMORY_LIMIT)
        ):
            raise ValueError(f"memory_limit={self.memory_limit!r} must be 0 (no limit) or an integer number of "
                             f"bytes ≥ {MIN_MEMORY_LIMIT} ({MIN_MEMORY_LIMIT / 2**30:g} GiB)")

    @property
    def hard_limit(self) -> float:
        """Seconds after which a cell's child process is killed: accuracy run, warm-up and timing (a later timing
        round: its warm-up and its timing)."""
        return 2.0 * self.time_limit + self.time_budget + 30.0


@dataclass(frozen=True)
class Cell:
    """One point of the matrix. ``params`` are the problem's parameters as given (strings allowed)."""

    problem: str
    params: tuple[tuple[str, Any], ...]
    method: str
    setting: Setting

    @property
    def key(self) -> str:
        """A canonical identity of the cell: the same cell always has the same key."""
        return json.dumps(
            {"problem": self.problem, "params": dict(self.params), "method": self.method, **self.setting.as_dict()},
            sort_keys=True,
            default=str,
        )


@dataclass(frozen=True)
class Matrix:
    """What to run: problem specs (``"name"`` or ``"name:key=value,…"``), method names, the relative
    tolerances of adaptive methods, the steps of fixed-step ones, and an optional fixed ``atol``."""

    problems: Sequence[str]
    methods: Sequence[str]
    rtols: Sequence[float] = (1e-4, 1e-6, 1e-8, 1e-10)
    steps: Sequence[float] = (1e-2, 1e-3)
    atol: float | None = None

    def cells(self) -> list[Cell]:
        """Every cell, once; an unloadable method still gets its rows (they will say ``unavailable``).

        A cell holds the problem's parameters as the problem resolved them (converted, defaults filled
        in), so ``pendulum`` and ``pendulum:rate=0.3`` are the same cell. A bad spec raises ``ValueError``.
        """
        cells: dict[str, Cell] = {}
        for spec in self.problems:
            params = tuple(sorted(resolved_params(spec).items()))
            name, _ = parse_spec(spec)
            for method_name in self.methods:
                method = get_method(method_name)
                for setting in settings_for(method, self.rtols, self.steps, self.atol):
                    cell = Cell(name, params, method_name, setting)
                    cells.setdefault(cell.key, cell)
        return list(cells.values())


def resolved_params(spec: str) -> dict[str, Any]:
    """The parameters of the problem ``spec`` as the problem resolves them (converted, defaults filled in).
    A bad name or value raises (``UnknownNameError``, ``ValueError``); a factory that raises while it
    builds valid parameters does not: its validated values stand in, and its cells become failure rows."""
    name, given = parse_spec(spec)
    factory = available_problem_factory(name)
    values = factory.values(**given)
    try:
        return dict(factory(**given).params)
    except Exception:  # noqa: BLE001 - the cells' rows say why it cannot be built
        return values


def settings_for(method: Method | Unavailable, rtols, steps, atol) -> list[Setting]:
    """The settings a method runs at: tolerances if it is adaptive, steps if it is fixed-step."""
    if isinstance(method, Unavailable):
        return [Setting(rtol=r, atol=atol) for r in rtols]
    out: list[Setting] = []
    if method.capabilities.adaptive:
        out += [Setting(rtol=r, atol=atol) for r in rtols]
    if method.capabilities.fixed_step:
        out += [Setting(h=h) for h in steps]
    return out


# ---------------------------------------------------------------------------------------------
# One cell
# ---------------------------------------------------------------------------------------------

#: the longest message kept in a row (a plugin may return megabytes)
MAX_MESSAGE = 2000


def _short(message: object) -> str:
    """A message as stored: clean text (:func:`gear_harness.text.clean_text`), at most :data:`MAX_MESSAGE`
    characters."""
    text = clean_text(message if isinstance(message, str) else str(message))
    if len(text) > MAX_MESSAGE:
        text = text[:MAX_MESSAGE] + f" … ({len(text) - MAX_MESSAGE} more characters)"
    return text


def _row_base(cell: Cell) -> dict[str, Any]:
    """The identity of a cell's row: what every row has, whatever happened to the cell."""
    return {
        "key": cell.key,
        "problem": cell.problem,
        "params": json.dumps(dict(cell.params), sort_keys=True, default=str),
        "method": cell.method,
        "setting": cell.setting.label,
        "rtol": cell.setting.rtol,
        "atol": cell.setting.atol,
        "h": cell.setting.h,
        "method_distribution": _distribution("method", cell.method),
        "problem_distribution": _distribution("problem", cell.problem),
        "host": socket.gethostname(),  # the machine of the process that made the row: its timings are that one's
    }


def _distribution(kind: str, name: str) -> str | None:
    """The plugin distribution and version that registered ``name`` (``None``: registered at run time)."""
    try:
        return distribution(kind, name)
    except Exception:  # noqa: BLE001 - provenance is never a reason to lose a row
        return None


class _Alarm:
    """Raises :class:`CellTimeout` in the main thread after a number of seconds, and remembers that it
    did (a foreign solver may swallow the exception raised inside its right-hand side callback)."""

    fired = False

    def start(self, seconds: float) -> None:
        self.fired = False
        signal.signal(signal.SIGALRM, self._ring)
        signal.setitimer(signal.ITIMER_REAL, seconds)

    def stop(self) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)

    def _ring(self, signum, frame):
        self.fired = True
        raise CellTimeout("time limit reached")


_ALARM = _Alarm()


@contextlib.contextmanager
def _armed(seconds: float):
    """The block under the cell's alarm, ``seconds`` from now: armed in the main thread only (signals are
    delivered there), ``_ALARM.fired`` reset first and read by the caller after the block; disarmed on
    leaving the block, however it is left."""
    use_alarm = threading.current_thread() is threading.main_thread()
    _ALARM.fired = False
    if use_alarm:
        _ALARM.start(seconds)
    try:
        yield
    finally:
        if use_alarm:
            _ALARM.stop()


def _timed_out(limit: float, counters: Counters = Counters()) -> Solution:
    return Solution.failure(Status.TIMEOUT, f"time limit of {limit:g} s reached", counters=counters)
#: the memory limit of this process (bytes), set in a cell's child process; 0 when none
_MEMORY_LIMIT = 0


def _memory_text(limit: int) -> str:
    return f"{limit / 2**30:.3g} GiB"


def _guarded_solve(method: Method, problem: Problem, counter: CallCounter, request: Request, limit: float) -> Solution:
    """One solve that never raises: exceptions, time-outs, NaNs and breaches of the method contract
    (:func:`_contract_breach`) become a failed Solution."""
    counter.reset(deadline=time.perf_counter() + limit)
    y0_before = np.array(problem.y0, copy=True)
    try:
        with _armed(limit + 1.0):  # the counter's deadline stops it first; the alarm is the backstop
            solution = method.solve(problem, request)
    except CellTimeout:
        return _timed_out(limit)
    except Exception as exc:  # noqa: BLE001 - a failing method is a row, never a crash
        cause = counter.error or exc
        # the alarm may ring inside a C extension's callback, which turns it into another exception (Cython:
        # "SystemError: … returned a result with an exception set"): the cell timed out all the same
        if isinstance(cause, CellTimeout) or _ALARM.fired:
            return _timed_out(limit)
        where = traceback.extract_tb(cause.__traceback__)[-1] if cause.__traceback__ else None
        at = f" (at {os.path.basename(where.filename)}:{where.lineno})" if where else ""
        if isinstance(cause, MemoryError) and _MEMORY_LIMIT:
            return Solution.failure(Status.FAILED, f"memory limit of {_memory_text(_MEMORY_LIMIT)} reached: "
                                                   f"MemoryError: {cause}{at}")
        return Solution.failure(Status.FAILED, f"{type(cause).__name__}: {cause}{at}")
    if isinstance(counter.error, CellTimeout) or _ALARM.fired:
        counters = solution.counters if isinstance(solution, Solution) and isinstance(solution.counters, Counters) \
            else Counters()
        return _timed_out(limit, counters)
    if isinstance(solution, Solution) and solution.message is None:  # taken as no message
        solution = dataclasses.replace(solution, message="")
    if (isinstance(solution, Solution) and solution.status is Status.OK and solution.y_final is not None
            and _non_finite(solution.y_final)):
        return dataclasses.replace(solution, status=Status.DIVERGED, message="non-finite state")
    if (isinstance(solution, Solution) and isinstance(solution.status, Status) and solution.status is not Status.OK
            and counter.error is not None and isinstance(solution.message, str) and not solution.message.strip()):
        # the backend swallowed the exception its right-hand side callback raised: that is the message
        solution = dataclasses.replace(solution, message=f"{type(counter.error).__name__}: {counter.error}")
    broken = _contract_breach(problem, request, solution, y0_before)
    if broken:
        counters = solution.counters if isinstance(solution, Solution) and isinstance(solution.counters, Counters) \
            and not _counter_breach(solution.counters) else Counters()
        return Solution.failure(Status.FAILED, f"{method.name} broke its contract: {broken}", counters=counters)
    return solution


def _number(value: Any) -> float:
    """``value`` as a float, NaN when it is not a number (``t_final`` of a failure may be anything)."""
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _non_finite(values: Any) -> bool:
    try:
        return not bool(np.all(np.isfinite(np.asarray(values, dtype=float))))
    except (TypeError, ValueError):
        return False  # not numbers: the contract check says so


def _counter_breach(counters: Any) -> str | None:
    """What is wrong with a solution's counters (each ``None`` or an integer ≥ 0), or ``None``."""
    if not isinstance(counters, Counters):
        return f"counters are a {type(counters).__name__}, not a gear_harness.Counters"
    for name, value in counters.as_dict().items():
        if value is None:
            continue
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            return f"counter {name}={value!r} is not an integer (a counter it cannot give is None)"
        if value < 0:
            return f"counter {name}={value!r} is negative"
    return None


def _contract_breach(problem: Problem, request: Request, solution: Solution, y0_before: np.ndarray) -> str | None:
    """What is wrong with a returned solution, or ``None`` (the contract of :class:`gear_harness.core.Method`)."""
    if not isinstance(solution, Solution):
        return f"solve() returned a {type(solution).__name__}, not a Solution"
    if not isinstance(solution.status, Status):
        return f"status {solution.status!r} is not a gear_harness.Status"
    if not (np.shape(problem.y0) == y0_before.shape and np.array_equal(problem.y0, y0_before, equal_nan=True)):
        return "it wrote into problem.y0 (a method must not change the problem)"
    if not isinstance(solution.message, str):
        return f"message {solution.message!r} is not a str"
    broken = _counter_breach(solution.counters)
    if broken:
        return broken
    if solution.status is not Status.OK:
        if not solution.message.strip():
            return f"status {solution.status} with an empty message (a failure must say why)"
        return None
    if solution.y_final is None or np.shape(solution.y_final) != (problem.n,):
        return f"y_final has shape {np.shape(solution.y_final)}, expected ({problem.n},)"
    if not isinstance(solution.t_final, (int, float, np.floating, np.integer)) or isinstance(solution.t_final, bool):
        return f"t_final={solution.t_final!r} is not a number"
    if not math.isclose(solution.t_final, problem.t_end, rel_tol=1e-12, abs_tol=1e-300):
        return f"status ok but t_final={solution.t_final!r} is not t_end={problem.t_end!r}"
    if request.t_eval is not None:
        expected = (len(request.t_eval), problem.n)
        if solution.y_eval is None or np.shape(solution.y_eval) != expected:
            return f"y_eval has shape {np.shape(solution.y_eval)}, expected {expected}"
        try:
            finite = bool(np.all(np.isfinite(np.asarray(solution.y_eval, dtype=float))))
        except (TypeError, ValueError):
            return "y_eval does not hold numbers"
        if not finite and np.all(np.isfinite(solution.y_final)):
            return "status ok but y_eval holds NaN or Inf (a method that diverged must say so)"
    return None


def _limited(limit: float) -> references.Guard:
    """A guard (:data:`gear_harness.references.Guard`) that stops a reference solve after ``limit`` seconds."""

    def guard(solve: Callable[[], Solution]) -> Solution:
        try:
            with _armed(limit):
                solution = solve()
        except CellTimeout:
            return _timed_out(limit)
        except Exception:
            if _ALARM.fired:  # a foreign solver turned the alarm's exception into one of its own
                return _timed_out(limit)
            raise
        return _timed_out(limit) if _ALARM.fired else solution

    return guard


def _events_without_method(problem: Problem, solution: Solution, grid: np.ndarray) -> tuple[Solution, str]:
    """The events of the quantities of interest, for a method that does not locate them: on its dense
    output when it has one (``"dense"``), else on a cubic Hermite fit through the grid values
    (``"grid"``: then the QoI error measures that fit as much as the method)."""
    if solution.y_eval is None or not np.all(np.isfinite(solution.y_eval)):
        return solution, "none"
    if solution.dense is not None:
        dense, source = solution.dense, "dense"
    else:
        slopes = np.array([problem.rhs(t, y) for t, y in zip(grid, solution.y_eval)])
        dense, source = hermite_dense(grid, solution.y_eval, slopes), "grid"
    t_events, y_events = locate_events(tuple(q.event for q in problem.qoi), grid, solution.y_eval, dense)
    return dataclasses.replace(solution, t_events=t_events, y_events=y_events), source


def round_share(options: RunOptions, planned: int, number: int) -> tuple[int, float]:
    """``(repeats, seconds)`` for timing round ``number`` (1-based) of ``planned``: ``options.repeats`` shared as
    evenly as the rounds allow (the first rounds take the remainder; at least one run each) and an equal share
    of ``options.time_budget``."""
    base, extra = divmod(options.repeats, planned)
    return max(1, base + (1 if number <= extra else 0)), options.time_budget / planned


@functools.cache
def _pools():
    """This process's ``threadpoolctl.ThreadpoolController``: the BLAS and OpenMP pools loaded, found once
    (finding them reads every loaded library, tens of milliseconds) by the process that forks the cells
    (:func:`run_cell_isolated`), so that each child inherits it. A pool loaded later is not in it: the
    environment variables of :func:`limited_threads` size it as it loads."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextlib.contextmanager
def limited_threads(limit: int | None):
    """The block with the BLAS and OpenMP pools of this process held at ``limit`` threads (threadpoolctl, on
    the pools of :func:`_pools`) and :data:`THREAD_ENV` set to ``limit`` for the libraries loaded, and the
    processes started, within it; all restored on leaving it. ``None``: nothing is changed."""
    if limit is None:
        yield
        return
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    os.environ.update({name: str(limit) for name in THREAD_ENV})
    try:
        with _pools().limit(limits=limit):
            yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def pool_threads() -> int | None:
    """The most threads a BLAS or OpenMP pool of :func:`_pools` may use now; ``None`` when there is none, or
    threadpoolctl cannot tell."""
    try:
        return max((int(pool["num_threads"]) for pool in _pools().info()), default=None)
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


def _timed_runs(method: Method, problem: Problem, counter: CallCounter, request: Request, options: RunOptions,
                share: tuple[int, float], warm_up: bool) -> TimingRound:
    """One round of timing runs: a warm-up when ``warm_up``, then timed solves until ``share`` (``(repeats,
    seconds)``, :func:`round_share`) is used (at least one); the first that does not end ok ends the round
    without samples."""
    repeats, budget = share
    walls: list[float] = []
    cpus: list[float] = []
    if warm_up:
        _guarded_solve(method, problem, counter, request, options.time_limit)
    started = time.perf_counter()
    gc_was_enabled = gc.isenabled()
    try:
        while len(walls) < repeats and (not walls or time.perf_counter() - started < budget):
            gc.collect()
            gc.disable()
            c0, w0 = time.process_time(), time.perf_counter()
            solution = _guarded_solve(method, problem, counter, request, options.time_limit)
            w1, c1 = time.perf_counter(), time.process_time()
            if gc_was_enabled:
                gc.enable()
            if solution.status is not Status.OK:
                return TimingRound(blas_threads=pool_threads(), host=socket.gethostname(),
                                   message=_short(f"a timing run ended with {solution.status}: {solution.message}"))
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


def _first_round_columns(timing: TimingRound, options: RunOptions) -> dict[str, Any]:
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
    :func:`execute`'s to handle (the row is left as it is, for a resumed run to go on)."""
    where = f"timing round {number} of {row['rounds_planned']}"
    kept = f"the samples of round{'s 1 to' if number > 2 else ''} {number - 1} are kept"
    if timing.message:
        return {**row, "timing_message": _short(f"{where}: {timing.message}; {kept}")}
    if timing.host != row.get("host"):
        return {**row, "timing_message": _short(f"{where} ran on {timing.host!r}, the earlier rounds on "
                                                f"{row.get('host')!r}: its samples are left out (the timings of "
                                                f"two machines are not mixed); {kept}")}
    walls = json.loads(row["wall_samples"]) + list(timing.walls)
    cpus = json.loads(row["cpu_samples"]) + list(timing.cpus)
    threads = [t for t in (row.get("blas_threads"), timing.blas_threads) if t is not None]
    return {**row, **timing_columns(walls, cpus), "rounds": number, "blas_threads": max(threads, default=None)}


@dataclass(frozen=True)
class ReferenceFailure:
    """Why a problem's computed reference could not be made (``status``: ``failed`` or ``timeout``)."""

    status: str
    message: str


def _resolve_reference(problem: Problem, options: RunOptions) -> Reference | None | ReferenceFailure:
    """The reference of ``problem`` (computed and cached when it is a computed one missing from the cache,
    each solve under ``time_limit``), or the :class:`ReferenceFailure` that says why there is none: a
    ``timeout`` when the run's limits stopped it (:class:`gear_harness.references.ReferenceLimited`)."""
    try:
        return references.resolve(problem, guard=_limited(options.time_limit))
    except Exception as exc:  # noqa: BLE001 - the rows say why they have no errors
        status = Status.TIMEOUT if isinstance(exc, references.ReferenceLimited) else Status.FAILED
        return ReferenceFailure(str(status), _short(f"{type(exc).__name__}: {exc}"))


def problem_key(problem: str, params: Iterable[tuple[str, Any]] | dict) -> str:
    """The identity of a problem with its parameters (the key of :func:`prepare_references`' failures)."""
    return json.dumps([problem, dict(params)], sort_keys=True, default=str)


def run_cell(cell: Cell, options: RunOptions, reference_failure: ReferenceFailure | None = None) -> dict[str, Any]:
    """Run one cell in this process and return its row (never raises for a method's or a problem's failure):
    its accuracy run and its first timing round (:func:`round_share`), with the BLAS and OpenMP pools held at
    ``options.thread_limit`` threads (:func:`limited_threads`).

    ``reference_failure``: the reference of the cell's problem could not be computed (by
    :func:`prepare_references`): the cell is solved and timed, its errors are not measured, and the row
    says why (``reference_status``, ``reference_message``)."""
    with limited_threads(options.thread_limit):
        return _run_cell(cell, options, reference_failure)


def _cell_atol(problem: Problem, setting: Setting):
    """The atol a cell's solves use: the setting's own, else the problem's suggestion at its rtol."""
    return setting.atol if setting.atol is not None or setting.rtol is None else problem.suggested_atol(setting.rtol)


def _timing_target(problem: Problem, options: RunOptions) -> tuple[Problem, CallCounter]:
    """What the timing runs solve, and the counter their deadline is kept by: in a cell's own process the problem
    itself (the counting wrapper's overhead would favour methods with few calls; the alarm stops a solve); in
    this process, counted, so that the deadline stops a solve off the main thread, where there is no alarm."""
    counter = CallCounter()
    return (problem if options.isolate else instrument(problem, counter)), counter


def _run_cell(cell: Cell, options: RunOptions, reference_failure: ReferenceFailure | None) -> dict[str, Any]:
    row = _row_base(cell)
    try:
        method = get_method(cell.method)
    except Exception as exc:  # noqa: BLE001
        return {**row, "status": str(Status.FAILED), "message": _short(f"{type(exc).__name__}: {exc}")}
    if not isinstance(method, Unavailable):
        row.update(method_hash=method.fingerprint, method_description=_short(method.description))
    try:
        problem = get_problem(cell.problem, **dict(cell.params))
    except Exception as exc:  # noqa: BLE001 - a factory that raises costs its own rows only
        return {**row, "problem_hash": unbuilt_fingerprint(cell.problem, cell.params), "status": str(Status.FAILED),
                "message": _short(f"problem {cell.problem!r} could not be built: {type(exc).__name__}: {exc}")}
    row["params"] = json.dumps(dict(problem.params), sort_keys=True, default=str)
    row.update(problem_hash=problem.fingerprint, problem_description=_short(problem.description),
               problem_citation=_short(problem.citation))

    def ended(status: Status, message: str) -> dict[str, Any]:
        """The row of a cell that does not solve; its reference is never computed for it."""
        return {**row, "reference_hash": reference_identity_of(problem), "status": str(status),
                "message": _short(message)}

    if isinstance(method, Unavailable):
        return ended(Status.UNAVAILABLE, method.reason)
    reason = method.availability()
    if reason:
        return ended(Status.UNAVAILABLE, reason)
    reason = method.unsupported_reason(problem)
    if reason:
        return ended(Status.UNSUPPORTED, reason)
    setting = cell.setting
    span = problem.t_end - problem.t0
    if setting.h is not None:
        if not (setting.h > 0 and setting.h <= span):
            return ended(Status.FAILED, f"h={setting.h:g} is not allowed: 0 < h ≤ the span {span:g}")
        if span / setting.h > options.max_steps:
            return ended(Status.FAILED, f"h={setting.h:g} needs {span / setting.h:.3g} steps over the span {span:g}, "
                                        f"more than max_steps={options.max_steps}; allowed: h ≥ "
                                        f"{span / options.max_steps:.3g}")
    # only a cell that will solve resolves its reference (a computed one may take long the first time)
    reference: Reference | None | ReferenceFailure
    reference = reference_failure if reference_failure is not None else _resolve_reference(problem, options)
    row["reference_hash"] = (reference.identity if isinstance(reference, references.ComputedReference)
                             else reference_identity_of(problem))
    if isinstance(reference, ReferenceFailure):
        row.update(reference_status=reference.status, reference_message=_short(reference.message))
    atol = _cell_atol(problem, setting)
    row["atol_used"] = json.dumps(np.asarray(atol).tolist()) if atol is not None else None
    row["thread_limit"] = options.thread_limit
    counter = CallCounter()
    counted = instrument(problem, counter)
    grid = metrics.trajectory_grid(problem)
    events = tuple(q.event for q in problem.qoi) if method.capabilities.events else ()
    request = Request(rtol=setting.rtol, atol=atol, h=setting.h, t_eval=grid, events=events,
                      max_steps=options.max_steps)
    w0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:  # a problem's warnings belong in its row
        warnings.simplefilter("always")
        solution = _guarded_solve(method, counted, counter, request, options.time_limit)
    row["wall_accuracy"] = time.perf_counter() - w0
    if caught:
        texts = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
        row["warnings"] = _short("; ".join(texts[:MAX_WARNINGS]) + (f" (+{len(texts) - MAX_WARNINGS} more)"
                                                                      if len(texts) > MAX_WARNINGS else ""))
    row.update(_counters(solution, counter, method))
    if solution.setup_seconds is not None:  # the method's set-up (compiling, say), not part of wall_median
        row["setup_s"] = _number(solution.setup_seconds)
    row.update(status=str(solution.status), message=_short(solution.message), t_final=_number(solution.t_final))
    try:  # a failure from here on is the harness's or the reference's, not the method's: keep the row
        if isinstance(reference, ReferenceFailure):
            raise references.ReferenceUnavailable(f"the reference could not be computed: {reference.message}")
        row.update(_accuracy(problem, reference, method, solution, grid, setting, atol))
    except Exception as exc:  # noqa: BLE001
        row["metrics_message"] = _short(f"metrics not computed: {type(exc).__name__}: {exc}")
    if solution.status is Status.OK:
        timing_request = Request(rtol=setting.rtol, atol=atol, h=setting.h, max_steps=options.max_steps)
        timed, timed_counter = _timing_target(problem, options)
        # a solve that takes half the budget or more is its own warm-up: the accuracy run has just made it
        warm_up = _needs_warm_up(row["wall_accuracy"], options)
        with warnings.catch_warnings():  # the accuracy run has recorded them already
            warnings.simplefilter("ignore")
            timing = _timed_runs(method, timed, timed_counter, timing_request, options,
                                 round_share(options, options.rounds, 1), warm_up)
        row.update(_first_round_columns(timing, options))
    return row


def _needs_warm_up(seconds: float, options: RunOptions) -> bool:
    """Whether a solve that took ``seconds`` is timed after a warm-up: one that takes half the time budget or
    more is not (a warm-up would double its cost, and what it warms is small beside it)."""
    return seconds < options.time_budget / 2


def later_round_warm_up(row: dict[str, Any], options: RunOptions) -> bool:
    """Whether a later timing round of ``row`` begins with a warm-up: in a fresh process, when its solve is short
    (:func:`_needs_warm_up`, on its median so far) or its method has a set-up of its own (``setup_s``: a compiled
    integrator, kept per process, which the first solve would otherwise pay)."""
    return _needs_warm_up(row["wall_median"], options) or row.get("setup_s") is not None


def run_round(cell: Cell, options: RunOptions, planned: int, number: int, warm_up: bool = True) -> TimingRound:
    """Timing round ``number`` (2 to ``planned``) of a cell whose earlier rounds gave an ok row, in this process:
    a warm-up when ``warm_up`` (:func:`later_round_warm_up`), then the round's share of the timing runs
    (:func:`round_share`), with the pools held at ``options.thread_limit`` threads. Never raises for a method's
    or a problem's failure: the round then has a message and no samples."""
    with limited_threads(options.thread_limit):
        try:
            method = get_method(cell.method)
            problem = get_problem(cell.problem, **dict(cell.params))
            setting = cell.setting
            request = Request(rtol=setting.rtol, atol=_cell_atol(problem, setting), h=setting.h,
                              max_steps=options.max_steps)
        except Exception as exc:  # noqa: BLE001 - a round that cannot start is a message in the row
            return TimingRound(host=socket.gethostname(), message=_short(f"{type(exc).__name__}: {exc}"))
        timed, counter = _timing_target(problem, options)
        with warnings.catch_warnings():  # round 1's accuracy run has recorded them
            warnings.simplefilter("ignore")
            return _timed_runs(method, timed, counter, request, options, round_share(options, planned, number),
                               warm_up)


def _accuracy(problem: Problem, reference: Reference | None, method: Method, solution: Solution, grid: np.ndarray,
              setting: Setting, atol) -> dict[str, Any]:
    """The metrics of an accuracy run, with where the reference and the quantities of interest come from."""
    out: dict[str, Any] = {}
    if reference is not None:
        out.update(ref_kind=reference.kind, ref_error=reference.error, ref_source=_short(reference.source))
    if problem.qoi:
        if method.capabilities.events:
            out["qoi_source"] = "method"
        else:
            solution, out["qoi_source"] = _events_without_method(problem, solution, grid)
    out.update(metrics.accuracy(problem, reference, solution, setting.rtol, atol))
    if reference is not None and math.isfinite(out.get("err_final", math.nan)):
        out["at_reference_accuracy"] = bool(reference.kind != "exact" and out["err_final"] <= reference.error)
    return out


def _counters(solution: Solution, counter: CallCounter, method: Method | None = None) -> dict[str, Any]:
    """Our counters: nfev from the harness's wrapper (none for a method that evaluates the problem through
    its own compiled form: the ``compiled_rhs`` trait); njev from it when the analytic Jacobian was used."""
    c = solution.counters.as_dict()
    compiled = bool(getattr(getattr(method, "capabilities", None), "compiled_rhs", False))
    c["nfev"] = None if compiled else counter.nfev
    if counter.njev > 0:
        c["njev"] = counter.njev
    return c


# ---------------------------------------------------------------------------------------------
# Isolation and dispatch
# ---------------------------------------------------------------------------------------------

#: signals that end a process from outside (a user's kill, the OOM killer, an interrupt, a hang-up): a
#: cell ended by one of them is *interrupted* and runs again on resume; any other signal is a crash
EXTERNAL_SIGNALS = frozenset({signal.SIGKILL, signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT})


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _enter_child(options: RunOptions) -> None:
    """What a cell's (or a reference's) child process does first: die with the parent, lead its own
    process group (so that processes a plugin starts are ended with the cell), take the memory limit, and
    let an interrupt end it. The parent's objects stay frozen (:data:`FREEZE_BEFORE_FORK`); the lock the forking
    thread held, and the parent's record of its children, are made anew, for a cell that runs cells itself."""
    global _MEMORY_LIMIT, _LIVE, _LIVE_LOCK, _STOPPING
    _LIVE, _LIVE_LOCK, _STOPPING = set(), threading.Lock(), threading.Event()
    _die_with_parent()
    try:
        os.setpgid(0, 0)
    except OSError:
        pass
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    limit = options.memory_limit or 0
    if limit:
        import resource

        try:
            soft, hard = resource.getrlimit(resource.RLIMIT_AS)
            # on top of the address space the child starts with (the parent's, mostly shared and not resident)
            wanted = limit + _address_space()
            ceiling = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
            resource.setrlimit(resource.RLIMIT_AS, (ceiling, hard))
            _MEMORY_LIMIT = limit if ceiling == wanted else ceiling
        except (ValueError, OSError):
            pass


def _address_space() -> int:
    """Bytes of address space this process has now (``VmSize``), 0 when the platform does not say."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _child(conn, cell: Cell, options: RunOptions, reference_failure: ReferenceFailure | None) -> None:
    _enter_child(options)
    try:
        row = run_cell(cell, options, reference_failure)
    except BaseException as exc:  # noqa: BLE001 - SystemExit, KeyboardInterrupt … raised by a plugin
        row = _fallback_row(cell, Status.FAILED, f"{type(exc).__name__} raised in the cell: {exc}")
    try:
        text = json.dumps(row, default=_jsonable)
    except Exception as exc:  # noqa: BLE001 - a value that cannot be stored
        text = json.dumps(_fallback_row(cell, Status.FAILED, f"the cell's row cannot be stored: {exc}"))
    conn.send(text)
    conn.close()


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _fallback_row(cell: Cell, status: Status, message: str) -> dict[str, Any]:
    """The row of a cell that gave no row of its own (its process died or was killed, or the executor
    failed), with its fingerprints, so that a resumed run judges it like any other row: finished and
    current, unless its status is one that is retried (see :data:`gear_harness.store.RETRY_STATUSES`). The
    reference is read from the cache, never computed here."""
    try:
        current = definition_hashes(cell.problem, cell.params, cell.method)
    except Exception:  # noqa: BLE001
        current = Fingerprints(None, None, None)
    return {**_row_base(cell), "status": str(status), "message": _short(message), "problem_hash": current.problem,
            "method_hash": current.method, "reference_hash": current.reference}


#: the child processes of cells in flight, killed when a run is interrupted
_LIVE: set = set()
_LIVE_LOCK = threading.Lock()
#: set while a run is being interrupted: no more children are started (:func:`_kill_live_children`)
_STOPPING = threading.Event()


def _die_with_parent() -> None:
    """Ask Linux to kill this process when its parent dies (a killed run leaves no orphans)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _kill_group(process) -> None:
    """Kill ``process`` and every process of its group (what a plugin started)."""
    if process.pid is None:
        return
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError, OSError):
        pass
    if process.is_alive():
        process.kill()


def _in_child(target: Callable, args: tuple, hard_limit: float) -> tuple[str, Any]:
    """Run ``target(conn, *args)`` in a forked child that sends one message on ``conn``. Returns
    ``("result", message)``, ``("timeout", None)`` when nothing came within ``hard_limit`` seconds (the child
    is killed), or ``("died", exit code)``. The child's process group is killed when it ends. While a run is
    being interrupted (:func:`_kill_live_children`, until the next run begins) no child is started: the call
    returns ``("died", -SIGINT)``, which the callers take for an interruption."""
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    process = ctx.Process(target=target, args=(child, *args), daemon=True)
    # started and recorded in one step, so that _kill_live_children never misses a child forked as it runs;
    # one fork at a time also keeps a thread's gc.unfreeze() from thawing another's fork
    with _LIVE_LOCK:
        if _STOPPING.is_set():  # the run is being interrupted: start nothing more
            parent.close()
            child.close()
            return "died", -signal.SIGINT
        if FREEZE_BEFORE_FORK:
            gc.freeze()
            try:
                process.start()
            finally:
                gc.unfreeze()  # in the parent only: the child keeps the frozen generation
        else:
            process.start()
        _LIVE.add(process)
    try:
        os.setpgid(process.pid, process.pid)  # also done in the child: whichever runs first
    except OSError:
        pass
    child.close()
    try:
        if parent.poll(hard_limit):
            try:
                return "result", parent.recv()
            except EOFError:
                pass
        else:
            return "timeout", None
        process.join(KILL_GRACE)
        return "died", process.exitcode
    finally:
        parent.close()
        _kill_group(process)
        process.join(KILL_GRACE)
        with _LIVE_LOCK:
            _LIVE.discard(process)


def _death(exitcode: int | None, options: RunOptions) -> tuple[Status, str]:
    """Why a cell's process ended without giving its result: killed from outside (*interrupted*, run again on
    resume), crashed on a signal, or exited."""
    if exitcode is not None and exitcode < 0:
        name = _signal_name(-exitcode)
        if -exitcode in EXTERNAL_SIGNALS:
            return Status.INTERRUPTED, (f"interrupted: the cell's process was killed by {name} from outside the "
                                        "harness (a kill, the OOM killer, an interrupt); a resumed run runs it again")
        note = ""
        if options.memory_limit and -exitcode in (signal.SIGABRT, signal.SIGSEGV, signal.SIGBUS):
            note = f" (with a memory limit of {_memory_text(options.memory_limit)}, a failed allocation can do this)"
        return Status.FAILED, f"the cell's process crashed with {name}{note}"
    return Status.FAILED, f"the cell's process died (exit code {exitcode}) without giving a result"


def run_cell_isolated(cell: Cell, options: RunOptions,
                      reference_failure: ReferenceFailure | None = None) -> dict[str, Any]:
    """Run one cell in a forked child process; a crash, a kill or a hang past the hard limit becomes a row."""
    _pools()  # found here, once, for the children to inherit
    kind, payload = _in_child(_child, (cell, options, reference_failure), options.hard_limit)
    if kind == "result":
        return json.loads(payload)
    if kind == "timeout":
        return _fallback_row(cell, Status.TIMEOUT, f"killed after {options.hard_limit:g} s (hard limit)")
    return _fallback_row(cell, *_death(payload, options))


def _round_child(conn, cell: Cell, options: RunOptions, planned: int, number: int, warm_up: bool) -> None:
    _enter_child(options)
    try:
        timing = run_round(cell, options, planned, number, warm_up)
    except BaseException as exc:  # noqa: BLE001 - SystemExit, KeyboardInterrupt … raised by a plugin
        timing = TimingRound(host=socket.gethostname(), message=_short(f"{type(exc).__name__} raised: {exc}"))
    conn.send(timing)
    conn.close()


def run_round_isolated(cell: Cell, options: RunOptions, planned: int, number: int,
                       warm_up: bool = True) -> TimingRound:
    """:func:`run_round` in a forked child process; a crash or a hang past the hard limit is a round with a
    message, a kill from outside an interrupted round."""
    _pools()  # found here, once, for the children to inherit
    kind, payload = _in_child(_round_child, (cell, options, planned, number, warm_up), options.hard_limit)
    if kind == "result":
        return payload
    if kind == "timeout":
        return TimingRound(message=f"killed after {options.hard_limit:g} s (hard limit)")
    status, message = _death(payload, options)
    return TimingRound(message=message, interrupted=status is Status.INTERRUPTED)


def _kill_live_children() -> None:
    """Kill every child in flight, and refuse new ones (:func:`_in_child`) until :func:`_begin_run`: the threads
    of an interrupted run that were about to fork start nothing."""
    with _LIVE_LOCK:
        _STOPPING.set()
        for process in list(_LIVE):
            _kill_group(process)


def _begin_run() -> None:
    """A run begins: children may be started again (after an interrupted run in this process)."""
    _STOPPING.clear()


class CellLost(Exception):
    """Raised by an executor for a cell it lost without a row (its worker died, the cluster went away): the
    cell's row is *interrupted*, and a resumed run runs it again."""


#: the executor :func:`execute` uses when it is given none (:func:`use_executor`)
_EXECUTOR: contextvars.ContextVar[Executor | None] = contextvars.ContextVar("gear_harness_executor", default=None)


@contextlib.contextmanager
def use_executor(executor: Executor | None):
    """Within the block, :func:`execute` (and so :func:`run_matrix`, and a study's stages) dispatches on
    ``executor`` when it is given none; ``None`` keeps the default."""
    token = _EXECUTOR.set(executor)
    try:
        yield executor
    finally:
        _EXECUTOR.reset(token)


class SerialExecutor(Executor):
    """Runs each submitted call at once, in the calling thread (the default: best for timing)."""

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001
            future.set_exception(exc)
            if isinstance(exc, KeyboardInterrupt):
                raise
        return future


def with_memory_limit(options: RunOptions, jobs: int) -> RunOptions:
    """``options`` with its memory limit resolved: :func:`default_memory_limit` for ``jobs`` cells when it is
    ``None``; ``0`` (none) when the machine's memory is unknown."""
    if options.memory_limit is not None:
        return options
    return dataclasses.replace(options, memory_limit=default_memory_limit(jobs) or 0)


def execute(
    cells: Iterable[Cell],
    options: RunOptions,
    on_row: Callable[[dict[str, Any]], None],
    jobs: int = 1,
    executor: Executor | None = None,
    progress: bool = True,
    claim: Callable[[Cell], bool] | None = None,
    reference_failures: dict[str, ReferenceFailure] | None = None,
    partial: Mapping[str, dict[str, Any]] | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> None:
    """Run ``cells`` round by round and hand a cell's row to ``on_row`` as soon as each of its rounds is done.

    Round 1 of a cell is its run (:func:`run_cell`); rounds 2 to ``options.rounds`` time again each cell whose
    row is ok (:func:`run_round`, :func:`add_round`), and every round goes through the cells in their order before
    the next begins (a cell's next round waits for its last). ``on_row`` is called after every round with the
    whole row so far (a store replaces the older one). ``partial``: the rows, by key, of cells whose first rounds
    were done by an earlier run (:func:`rounds_left`): they take only the rounds they still have to run, their
    own ``rounds_planned``. A later round that is interrupted leaves the row as it was (a resumed run goes on).

    At most ``jobs`` cell rounds are in flight at once; ``executor`` defaults to the one of :func:`use_executor`,
    else :class:`SerialExecutor` for one job and a thread pool (each thread waiting on its cell's child
    process) for more. A cell the executor lost (:class:`CellLost`) gets an *interrupted* row. ``claim(cell)``,
    when given, is asked just before each round of a cell starts; a cell it refuses (another run holds it, or has
    finished it) is skipped from there on. ``reference_failures``: :func:`prepare_references`' failures, by
    :func:`problem_key`. ``on_progress(done, total)`` is called as each cell round ends or is passed over,
    ``total`` the cell rounds planned.
    """
    from tqdm import tqdm

    cells = list(cells)
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs={jobs!r} must be an integer ≥ 1")
    _begin_run()
    options = with_memory_limit(options, jobs)
    failures = reference_failures or {}
    rows: dict[str, dict[str, Any]] = dict(partial or {})
    executor = executor if executor is not None else _EXECUTOR.get()
    own = executor is None
    executor = executor or (SerialExecutor() if jobs == 1 else ThreadPoolExecutor(max_workers=jobs))
    work, timing_work = (run_cell_isolated, run_round_isolated) if options.isolate else (run_cell, run_round)
    span = {cell.key: (range(1, options.rounds + 1) if cell.key not in rows else
                       range(rows[cell.key]["rounds"] + 1, rows[cell.key]["rounds_planned"] + 1)) for cell in cells}
    last = max((numbers.stop - 1 for numbers in span.values()), default=0)
    queue = deque((cell, number) for number in range(1, last + 1) for cell in cells if number in span[cell.key])
    total = len(queue)
    bar = tqdm(total=total, unit="cell" if options.rounds == 1 and not rows else "round", delay=1.0,
               disable=not progress or None, dynamic_ncols=True)
    pending: dict[Future, tuple[Cell, int]] = {}
    busy: set[str] = set()
    ended = 0

    def passed() -> None:
        nonlocal ended
        ended += 1
        bar.update()
        if on_progress is not None:
            on_progress(ended, total)

    try:
        while queue or pending:
            while queue and len(pending) < jobs and queue[0][0].key not in busy:
                cell, number = queue.popleft()
                row = rows.get(cell.key)
                due = row is None if number == 1 else row is not None and row.get("rounds") == number - 1 \
                    and rounds_left(row) > 0
                if not due or (claim is not None and not claim(cell)):
                    passed()
                    continue
                bar.set_postfix_str(f"{cell.problem} {cell.method} {cell.setting.label}"
                                    + (f" round {number}" if number > 1 else ""), refresh=False)
                if number == 1:
                    failure = failures.get(problem_key(cell.problem, cell.params))
                    future = executor.submit(work, cell, options, failure)
                else:
                    future = executor.submit(timing_work, cell, options, row["rounds_planned"], number,
                                             later_round_warm_up(row, options))
                pending[future] = (cell, number)
                busy.add(cell.key)
            if not pending:
                break
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                cell, number = pending.pop(future)
                busy.discard(cell.key)
                row = _first_round(cell, future) if number == 1 else _later_round(rows[cell.key], future, number)
                if row is not None:
                    rows[cell.key] = row
                    on_row(row)
                passed()
    finally:
        bar.close()
        end_dispatch(pending, executor, own)


def _first_round(cell: Cell, future: Future) -> dict[str, Any]:
    """The row of a cell's round 1 (its run), however the executor ended it."""
    try:
        return future.result()
    except CellLost as exc:
        return _fallback_row(cell, Status.INTERRUPTED, f"interrupted: {exc}; a resumed run runs it again")
    except Exception as exc:  # noqa: BLE001 - an executor failure is still a row
        return _fallback_row(cell, Status.FAILED, f"the executor failed: {type(exc).__name__}: {exc}")


def _later_round(row: dict[str, Any], future: Future, number: int) -> dict[str, Any] | None:
    """``row`` with the timing round ``number`` the executor ended added (:func:`add_round`); ``None`` when the
    round was interrupted (the row stays as it was, with the rounds it holds)."""
    try:
        timing = future.result()
    except CellLost:
        return None
    except Exception as exc:  # noqa: BLE001 - an executor failure is a message in the row
        timing = TimingRound(message=f"the executor failed: {type(exc).__name__}: {exc}")
    return None if timing.interrupted else add_round(row, timing, number)


def end_dispatch(pending: Iterable[Future], executor: Executor, own: bool) -> None:
    """How a run that hands calls to ``executor`` ends, normally or not: the calls still ``pending`` are
    cancelled and, when there were any (the run was interrupted), the child processes in flight are killed
    with them (:func:`_kill_live_children`); an executor the run made itself (``own``) is shut down."""
    pending = list(pending)
    for future in pending:
        future.cancel()
    if pending:
        _kill_live_children()  # interrupted: the calls in flight are lost, their processes go too
    if own:
        executor.shutdown(wait=False, cancel_futures=True)


# ---------------------------------------------------------------------------------------------
# References, computed once per run before the cells, each in its own process
# ---------------------------------------------------------------------------------------------


def _reference_child(conn, problem: str, params: tuple, options: RunOptions) -> None:
    _enter_child(options)
    try:
        outcome = _resolve_reference(get_problem(problem, **dict(params)), options)
        message = (outcome.status, outcome.message) if isinstance(outcome, ReferenceFailure) else ("ok", "")
    except BaseException as exc:  # noqa: BLE001 - whatever a reference does, the run goes on
        message = (str(Status.FAILED), _short(f"{type(exc).__name__}: {exc}"))
    conn.send(message)
    conn.close()


def _reference_hard_limit(problem: Problem, options: RunOptions) -> float:
    """Seconds a reference's process may take: ``time_limit`` per solver it lists, and a margin."""
    solvers = getattr(problem.reference, "solvers", ()) or ((None, None),)
    return min(MAX_WAIT, options.time_limit * len(solvers) + 30.0)


def prepare_references(cells: Iterable[Cell], options: RunOptions) -> dict[str, ReferenceFailure]:
    """Compute (and cache) the computed reference of each problem of ``cells`` not yet in the cache, each in
    its own child process under the cells' limits (``time_limit`` per solve, the memory limit), so that a
    reference that crashes, hangs or fails costs only the errors of its cells. Returns the failures by
    :func:`problem_key`; the cells of those problems are still solved and timed."""
    failures: dict[str, ReferenceFailure] = {}
    seen: set[str] = set()
    options = with_memory_limit(options, 1)
    for cell in cells:
        key = problem_key(cell.problem, cell.params)
        if key in seen:
            continue
        seen.add(key)
        try:
            problem = get_problem(cell.problem, **dict(cell.params))
            if references.is_cached(problem):
                continue
        except Exception:  # noqa: BLE001 - the cells' own rows say why the problem cannot be built
            continue
        if not options.isolate:
            outcome = _resolve_reference(problem, options)
            if isinstance(outcome, ReferenceFailure):
                failures[key] = outcome
            continue
        limit = _reference_hard_limit(problem, options)
        kind, payload = _in_child(_reference_child, (cell.problem, cell.params, options), limit)
        if kind == "result":
            status, message = payload
            if status != "ok":
                failures[key] = ReferenceFailure(status, message)
        elif kind == "timeout":
            failures[key] = ReferenceFailure(str(Status.TIMEOUT), f"the reference's process was killed after "
                                                                  f"{limit:g} s (hard limit)")
        else:
            how = (f"was killed by {_signal_name(-payload)}" if payload is not None and payload < 0
                   else f"exited with code {payload}")
            message = f"the reference's process {how} before it finished"
            if payload is not None and payload < 0 and -payload in EXTERNAL_SIGNALS:
                failures[key] = ReferenceFailure(str(Status.INTERRUPTED), message)  # tried again next run
                continue
            failures[key] = ReferenceFailure(str(Status.FAILED), message)
            try:  # a crash is the problem's or its solvers': a resumed run does not crash again
                references.record_failure(problem, message)
            except OSError:
                pass
    return failures


# ---------------------------------------------------------------------------------------------
# The whole run, with the store
# ---------------------------------------------------------------------------------------------


def run_matrix(
    matrix: Matrix,
    db: str | os.PathLike | None = None,
    options: RunOptions = RunOptions(),
    jobs: int = 1,
    force: bool = False,
    executor: Executor | None = None,
    progress: bool = True,
    on_progress: Callable[[int, int], None] | None = None,
):
    """Run every cell of ``matrix`` not yet finished in the store at ``db`` and return the DataFrame of
    all the matrix's rows (old and new). Each row is committed as each of its rounds ends; ``force`` reruns
    finished cells. A finished cell that is stale (its problem, method or reference changed since, see
    :mod:`gear_harness.fingerprint`) is rerun, and so is one whose status is retried (unavailable, interrupted).
    A current ok row whose timing rounds were cut short (an interrupted run, :func:`rounds_left`) takes only
    the rounds it has left, interleaved with the cells run now: its earlier samples are kept, never taken again.

    What the run did is in the frame's ``attrs``: ``"ran"`` the keys of the cells run now (or timed again),
    ``"skipped"`` those already finished (not rerun), ``"held"`` those another run held or finished meanwhile
    (a refused claim). ``on_progress(done, total)``, when given, is called as each cell round to run ends (or
    is refused), ``total`` the number of cell rounds planned (the number of cells with one round).

    Computed references missing from the cache are computed first, each in its own process
    (:func:`prepare_references`). Each cell is claimed in the store just before each of its rounds starts
    (:meth:`gear_harness.store.Store.claim`): a concurrent run on the same database skips the cells this one
    holds or has finished, and takes over those whose owner died."""
    from .provenance import provenance
    from .store import DEFAULT_DB, RETRY_STATUSES, Store

    cells = matrix.cells()
    _begin_run()
    with Store(db or DEFAULT_DB) as store:
        failures = prepare_references(cells, options)
        # after the references: a reference is part of what makes a stored row current (read from the cache)
        fingerprints = CurrentFingerprints()
        current = {cell.key: fingerprints(cell.problem, cell.params, cell.method) for cell in cells}
        done = store.finished()
        todo = []
        for cell in cells:
            stored = done.get(cell.key)
            if force or stored is None or stored[1] in RETRY_STATUSES or _is_stale(stored[0], current[cell.key]):
                todo.append(cell)
        todo_keys = {c.key for c in todo}
        kept_ok = [c.key for c in cells if c.key not in todo_keys and done[c.key][1] == str(Status.OK)]
        partial = {key: row for key, row in store.rows(kept_ok).items() if rounds_left(row) > 0}
        since = store.last_run_id()
        run_id = store.start_run(provenance())
        ran: dict[str, None] = {}
        held: list[str] = []

        def put(row: dict[str, Any]) -> None:
            store.put(row, run_id)
            ran[row.get("key")] = None

        def claim(cell: Cell) -> bool:
            if store.claim(cell.key, run_id, since):
                return True
            if cell.key not in ran:  # a later round refused: the cell ran here all the same
                held.append(cell.key)
            return False

        try:
            execute([c for c in cells if c.key in todo_keys or c.key in partial], options, put, jobs=jobs,
                    executor=executor, progress=progress, claim=claim, reference_failures=failures,
                    partial=partial, on_progress=on_progress)
        except BaseException:
            try:  # a claim left behind is taken over later anyway: never mask the first error
                store.release(run_id)
            except Exception:  # noqa: BLE001
                pass
            raise
        store.release(run_id)
        frame = store.frame(keys=[c.key for c in cells])
        frame.attrs["ran"] = list(ran)
        frame.attrs["held"] = held
        frame.attrs["skipped"] = [c.key for c in cells if c.key not in todo_keys and c.key not in ran
                                  and c.key not in held]
        return frame


def _is_stale(stored: Fingerprints, current: Fingerprints) -> bool:
    """True when the stored row was computed from other definitions than the current ones, or when the
    problem or the method cannot be built here (the cell runs again and its row says why)."""
    return current.problem is None or current.method is None or bool(changed(stored, current))

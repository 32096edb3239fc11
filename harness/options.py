"""The run model: what to run (:class:`Matrix` of :class:`Cell` s) and how (:class:`RunOptions`), with its limits.

A *cell* is one (problem with its parameters, method, setting). :class:`Matrix` expands problem specs × methods
× tolerances or steps into cells, each once; :func:`problem_key` is the one identity of a problem with its
parameters (the key of a cell's problem everywhere a run keys by problem), and :class:`BuiltProblems` holds the
problems a run has built in this process, one build per identity. :func:`resolve_atol` is the one rule for the
atol a solve uses.

Building a problem runs its factory's code in this process. :func:`build_problem` is the one way the harness does
it outside a cell: a factory that raises anything (``SystemExit`` and ``KeyboardInterrupt`` included), takes longer
than the time limit or crashes gives a :class:`BuildFailure` naming the problem and what happened, never a stop of
the run or the listing. A plugin's factory (:func:`gear_harness.registry.from_plugin`) is first tried once in a
sandboxed child (:func:`gear_harness.sandbox.run_in_child`, the time and memory limits of a cell); only one that
builds there is built here. The built-in problems, and run-time registrations, are built here directly, under an
alarm (on the main thread) and a guard catching every ``BaseException`` (a SIGINT of the user's still stops):
forking for them would cost every run a process per problem for code the package vouches for.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from .core import Method, Problem, ProblemFactory, Setting, Status
from .registry import Unavailable, available_problem_factory, from_plugin, get_method, parse_spec
from .sandbox import MAX_WAIT, death, interrupted, run_in_child, signal_name

#: the most timing runs a cell may be asked for (the time budget ends them sooner anyway)
MAX_REPEATS = 10_000
#: the most timing rounds a run may be asked for (each is a process per cell)
MAX_ROUNDS = 100
#: the smallest memory limit a cell may be given: Python with NumPy and SciPy loaded needs about this much
MIN_MEMORY_LIMIT = 2**30
#: the share of the machine's memory the cells in flight may take together, by default
MEMORY_SHARE = 0.75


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

    ``rounds``: how many interleaved timing rounds the repeats and the budget are shared over (see
    :mod:`gear_harness.runner`; 1: every cell timed at once after its accuracy run). ``thread_limit``: the threads
    the BLAS and OpenMP pools may use in a cell's solves (:func:`gear_harness.timing.limited_threads`); ``None``
    leaves them as they are (to time threaded BLAS). Each row records it, and the most threads a pool had while it
    was timed (``blas_threads``).

    The limits must fit what the platform can wait for: the hard limit (:attr:`hard_limit`) at most
    :data:`~gear_harness.sandbox.MAX_WAIT` seconds."""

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


def with_memory_limit(options: RunOptions, jobs: int) -> RunOptions:
    """``options`` with its memory limit resolved: :func:`default_memory_limit` for ``jobs`` cells when it is
    ``None``; ``0`` (none) when the machine's memory is unknown."""
    if options.memory_limit is not None:
        return options
    return dataclasses.replace(options, memory_limit=default_memory_limit(jobs) or 0)


def problem_key(problem: str, params: Iterable[tuple[str, Any]] | dict) -> str:
    """The identity of a problem with its parameters (a mapping or ``(name, value)`` pairs): the same problem
    always has the same key, however its parameters are ordered."""
    return json.dumps([problem, dict(params)], sort_keys=True, default=str)


@dataclass(frozen=True)
class Cell:
    """One point of the matrix. ``params`` are the problem's parameters as given (strings allowed)."""

    problem: str
    params: tuple[tuple[str, Any], ...]
    method: str
    setting: Setting

    @property
    def key(self) -> str:
        """A canonical identity of the cell: the same cell always has the same key (the key of its stored row)."""
        return json.dumps(
            {"problem": self.problem, "params": dict(self.params), "method": self.method, **self.setting.as_dict()},
            sort_keys=True,
            default=str,
        )

    @property
    def problem_key(self) -> str:
        """The identity of the cell's problem with its parameters (:func:`problem_key`)."""
        return problem_key(self.problem, self.params)


#: seconds a problem's factory may take to build when the caller names no time limit (a report's fingerprints)
DEFAULT_BUILD_LIMIT = 30.0


@dataclass(frozen=True)
class BuildFailure:
    """Why a problem could not be built in this process (:func:`build_problem`): ``status`` (``failed``,
    ``timeout`` or ``interrupted``), ``message`` naming the problem and what its factory did, and ``fatal``: the
    factory did worse than raise an ``Exception`` (it hung, crashed, or raised ``SystemExit`` or the like), so that
    its cells are not run (each would do it again): they get rows with this status and message."""

    status: str
    message: str
    fatal: bool = True


#: problem_key -> (the factory judged, its verdict in a sandboxed child: None when it built there,
#: else the BuildFailure); also the fatal failures of factories built here. One judgement per factory and process.
_VERDICTS: dict[str, tuple[ProblemFactory, BuildFailure | None]] = {}


class _BuildTimedOut(BaseException):
    """Raised by the alarm that bounds a build in this process."""


def _could_not(name: str, what: str) -> str:
    return f"problem {name!r} could not be built: {what}"


def _raised(exc: BaseException) -> str:
    if isinstance(exc, Exception):
        return f"{type(exc).__name__}: {exc}"
    return f"its factory raised {type(exc).__name__}({', '.join(repr(arg) for arg in exc.args)})"


def _build_here(factory: ProblemFactory, name: str, params: dict[str, Any],
                time_limit: float) -> Problem | BuildFailure:
    """``factory(**params)`` in this process, under an alarm of ``time_limit`` seconds (on the main thread; a timer
    already running is put back after) and a guard catching every ``BaseException``; a SIGINT that comes meanwhile
    still stops."""
    import signal
    import threading
    import time

    # an outer timer (a test runner's, say) is put back when the build ends; one due sooner bounds the build itself
    outer, interval = signal.getitimer(signal.ITIMER_REAL)
    alarm = threading.current_thread() is threading.main_thread() and not (outer and outer <= time_limit)
    started = time.monotonic()
    by_user: list[bool] = []
    previous: tuple[Any, Any] = (None, None)
    if alarm:
        def on_alarm(signum: int, frame: Any) -> None:
            raise _BuildTimedOut

        def on_interrupt(signum: int, frame: Any) -> None:
            by_user.append(True)
            raise KeyboardInterrupt

        try:
            previous = (signal.signal(signal.SIGALRM, on_alarm), signal.signal(signal.SIGINT, on_interrupt))
            signal.setitimer(signal.ITIMER_REAL, time_limit)
        except (ValueError, OSError):
            alarm = False
    try:
        return factory(**params)
    except _BuildTimedOut:
        return BuildFailure(str(Status.TIMEOUT), _could_not(name, f"its factory did not return within the time limit "
                                                                  f"of {time_limit:g} s"))
    except Exception as exc:  # noqa: BLE001 - the cells' own rows say why, built again in their own process
        return BuildFailure(str(Status.FAILED), _could_not(name, _raised(exc)), fatal=False)
    except KeyboardInterrupt as exc:
        if by_user or not alarm:  # the user's interrupt (or one that cannot be told from it): stop
            raise
        return BuildFailure(str(Status.FAILED), _could_not(name, _raised(exc)))
    except BaseException as exc:  # noqa: BLE001 - SystemExit … of a plugin costs its own rows only
        return BuildFailure(str(Status.FAILED), _could_not(name, _raised(exc)))
    finally:
        if alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            for signum, handler in zip((signal.SIGALRM, signal.SIGINT), previous):
                try:
                    signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
                except (ValueError, OSError, TypeError):
                    pass
            if outer:
                signal.setitimer(signal.ITIMER_REAL, max(outer - (time.monotonic() - started), 1e-3), interval)


def _probe_child(conn, factory: ProblemFactory, params: dict[str, Any]) -> None:
    """In a sandboxed child: build the problem, send ``None`` when it builds, else what it raised."""
    try:
        factory(**params)
        message = None
    except BaseException as exc:  # noqa: BLE001 - whatever a factory does, the parent goes on
        message = (isinstance(exc, Exception), _raised(exc)[:2000])
    conn.send(message)
    conn.close()


def _probe(factory: ProblemFactory, name: str, params: dict[str, Any], time_limit: float,
           memory_limit: int) -> BuildFailure | None:
    """The verdict of building a plugin's problem in a sandboxed child (``None``: it built)."""
    kind, payload = run_in_child(_probe_child, (factory, params), time_limit, memory_limit)
    if kind == "result":
        if payload is None:
            return None
        ordinary, text = payload
        return BuildFailure(str(Status.FAILED), _could_not(name, text), fatal=not ordinary)
    if kind == "timeout":
        return BuildFailure(str(Status.TIMEOUT), _could_not(name, f"its factory did not return within the time limit "
                                                                  f"of {time_limit:g} s"))
    status, _ = death(payload, memory_limit)
    if payload is not None and payload < 0:
        what = (f"its factory's process was killed by {signal_name(-payload)}" if interrupted(payload)
                else f"its factory's process crashed with {signal_name(-payload)}")
    else:
        what = f"its factory's process exited with code {payload}"
    return BuildFailure(str(status), _could_not(name, what))


def build_problem(name: str, params: Iterable[tuple[str, Any]] | dict | None = None, *,
                  time_limit: float = DEFAULT_BUILD_LIMIT, memory_limit: int = 0) -> Problem | BuildFailure:
    """The problem ``name`` built with ``params`` in this process, or the :class:`BuildFailure` that says why not;
    never raises for what the factory does (an unknown name, or an unavailable plugin, is a failure too).

    A plugin's factory is first built once in a sandboxed child under ``time_limit`` seconds and ``memory_limit``
    bytes (0: none); the verdict is kept for the process (per factory and parameters), so that a factory that hangs
    or crashes costs its time once. A factory that builds there, and any other, is built here under an alarm of
    ``time_limit`` and a guard (see the module docstring)."""
    params = dict(params or {})
    try:
        factory = available_problem_factory(name)
        key = problem_key(name, factory.values(**params))
    except Exception as exc:  # noqa: BLE001
        return BuildFailure(str(Status.FAILED), _could_not(name, f"{type(exc).__name__}: {exc}"), fatal=False)
    judged = _VERDICTS.get(key)
    verdict = judged[1] if judged is not None and judged[0] is factory else None
    if judged is None or judged[0] is not factory:
        if from_plugin("problem", name):
            verdict = _probe(factory, name, params, time_limit, memory_limit)
            if verdict is None or verdict.status != str(Status.INTERRUPTED):
                _VERDICTS[key] = (factory, verdict)
    if verdict is not None:
        return verdict
    built = _build_here(factory, name, params, time_limit)
    if isinstance(built, BuildFailure) and built.fatal:
        _VERDICTS[key] = (factory, built)
    return built


class BuiltProblems:
    """The problems of one run, each built once in this process (:func:`build_problem`, under ``time_limit``
    seconds and ``memory_limit`` bytes) and kept by :func:`problem_key`; a problem that could not be built is kept
    as its :class:`BuildFailure` (:meth:`failure`), and :meth:`get` gives ``None`` for it."""

    def __init__(self, time_limit: float = DEFAULT_BUILD_LIMIT, memory_limit: int = 0) -> None:
        self.time_limit = time_limit
        self.memory_limit = memory_limit
        self._built: dict[str, Problem | BuildFailure] = {}

    def put(self, name: str, problem: Problem | BuildFailure, params: Any = None) -> None:
        """Keep ``problem``, built as ``name`` with its own parameters (a failure: with ``params``)."""
        key = problem_key(name, problem.params if isinstance(problem, Problem) else params or {})
        self._built.setdefault(key, problem)

    def build(self, name: str, params: Iterable[tuple[str, Any]] | dict) -> Problem | BuildFailure:
        """The problem ``name`` with ``params`` or its :class:`BuildFailure`, built on first use."""
        key = problem_key(name, params)
        if key not in self._built:
            self._built[key] = build_problem(name, params, time_limit=self.time_limit,
                                             memory_limit=self.memory_limit)
        return self._built[key]

    def get(self, name: str, params: Iterable[tuple[str, Any]] | dict) -> Problem | None:
        """The problem ``name`` with ``params``, built on first use; ``None`` when it cannot be built."""
        problem = self.build(name, params)
        return problem if isinstance(problem, Problem) else None

    def failure(self, name: str, params: Iterable[tuple[str, Any]] | dict) -> BuildFailure | None:
        """Why the problem ``name`` with ``params`` could not be built (built on first use); ``None`` when it was."""
        problem = self.build(name, params)
        return problem if isinstance(problem, BuildFailure) else None


@dataclass(frozen=True)
class Matrix:
    """What to run: problem specs (``"name"`` or ``"name:key=value,…"``), method names, the relative
    tolerances of adaptive methods, the steps of fixed-step ones, and an optional fixed ``atol``."""

    problems: Sequence[str]
    methods: Sequence[str]
    rtols: Sequence[float] = (1e-4, 1e-6, 1e-8, 1e-10)
    steps: Sequence[float] = (1e-2, 1e-3)
    atol: float | None = None

    def cells(self, built: BuiltProblems | None = None) -> list[Cell]:
        """Every cell, once; an unloadable method still gets its rows (they will say ``unavailable``).

        A cell holds the problem's parameters as the problem resolved them (converted, defaults filled
        in), so ``pendulum`` and ``pendulum:rate=0.3`` are the same cell. A bad spec raises ``ValueError``.
        ``built``: where the problems built to resolve the parameters are kept, for the run to use again.
        """
        cells: dict[str, Cell] = {}
        for spec in self.problems:
            params = tuple(sorted(resolved_params(spec, built).items()))
            name, _ = parse_spec(spec)
            for method_name in self.methods:
                method = get_method(method_name)
                for setting in settings_for(method, self.rtols, self.steps, self.atol):
                    cell = Cell(name, params, method_name, setting)
                    cells.setdefault(cell.key, cell)
        return list(cells.values())


def resolved_params(spec: str, built: BuiltProblems | None = None) -> dict[str, Any]:
    """The parameters of the problem ``spec`` as the problem resolves them (converted, defaults filled in).
    A bad name or value raises (``UnknownNameError``, ``ValueError``); a factory that fails while it builds valid
    parameters (:func:`build_problem`) does not: its validated values stand in, and its cells become failure rows.
    ``built``: keeps the problem built here, or its failure, and gives the limits of the build."""
    name, given = parse_spec(spec)
    factory = available_problem_factory(name)
    values = factory.values(**given)
    problem = (build_problem(name, given) if built is None else
               build_problem(name, given, time_limit=built.time_limit, memory_limit=built.memory_limit))
    if isinstance(problem, BuildFailure):  # the cells' rows say why it cannot be built
        if built is not None:
            built.put(name, problem, values)
        return values
    if built is not None:
        built.put(name, problem)
    return dict(problem.params)


def settings_for(method: Method | Unavailable, rtols, steps, atol) -> list[Setting]:
    """The settings a method runs at: tolerances if it is adaptive, steps if it is fixed-step."""
    if isinstance(method, Unavailable):
        return [Setting(rtol=r, atol=atol) for r in rtols]
    try:
        adaptive, fixed_step = bool(method.capabilities.adaptive), bool(method.capabilities.fixed_step)
    except Exception:  # noqa: BLE001 - capabilities that raise: the rows of the tolerances say why
        return [Setting(rtol=r, atol=atol) for r in rtols]
    out: list[Setting] = []
    if adaptive:
        out += [Setting(rtol=r, atol=atol) for r in rtols]
    if fixed_step:
        out += [Setting(h=h) for h in steps]
    return out


def resolve_atol(problem: Problem, rtol: float | None, atol: Any = None):
    """The atol a solve at ``rtol`` uses: ``atol`` when given, else the problem's suggestion at ``rtol``
    (``None`` for a fixed-step solve, without ``rtol``)."""
    return atol if atol is not None or rtol is None else problem.suggested_atol(rtol)

"""The run model: what to run (:class:`Matrix` of :class:`Cell` s) and how (:class:`RunOptions`), with its limits.

A *cell* is one (problem with its parameters, method, setting). :class:`Matrix` expands problem specs × methods
× tolerances or steps into cells, each once; :func:`problem_key` is the one identity of a problem with its
parameters (the key of a cell's problem everywhere a run keys by problem), and :class:`BuiltProblems` holds the
problems a run has built in this process, one build per identity. :func:`resolve_atol` is the one rule for the
atol a solve uses.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from .core import Method, Problem, Setting
from .registry import Unavailable, available_problem_factory, get_method, get_problem, parse_spec
from .sandbox import MAX_WAIT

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


class BuiltProblems:
    """The problems of one run, each built once in this process and kept by :func:`problem_key`; a problem whose
    factory raised is kept as ``None`` (its cells' rows say why, built again in their own process)."""

    def __init__(self) -> None:
        self._built: dict[str, Problem | None] = {}

    def put(self, name: str, problem: Problem) -> None:
        """Keep ``problem``, built as ``name`` with its own parameters."""
        self._built.setdefault(problem_key(name, problem.params), problem)

    def get(self, name: str, params: Iterable[tuple[str, Any]] | dict) -> Problem | None:
        """The problem ``name`` with ``params``, built on first use; ``None`` when its factory raises."""
        key = problem_key(name, params)
        if key not in self._built:
            try:
                self._built[key] = get_problem(name, **dict(params))
            except Exception:  # noqa: BLE001 - the cells' own rows say why the problem cannot be built
                self._built[key] = None
        return self._built[key]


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
    A bad name or value raises (``UnknownNameError``, ``ValueError``); a factory that raises while it
    builds valid parameters does not: its validated values stand in, and its cells become failure rows.
    ``built``: keeps the problem built here."""
    name, given = parse_spec(spec)
    factory = available_problem_factory(name)
    values = factory.values(**given)
    try:
        problem = factory(**given)
    except Exception:  # noqa: BLE001 - the cells' rows say why it cannot be built
        return values
    if built is not None:
        built.put(name, problem)
    return dict(problem.params)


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


def resolve_atol(problem: Problem, rtol: float | None, atol: Any = None):
    """The atol a solve at ``rtol`` uses: ``atol`` when given, else the problem's suggestion at ``rtol``
    (``None`` for a fixed-step solve, without ``rtol``)."""
    return atol if atol is not None or rtol is None else problem.suggested_atol(rtol)

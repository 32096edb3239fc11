"""What a sweep is: its spec (what to sweep, how), its values, and one point of it (the steady response there).

Frozen data and the registry's checks of a spec, without solving anything; :mod:`gear_harness.studies.sweep`
solves the points, :mod:`gear_harness.studies.sweep_store` stores them. Symbols: those of
:mod:`gear_harness.studies.sweep` (Ω the mesh frequency ratio, x, x', T = 2π/Ω).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import Status
from ..registry import Unavailable, available_problem_factory, get_method
from ..validate import check_atol, check_rtol, check_step, number_text
from .response import MAX_PERIOD, NOT_PERIODIC, PERIOD_TOL

#: the problem family the sweep was written for, and the parameters a sweep sets on each of its points
DEFAULT_PROBLEM = "gear-pair"
DEFAULT_PARAMETER = "Omega"
SWEEP_OWNED = ("x0", "v0", "settle_periods", "periods")
#: forcing periods of settling and measured per point: the issue's defaults. Their sum, 214, fits the
#: factory's MAX_CYCLES (2000 cycles of the fastest term) for Ω ≥ 0.107 with the five stiffness harmonics
DEFAULT_SETTLE_PERIODS = 150
DEFAULT_MEASURED_PERIODS = 64
DEFAULT_METHOD = "cvode-bdf"
DEFAULT_RTOL = 1e-6
#: output points per forcing period over the measured window; the Poincaré instants are every such point
POINTS_PER_PERIOD = 64
#: the status of a point whose problem could not be built (a parameter or the continued state out of range)
INVALID = "invalid"
#: rounding of swept values, so that an up- and a down-sweep of the same range hold the same numbers
VALUE_DIGITS = 12
#: swept values are told apart to 9 decimal places (a stored point is matched to its value so, and the points of
#: an up- and a down-sweep are paired so): a step, and a start or stop other than 0, must be at least this
MIN_STEP = 1e-8
#: the most points of one sweep: at the defaults (214 forcing periods a point) about a second each, so hours of
#: solving; a finer step is a narrower range
MAX_POINTS = 10_000


# ---------------------------------------------------------------------------------------------
# The spec and the point
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep. Frozen; ``fixed`` may be given as a mapping and is kept as sorted ``(name, value)`` pairs.

    ``problem``: the problem family (``"gear-pair"``), whose factory must take ``Omega``, ``x0``, ``v0``,
    ``settle_periods`` and ``periods``. ``fixed``: its other parameters (``backlash``, ``zeta``, ``Fm``,
    ``Fah``, ``harmonics``, …), defaults for the rest. ``parameter``: the swept one (Ω by default); values
    ``start, start ± step, …`` up to ``stop`` (``+`` for ``direction="up"``, which needs start ≤ stop, ``−``
    for ``"down"``, which needs start ≥ stop). ``settle_periods``/``measured_periods``: forcing periods
    T = 2π/Ω before and in the measured window; the Poincaré samples are at its start and after each of
    its periods. ``method``/``rtol``/``atol``: the registered method and its tolerances (``atol`` None:
    the problem's ``atol_for(rtol)``). ``points_per_period``: output points per forcing period in the
    window; ``period_tol``/``max_period``: see :func:`response_period`. ``restart_at_switches``: stop the
    integration at every crossing of the problem's ``switches`` (the exact dead zone's kinks x = ±1) and
    restart there, so that no step carries a kink (a SciPy method only, through its terminal events, as the
    computed references do); off, the method steps across the kinks. Left out of :attr:`key` when off.
    ``h``: the step of a fixed-step method (then ``rtol`` is not used); left out of :attr:`key` when None.
    ``continuation``: each point starts from the previous point's end state (the default: it follows one
    branch through a hysteresis); off, every point starts from the problem's own x0, x'0, so the points are
    independent (they can run side by side, and show which branch the initial state falls on); left out of
    :attr:`key` when on.

    Structural errors (a step ≤ 0, a start beyond the stop for the direction, …) raise ``ValueError``
    here; names the registry must judge (the problem, the parameter, the fixed values) are checked by
    :func:`sweep_values`, which :func:`run_sweep` calls first.
    """

    start: float
    stop: float
    step: float
    direction: str = "up"
    problem: str = DEFAULT_PROBLEM
    fixed: tuple[tuple[str, Any], ...] = ()
    parameter: str = DEFAULT_PARAMETER
    settle_periods: int = DEFAULT_SETTLE_PERIODS
    measured_periods: int = DEFAULT_MEASURED_PERIODS
    method: str = DEFAULT_METHOD
    rtol: float = DEFAULT_RTOL
    atol: float | None = None
    points_per_period: int = POINTS_PER_PERIOD
    period_tol: float = PERIOD_TOL
    max_period: int = MAX_PERIOD
    restart_at_switches: bool = False
    h: float | None = None
    continuation: bool = True

    def __post_init__(self) -> None:
        fixed = dict(self.fixed) if not isinstance(self.fixed, Mapping) else dict(self.fixed.items())
        object.__setattr__(self, "fixed", tuple(sorted(fixed.items())))
        for name in ("start", "stop", "step", "period_tol"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ValueError(f"SweepSpec: {name}={value!r} must be a finite number")
        if self.step <= 0:
            raise ValueError(f"SweepSpec: step={self.step!r} must be > 0 (the direction gives the sign)")
        if self.direction not in ("up", "down"):
            raise ValueError(f"SweepSpec: direction={self.direction!r} must be 'up' or 'down'")
        if self.direction == "up" and self.start > self.stop:
            raise ValueError(f"SweepSpec: an up-sweep needs start ≤ stop; got start={self.start!r} > "
                             f"stop={self.stop!r} (use direction='down', or swap them)")
        if self.direction == "down" and self.start < self.stop:
            raise ValueError(f"SweepSpec: a down-sweep needs start ≥ stop; got start={self.start!r} < "
                             f"stop={self.stop!r} (use direction='up', or swap them)")
        count = self.point_count()
        if count > MAX_POINTS:
            # a short step text that is ≥ the least step allowed (4 digits, rounded up by the 1e-3 added)
            least = float(f"{abs(self.stop - self.start) / (MAX_POINTS - 1) * (1 + 1e-3):.4g}")
            counted = f"{count:.4g} points" if math.isfinite(count) else "more than 1e308 points"
            raise ValueError(f"SweepSpec: start={self.start!r} to stop={self.stop!r} at step={self.step!r} is "
                             f"{counted}; allowed: at most {MAX_POINTS} points a sweep (MAX_POINTS), here "
                             f"step ≥ {number_text(least)}, or a narrower range")
        if self.step < MIN_STEP:
            raise ValueError(f"SweepSpec: step={self.step!r} is too small; allowed: step ≥ {number_text(MIN_STEP)} "
                             "(swept values are told apart to 9 decimal places)")
        for name in ("start", "stop"):
            value = getattr(self, name)
            omega = self.parameter == DEFAULT_PARAMETER  # the forcing period is 2π/Ω: Ω > 0
            if omega and not value > 0:
                raise ValueError(f"SweepSpec: {name}={value!r} is not allowed: {self.parameter} must be > 0 (the "
                                 f"forcing period is 2π/{self.parameter})")
            if value != 0 and abs(value) < MIN_STEP:
                allowed = f"{self.parameter} ≥ " if omega else "0 or a magnitude ≥ "
                raise ValueError(f"SweepSpec: {name}={value!r} rounds to 0 at the 9 decimal places swept values are "
                                 f"told apart by; allowed: {allowed}{number_text(MIN_STEP)}")
        check_rtol(self.rtol)
        check_atol(self.atol)
        for name, least in (("settle_periods", 0), ("measured_periods", 2), ("points_per_period", 4),
                            ("max_period", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise ValueError(f"SweepSpec: {name}={value!r} must be an integer ≥ {least}")
        if self.h is not None:
            check_step(self.h)
        if not isinstance(self.continuation, bool) or not isinstance(self.restart_at_switches, bool):
            raise ValueError(f"SweepSpec: continuation={self.continuation!r} and restart_at_switches="
                             f"{self.restart_at_switches!r} must be True or False")
        if not self.period_tol > 0:
            raise ValueError(f"SweepSpec: period_tol={self.period_tol!r} must be > 0")
        owned = sorted({self.parameter, *SWEEP_OWNED} & set(fixed))
        if owned:
            raise ValueError(f"SweepSpec: fixed parameters {', '.join(owned)} are set by the sweep itself "
                             f"(the swept {self.parameter!r}, the continued state x0, v0, and the periods)")

    @property
    def fixed_params(self) -> dict[str, Any]:
        return dict(self.fixed)

    @property
    def key(self) -> str:
        """The canonical JSON of the spec: the sweep's key in a :class:`SweepStore`."""
        fields = dataclasses.asdict(self)
        # the keys of sweeps stored before these options existed are unchanged
        for name, default in (("restart_at_switches", False), ("h", None), ("continuation", True)):
            if fields[name] == default:
                del fields[name]
        return json.dumps(fields, sort_keys=True, separators=(",", ":"), default=str)

    def reversed(self) -> SweepSpec:
        """The same sweep in the other direction, over the same values."""
        values = self.values()
        return dataclasses.replace(self, start=values[-1], stop=self.start,
                                   direction="down" if self.direction == "up" else "up")

    def point_count(self) -> int | float:
        """The number of :meth:`values`, from start, stop and step alone (no list is built): ``inf`` when it
        overflows."""
        steps = abs(self.stop - self.start) / self.step + 1e-9
        return math.floor(steps) + 1 if math.isfinite(steps) else math.inf

    def values(self) -> tuple[float, ...]:
        """The swept values in sweep order: ``start + k·step`` (up) or ``start − k·step`` (down), k = 0, 1, …
        while within ``stop`` (to a relative 1e-9 of the step), rounded to 12 digits; at most
        :data:`MAX_POINTS` (the spec refuses more)."""
        sign = 1.0 if self.direction == "up" else -1.0
        return tuple(round(self.start + sign * k * self.step, VALUE_DIGITS) for k in range(self.point_count()))


@dataclass(frozen=True)
class SweepPoint:
    """One value of a sweep: the steady response there, or why there is none.

    ``index``: its place in the sweep; ``value``: the swept parameter's value (Ω). Of x over the measured
    window (on its grid of ``points_per_period`` per forcing period): ``amplitude`` = half the
    peak-to-peak, ``rms`` about the mean (over whole periods), ``mean``, ``min``, ``max``. ``regime``: the
    contact regime (:func:`contact_regime`); ``period``: the period of the response in forcing periods,
    None when not periodic up to the spec's ``max_period`` (:func:`response_period`);
    ``poincare_x``/``poincare_v``: the stroboscopic samples x(τ0 + jT), x'(τ0 + jT), j = 0 … measured
    periods, τ0 the start of the window, for a bifurcation diagram. ``start_state``: (x0, x'0) it was
    solved from; ``continued``: whether that was the previous point's end state; ``end_state``: (x, x') at
    the end of its span, where the next point starts (None when the solve failed). ``status``: a
    :class:`~gear_harness.core.Status` value, or ``"invalid"`` when the problem could not be built;
    ``message`` says why. ``nfev`` (counted by the harness), ``nsteps`` (the method's), ``wall_s``: the
    solve. A failed point has NaN numbers, no regime and no samples. ``fingerprint``: the definitions it was
    computed with (:func:`point_fingerprint`: the problem's, with its parameters and start state, and the
    method's; ``""`` when the problem could not be built); a stored point whose fingerprint is not today's is
    stale and solved again. ``commit``: the harness's git commit (``+dirty`` when its code was changed) of
    the run that stored it; ``host``: the machine that solved it, whose clock ``wall_s`` is.
    """

    index: int
    value: float
    status: str
    message: str = ""
    amplitude: float = math.nan
    rms: float = math.nan
    mean: float = math.nan
    min: float = math.nan
    max: float = math.nan
    regime: str | None = None
    period: int | None = None
    poincare_x: tuple[float, ...] = ()
    poincare_v: tuple[float, ...] = ()
    start_state: tuple[float, float] = (math.nan, math.nan)
    continued: bool = False
    end_state: tuple[float, float] | None = None
    nfev: int | None = None
    nsteps: int | None = None
    wall_s: float = math.nan
    fingerprint: str = ""
    commit: str = ""
    host: str = ""

    @property
    def ok(self) -> bool:
        return self.status == Status.OK.value

    @property
    def period_label(self) -> str:
        """``"1"``, ``"2"``, … or ``"not periodic"`` (``""`` for a failed point)."""
        if not self.ok:
            return ""
        return NOT_PERIODIC if self.period is None else str(self.period)

    def to_json(self) -> str:
        """The point as JSON (NaN as null), read back by :meth:`from_json`."""
        def clean(value: Any) -> Any:
            if isinstance(value, float) and not math.isfinite(value):
                return None
            if isinstance(value, (list, tuple)):
                return [clean(v) for v in value]
            return value
        return json.dumps({k: clean(v) for k, v in dataclasses.asdict(self).items()}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> SweepPoint:
        data = json.loads(text)
        for name in ("amplitude", "rms", "mean", "min", "max", "wall_s"):
            data[name] = math.nan if data.get(name) is None else float(data[name])
        for name in ("poincare_x", "poincare_v"):
            data[name] = tuple(float(v) for v in data.get(name) or ())
        data["start_state"] = tuple(math.nan if v is None else float(v) for v in data["start_state"])
        if data.get("end_state") is not None:
            data["end_state"] = tuple(float(v) for v in data["end_state"])
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def sweep_values(spec: SweepSpec) -> tuple[float, ...]:
    """The spec's values after the registry's checks: ``ValueError`` naming an unknown problem parameter
    (the swept one or a fixed one) with the allowed ones, a swept parameter that is not a number, or a
    fixed value the factory refuses; ``RuntimeError`` when the problem or the method is unavailable."""
    factory = available_problem_factory(spec.problem)
    declared = {p.name: p for p in factory.parameters}
    missing = sorted({DEFAULT_PARAMETER, *SWEEP_OWNED} - set(declared))
    if missing:
        raise ValueError(f"problem {spec.problem!r} cannot be swept: it has no parameter {', '.join(missing)}")
    if spec.parameter not in declared:
        raise ValueError(f"SweepSpec: parameter={spec.parameter!r} is not a parameter of {spec.problem!r}; "
                         f"allowed: {', '.join(n for n in declared if n not in SWEEP_OWNED)}")
    if declared[spec.parameter].kind is not float:
        raise ValueError(f"SweepSpec: parameter={spec.parameter!r} of {spec.problem!r} is not a float; only "
                         "real parameters can be swept")
    factory.values(**spec.fixed_params)  # a bad fixed value is the user's error: raise before any solve
    method = get_method(spec.method)
    if isinstance(method, Unavailable):
        raise RuntimeError(f"method {spec.method!r} is unavailable: {method.reason}")
    return spec.values()


def check_ends(spec: SweepSpec) -> None:
    """The problem factory's checks of the first and the last value of ``spec``, with its fixed parameters and
    periods (``ValueError`` with the factory's message, naming the value and what is allowed): what ``gear-harness
    sweep`` refuses before any solve, as ``run`` refuses a bad problem parameter. For a factory whose ranges are
    intervals and whose span check is monotone in the swept value (the gear pair's), every value between passes
    too; a value the factory still refuses when the point is built (its continued state out of range) is an
    ``"invalid"`` point."""
    factory = available_problem_factory(spec.problem)
    for value in (spec.start, spec.values()[-1]):
        factory.values(**{**spec.fixed_params, spec.parameter: value, "settle_periods": spec.settle_periods,
                          "periods": spec.measured_periods})


def output_grid(settle_time: float, t_end: float, periods: int, points_per_period: int) -> np.ndarray:
    """``periods · points_per_period + 1`` equal steps from ``settle_time`` to ``t_end`` (exactly)."""
    count = periods * points_per_period
    grid = settle_time + (t_end - settle_time) * np.arange(count + 1) / count
    grid[-1] = t_end
    return grid


def canonical(spec: SweepSpec) -> SweepSpec:
    """``spec`` with its fixed values converted by the problem factory (``harmonics="0"`` → ``0``, …), so that
    one sweep has one key however its values were written. ``ValueError`` for a value the factory refuses."""
    factory = available_problem_factory(spec.problem)
    if not spec.fixed:
        return spec
    values = factory.values(**spec.fixed_params)
    return dataclasses.replace(spec, fixed={name: values[name] for name, _ in spec.fixed})

"""The data model: problems, methods, settings and solutions.

Everything a plugin author needs to know is written here, once, as the contract of each class.

Glossary (used the same way throughout the code base)
-----------------------------------------------------
``y' = f(t, y)``     the initial value problem, ``f`` is ``Problem.rhs``, ``y(t0) = y0``.
``J = df/dy``        the Jacobian, ``Problem.jac`` (dense ``ndarray`` or ``scipy.sparse`` matrix).
``rtol``, ``atol``   relative and absolute tolerances of an adaptive method; the local error of
                     component i is held near ``rtol * |y_i| + atol_i``.
``h``                the step of a fixed-step method.
``t_eval``           the grid on which a method reports the solution (100 equal intervals of the span).
``nfev`` …           the work counters, see :class:`Counters`.
"""

from __future__ import annotations

import abc
import cmath
import difflib
import enum
import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .hashing import definition_hash
from .validate import parse_complex, parse_float, parse_int

ArrayFunction = Callable[[float, np.ndarray], np.ndarray]


class Status(str, enum.Enum):
    """The outcome of one cell of a run. Every outcome is a row; none is dropped."""

    OK = "ok"  #: the method reached t_end
    FAILED = "failed"  #: the method stopped early (step-size underflow, step limit, exception …)
    DIVERGED = "diverged"  #: the solution contains NaN or Inf
    TIMEOUT = "timeout"  #: the per-cell time limit ran out
    UNSUPPORTED = "unsupported"  #: the method's traits do not fit the problem
    UNAVAILABLE = "unavailable"  #: the method could not be loaded (missing dependency)
    #: the cell's process was ended from outside (kill -9, the OOM killer, a SIGINT that reached only the
    #: cell): not a result of the method; a resumed run runs the cell again
    INTERRUPTED = "interrupted"

    def __str__(self) -> str:
        return self.value


# ---------------------------------------------------------------------------------------------
# Problems
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Event:
    """A scalar function ``g(t, y)`` whose zeros are located during a solve.

    ``direction`` > 0 keeps only zeros where g rises, < 0 where it falls, 0 keeps both.
    ``terminal``: the solve stops at the first zero kept (see :class:`Method`, item 4); only sent to methods
    with the ``terminal_events`` trait. :func:`gear_harness.switching.restarted_solve` uses it to restart at
    ``Problem.switches``.
    """

    name: str
    fun: Callable[[float, np.ndarray], float]
    direction: float = 0.0
    terminal: bool = False


@dataclass(frozen=True)
class QuantityOfInterest:
    """A named scalar read from a numerical solution: ``value(t*, y(t*))`` at the first zero t* of
    ``event`` (for instance the peak angle of a pendulum: the first zero of θ' falling).

    ``exact`` is its exact value when one is known; errors are then reported absolute and in percent.
    """

    name: str
    event: Event
    value: Callable[[float, np.ndarray], float]
    exact: float | None = None
    description: str = ""
    unit: str = ""


@dataclass(frozen=True)
class SecondOrderForm:
    """The same problem written as ``x'' = accel(t, x, x')`` with ``n_dof`` unknowns ``x``.

    The first-order state is ``y = [x, x']``; a method with the trait ``needs_second_order`` works on
    this form and must report its results in the first-order state.
    """

    accel: Callable[[float, np.ndarray, np.ndarray], np.ndarray]
    n_dof: int


@runtime_checkable
class Reference(Protocol):
    """What the metrics need of a reference solution.

    ``kind`` is ``"exact"``, ``"published"`` or ``"computed"``; ``source`` says where it comes from.
    ``final()`` is y at ``t_span[1]``; ``values(t)`` the values at the times ``t`` (shape
    ``(len(t), n)``), or ``None`` when the reference has no trajectory (published end values).
    ``error`` is the reference's own error estimate in the err_final sense (0 for an exact one).
    """

    kind: str
    source: str

    def final(self) -> np.ndarray: ...

    def values(self, t: np.ndarray) -> np.ndarray | None: ...

    @property
    def error(self) -> float: ...


@dataclass(frozen=True, eq=False)
class ExactReference:
    """An exact solution ``solution(t) -> y`` (t an array of shape (m,), result shape (m, n))."""

    solution: Callable[[np.ndarray], np.ndarray]
    t_end: float
    source: str
    kind: str = "exact"

    def final(self) -> np.ndarray:
        return np.asarray(self.solution(np.array([self.t_end])))[0]

    def values(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(self.solution(np.asarray(t, dtype=float)))

    @property
    def error(self) -> float:
        return 0.0


@dataclass(frozen=True, eq=False)
class PublishedReference:
    """End values published with a problem (for instance by the IVP Test Set), with their source."""

    y_end: tuple[float, ...]
    source: str
    kind: str = "published"
    published_error: float = 0.0

    def final(self) -> np.ndarray:
        return np.array(self.y_end, dtype=float)

    def values(self, t: np.ndarray) -> None:
        return None

    @property
    def error(self) -> float:
        return self.published_error


def _default_atol(rtol: float) -> float:
    return rtol


@dataclass(frozen=True, eq=False)
class Problem:
    """An initial value problem ``y' = rhs(t, y)``, ``y(t_span[0]) = y0``, with its provenance.

    Contract:

    1. ``rhs(t, y)`` returns a new 1-D float array of the shape of ``y0``; it has no side effects and never
       writes into ``y`` (the method's state; the runner checks, see :class:`gear_harness.instrument.ProblemBreach`).
    2. ``jac(t, y)``, when given, returns ``df/dy`` of shape ``(n, n)`` as a dense array or a ``scipy.sparse``
       matrix (then ``jac_sparsity`` may give its pattern), and never writes into ``y`` either.
    3. ``reference`` (see :class:`Reference`) is what the errors are measured against; ``None`` means
       errors are not computed.
    4. ``atol_for(rtol)`` is the absolute tolerance the problem suggests for a relative tolerance
       (scalar or per component: components of stiff problems span many magnitudes).
    5. ``params`` are the parameter values the problem was built with; they become result columns.
    6. ``qoi`` lists the quantities of interest (see :class:`QuantityOfInterest`).
    7. ``second_order`` gives the second-order form for methods that need one.
    8. ``switches`` are the surfaces g(t, y) = 0 where ``rhs`` is not smooth (a kink or a jump); a
       computed reference restarts its integration at each crossing (see :mod:`gear_harness.references`).
    9. ``symbolic``, when given, is the right-hand side once more, written for any library of symbolic or
       numeric operations: ``symbolic(ops, t, y)`` returns a sequence of ``n`` items, the components of
       ``rhs(t, y)``, built from ``t``, the items of ``y`` (a sequence of ``n``), numbers, the operators
       ``+ - * /``, ``**`` with a number as exponent, and ``ops.sin``, ``ops.cos``, ``ops.exp``, and nothing
       else (no comparisons, no branches on values, no NumPy or ``math`` calls of its own). With the
       ``numpy`` module as ``ops`` and floats as ``t`` and ``y`` it computes ``rhs(t, y)`` (to rounding);
       with a symbolic library as ``ops`` (heyoka, for instance) and its variables as ``t`` and ``y`` it
       builds the expressions a method such as ``heyoka`` compiles. It is a pure function of its arguments
       (its constants are fixed when the problem is built), so a method may cache what it builds from it.
       ``None``: the problem gives none (for instance where ``rhs`` is not smooth). It is not part of the
       fingerprint: a change to it must come with the same change to ``rhs``.
    """

    name: str
    rhs: ArrayFunction
    y0: np.ndarray
    t_span: tuple[float, float]
    jac: Callable[[float, np.ndarray], Any] | None = None
    jac_sparsity: Any = None
    stiff: bool = False
    tags: frozenset[str] = frozenset()
    reference: Reference | None = None
    description: str = ""
    citation: str = ""
    second_order: SecondOrderForm | None = None
    qoi: tuple[QuantityOfInterest, ...] = ()
    atol_for: Callable[[float], float | np.ndarray] = _default_atol
    params: Mapping[str, Any] = field(default_factory=dict)
    component_names: tuple[str, ...] | None = None
    switches: tuple[Event, ...] = ()
    symbolic: Callable[[Any, Any, Sequence[Any]], Sequence[Any]] | None = None

    def __post_init__(self) -> None:
        y0 = np.array(self.y0, dtype=float)
        y0.setflags(write=False)
        object.__setattr__(self, "y0", y0)
        object.__setattr__(self, "t_span", (float(self.t_span[0]), float(self.t_span[1])))
        object.__setattr__(self, "tags", frozenset(self.tags))
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))
        if y0.ndim != 1 or y0.size == 0:
            raise ValueError(f"problem {self.name!r}: y0 must be a non-empty 1-D array, got shape {y0.shape}")
        if not self.t_span[1] > self.t_span[0]:
            raise ValueError(f"problem {self.name!r}: t_span must increase, got {self.t_span}")

    @property
    def n(self) -> int:
        """The number of unknowns."""
        return self.y0.size

    @property
    def t0(self) -> float:
        return self.t_span[0]

    @property
    def t_end(self) -> float:
        return self.t_span[1]

    def suggested_atol(self, rtol: float) -> float | np.ndarray:
        return self.atol_for(rtol)

    @property
    def fingerprint(self) -> str:
        """A hash of the problem's definition: its code, parameters, initial values, span and switches.

        Results stored under another fingerprint are stale (see :mod:`gear_harness.fingerprint`).
        """
        switches = [(e.name, e.direction) for e in self.switches]
        return definition_hash(self.rhs, self.jac, self.name, dict(self.params), self.y0.tolist(), self.t_span,
                               switches)


def _parse_bool(text: str) -> bool:
    try:
        return _BOOLEANS[text.strip(" \t").lower()]
    except KeyError:
        raise ValueError("is not a bool; allowed: true or false (also yes/no, 1/0)") from None


_BOOLEANS = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}

#: how a value given as text (from the command line) is read, by kind: ASCII literals only (see
#: :mod:`gear_harness.validate`); each raises ``ValueError`` with what is allowed
_COERCE: dict[type, Callable[[str], Any]] = {
    float: parse_float,
    int: parse_int,
    complex: parse_complex,
    str: str,
    bool: _parse_bool,
}

_KIND_TEXT = {float: "a float", int: "an int", complex: "a complex number", bool: "a bool", str: "a str"}


def _as_kind(value: Any, kind: type) -> Any:
    """A Python value as ``kind``, or ``_WRONG_KIND``: a float takes any real number but a bool, an int any
    integer but a bool (not a float, even 3.0), a complex any number but a bool, a bool only a bool."""
    if kind is float and isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        return float(value)
    if kind is int and isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
        return int(value)
    if kind is complex and isinstance(value, numbers.Complex) and not isinstance(value, (bool, np.bool_)):
        return complex(value)
    if kind is bool and isinstance(value, (bool, np.bool_)):
        return bool(value)
    return _WRONG_KIND


_WRONG_KIND = object()


@dataclass(frozen=True)
class Parameter:
    """A parameter of a problem family: its name, default, type and what values are allowed.

    ``choices`` lists the allowed values when they are few; ``check(value)`` returns ``None`` or a
    message saying what is allowed (for instance "must be < 0"; :func:`gear_harness.validate.bounded` makes one
    for a range). A value given as text is read as an ASCII literal of ``kind`` (see
    :mod:`gear_harness.validate`); a float or complex value must be finite.
    """

    name: str
    default: Any
    kind: type = float
    doc: str = ""
    choices: tuple[Any, ...] | None = None
    check: Callable[[Any], str | None] | None = None

    def coerce(self, value: Any, problem: str) -> Any:
        """``value`` (a string from the command line, or a Python value) as a valid value of this parameter;
        ``ValueError`` naming the parameter, the value and what is allowed otherwise."""
        where = f"problem {problem!r}: parameter {self.name}"
        kind = _KIND_TEXT.get(self.kind, f"a {self.kind.__name__}")
        if isinstance(value, str) and self.kind is not str:
            reader = _COERCE.get(self.kind)
            if reader is None:
                raise ValueError(f"{where}={value!r} cannot be given as text (it is {kind})")
            try:
                value = reader(value)
            except ValueError as exc:
                raise ValueError(f"{where}={value!r} is not {kind}: it {exc}") from None
        elif self.kind in (float, int, complex, bool):
            converted = _as_kind(value, self.kind)
            if converted is _WRONG_KIND:
                raise ValueError(f"{where}={value!r} is not {kind} (it is a {type(value).__name__})")
            value = converted
        if self.choices is not None and value not in self.choices:
            raise ValueError(f"{where}={value!r} is not allowed; allowed: {', '.join(map(str, self.choices))}")
        if isinstance(value, (float, complex)) and not cmath.isfinite(value):
            raise ValueError(f"{where}={value!r} must be finite")
        if self.check is not None:
            try:
                message = self.check(value)
            except (TypeError, ValueError, ArithmeticError) as exc:
                message = f"is not allowed ({type(exc).__name__}: {exc})"
            if message:
                raise ValueError(f"{where}={value!r} {message}")
        return value


@dataclass(frozen=True)
class ProblemFactory:
    """A family of problems: ``build(**params) -> Problem`` with declared parameters (:class:`Parameter`).

    Calling the factory validates the parameters (an unknown name or a bad value raises ``ValueError``
    naming the allowed ones), fills in defaults, and builds the problem. ``quick_params``: the parameters of
    a small member of the family, for checks that should take seconds (the conformance kit builds it
    instead of the default when the default is costly, as the 8 192-unknown Brusselator is).
    ``check(values)``: a condition on several parameters together (each :class:`Parameter` checks its own
    value first); it returns ``None`` or a message naming the parameters and what is allowed.
    """

    name: str
    build: Callable[..., Problem]
    parameters: tuple[Parameter, ...] = ()
    summary: str = ""
    quick_params: Mapping[str, Any] = field(default_factory=dict)
    check: Callable[[dict[str, Any]], str | None] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "quick_params", MappingProxyType(dict(self.quick_params)))

    def values(self, **params: Any) -> dict[str, Any]:
        """The parameters ``params`` validated and converted, with the defaults filled in, without building
        the problem; ``ValueError`` naming an unknown parameter or a bad value and what is allowed."""
        declared = {p.name: p for p in self.parameters}
        unknown = sorted(set(params) - set(declared))
        if unknown:
            allowed = ", ".join(declared) or "none"
            close = {name: difflib.get_close_matches(name, declared, n=1) for name in unknown}
            guesses = [f"{name} (did you mean {match[0]}?)" if match else name for name, match in close.items()]
            raise ValueError(f"problem {self.name!r} has no parameter {', '.join(guesses)}; allowed: {allowed}")
        values = {p.name: p.coerce(params.get(p.name, p.default), self.name) for p in self.parameters}
        if self.check is not None:
            message = self.check(values)
            if message:
                raise ValueError(f"problem {self.name!r}: {message}")
        return values

    def __call__(self, **params: Any) -> Problem:
        values = self.values(**params)
        problem = self.build(**values)
        if not isinstance(problem, Problem):
            raise TypeError(f"problem factory {self.name!r} returned {type(problem).__name__}, not a Problem")
        if not (math.isfinite(problem.t0) and math.isfinite(problem.t_end) and np.all(np.isfinite(problem.y0))):
            given = ", ".join(f"{k}={v!r}" for k, v in values.items()) or "no parameters"
            raise ValueError(f"problem {self.name!r} with {given} has a span {problem.t_span} or initial values that "
                             "are not finite; a solve cannot start from them")
        return problem

    @classmethod
    def of(cls, problem: Problem) -> ProblemFactory:
        """A factory without parameters that returns ``problem``."""
        return cls(name=problem.name, build=lambda: problem, summary=problem.description)


# ---------------------------------------------------------------------------------------------
# Methods
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Capabilities:
    """The traits by which the runner matches methods to problems (never by class).

    ``adaptive``: takes ``rtol``/``atol``. ``fixed_step``: takes a step ``h``.
    ``order``: the order of a fixed-order method; ``max_order``: the largest order of a variable-order one.
    ``implicit``: solves nonlinear systems. ``uses_jacobian``: passes ``Problem.jac`` on when there is one.
    ``sparse_jacobian``: can work with a ``scipy.sparse`` Jacobian.
    ``needs_second_order``: works only on problems that give a :class:`SecondOrderForm`.
    ``events``: locates the zeros of :class:`Event` functions itself.
    ``compiled_rhs``: evaluates the problem through a form it compiles itself (``Problem.symbolic``), not
    through ``rhs``: the calls of ``rhs`` the harness counts are not its work, so its rows store no nfev.
    (Left out of the repr, and so of every method's fingerprint, so that adding the trait left stored rows
    current; a method that sets it has it in its own source, which its fingerprint hashes.)
    ``terminal_events``: with ``events``, also stops at the first zero of a terminal :class:`Event` (see
    :class:`Method`, item 4), so that :func:`gear_harness.switching.restarted_solve` can restart it at the
    switches of a problem. (Left out of the repr for the same reason as ``compiled_rhs``.)
    """

    adaptive: bool = False
    fixed_step: bool = False
    order: int | None = None
    max_order: int | None = None
    implicit: bool = False
    uses_jacobian: bool = False
    sparse_jacobian: bool = False
    needs_second_order: bool = False
    events: bool = False
    compiled_rhs: bool = field(default=False, repr=False)
    terminal_events: bool = field(default=False, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Setting:
    """One point of the tolerance or step axis of a run: ``rtol`` (and optional ``atol``) for an
    adaptive method, ``h`` for a fixed-step one. ``atol=None`` means "the problem's suggestion"."""

    rtol: float | None = None
    atol: float | None = None
    h: float | None = None

    @property
    def label(self) -> str:
        parts = []
        if self.rtol is not None:
            parts.append(f"rtol={self.rtol:.3g}")
        if self.atol is not None:
            parts.append(f"atol={self.atol:.3g}")
        if self.h is not None:
            parts.append(f"h={self.h:.6g}")
        return ",".join(parts)

    def as_dict(self) -> dict[str, float | None]:
        return {"rtol": self.rtol, "atol": self.atol, "h": self.h}


@dataclass(frozen=True, eq=False)
class Request:
    """What one call of :meth:`Method.solve` is asked to do.

    ``rtol``/``atol`` (atol already resolved, scalar or per component) or ``h``;
    ``t_eval``: report y at these times (``None``: only the final value is needed, as in timing runs);
    ``events``: locate the zeros of these functions (only asked of methods with the ``events`` trait);
    ``max_steps``: give up, with status ``failed``, after this many steps.
    """

    rtol: float | None = None
    atol: float | np.ndarray | None = None
    h: float | None = None
    t_eval: np.ndarray | None = None
    events: tuple[Event, ...] = ()
    max_steps: int = 1_000_000


@dataclass(frozen=True)
class Counters:
    """Work counters with fixed names. A counter a backend cannot give is ``None``, never 0.

    ``nfev``: calls of the right-hand side (and of the second-order ``accel``), counted by the harness,
    which wraps the functions before a method sees them; calls made to form finite-difference
    Jacobians are included, because the harness cannot tell them apart.
    ``nfev_backend``: the backend's own count, with the backend's own rule (most leave finite-difference
    calls out); it is kept beside ``nfev`` to compare the two.
    ``njev``: Jacobian evaluations (analytic calls are counted by the harness; finite-difference ones by
    the backend when it reports them). ``nlu``: LU factorizations. ``nsteps``: accepted steps.
    ``nreject``: rejected step attempts (error-test and convergence failures, where the backend tells).
    """

    nfev: int | None = None
    njev: int | None = None
    nlu: int | None = None
    nsteps: int | None = None
    nreject: int | None = None
    nfev_backend: int | None = None

    def as_dict(self) -> dict[str, int | None]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, eq=False)
class Solution:
    """What :meth:`Method.solve` returns.

    ``t_final``/``y_final``: the last time reached and the state there (t_end when status is ok).
    ``y_eval``: the state at ``Request.t_eval`` (shape ``(len(t_eval), n)``), or ``None`` when no
    grid was asked for; on failure, the rows past ``t_final`` may be NaN.
    ``t_events``/``y_events``: one array per requested event, the zeros found in order.
    ``dense``: optional callable ``dense(t) -> y`` valid on ``[t0, t_final]``.
    ``setup_seconds``: seconds the set-up of the solver used in this solve took (compiling it, for
    instance), which are not integration; ``None`` when the method has no such phase. A method that caches
    its set-up pays it in the solve that builds it and reports the same figure from the solves that reuse
    it, so the value does not depend on what ran before; the runner stores it as ``setup_s``, and its timed
    runs, which come after the accuracy run, reuse the set-up, so their wall times exclude it.
    """

    status: Status
    message: str = ""
    t_final: float = math.nan
    y_final: np.ndarray | None = None
    y_eval: np.ndarray | None = None
    t_events: tuple[np.ndarray, ...] = ()
    y_events: tuple[np.ndarray, ...] = ()
    counters: Counters = Counters()
    dense: Callable[[float], np.ndarray] | None = None
    setup_seconds: float | None = None

    @classmethod
    def failure(cls, status: Status, message: str, counters: Counters = Counters(), **kw: Any) -> Solution:
        return cls(status=status, message=message, counters=counters, **kw)


class Method(abc.ABC):
    """A way of solving a :class:`Problem`. Subclass it and register an instance.

    Contract (checked for every registered method by :func:`gear_harness.testing.check_method`):

    1. ``name`` is unique in the registry; ``capabilities`` states the traits; ``description`` and
       ``citation`` say what it is and where it comes from. ``aliases`` (a tuple, default empty) are other
       names :func:`gear_harness.registry.get_method` answers with this method; listings show it once.
    2. ``solve(problem, request)`` returns a :class:`Solution`. It does not raise for numerical
       trouble: a failure is a Solution with a status and a message saying what went wrong. (The runner
       catches anything that escapes anyway, but a method that reports its own failures gives better
       messages and keeps its counters.)
    3. It calls only ``problem.rhs``/``problem.jac``/``problem.second_order.accel`` to evaluate the
       problem (the harness wraps those to count ``nfev``/``njev``), or, with the ``compiled_rhs`` trait,
       its own compilation of ``problem.symbolic``; it keeps no state between calls that changes a result
       (a cache of what it compiled, reset before each solve, is allowed).
    4. With ``request.t_eval`` it fills ``y_eval``; with ``request.events`` (only sent to methods with
       the ``events`` trait) it fills ``t_events``/``y_events``. With a terminal event among them (only sent
       to methods with the ``terminal_events`` trait) it stops at the first zero of any terminal event
       (one its ``direction`` keeps) with status ``ok``: ``t_final`` is that zero, ``y_final`` the state
       there, the rows of ``y_eval`` past ``t_final`` are NaN, and the zero is the last entry of its event's
       ``t_events``/``y_events`` (the zeros of the other events up to ``t_final`` are there too). Whether a
       g that is exactly 0 at t0 counts is the backend's (SciPy's solve_ivp counts it, CVODE and the
       harness's own step search do not); :mod:`gear_harness.switching` relies on neither. With no terminal
       event a result does not depend on the trait.
    5. It reports the counters its backend knows; those it does not know stay ``None``.
    6. ``availability()`` returns ``None`` when the method can run here, or a message with the install
       hint when it cannot (a missing library). ``unsupported_reason(problem)`` returns ``None`` or why
       the method does not fit the problem; the default checks the traits.
    7. ``version`` (optional) is part of the definition hash that marks stale results.
    """

    name: str = ""
    aliases: tuple[str, ...] = ()
    capabilities: Capabilities = Capabilities()
    description: str = ""
    citation: str = ""
    version: str = "1"

    @abc.abstractmethod
    def solve(self, problem: Problem, request: Request) -> Solution:
        """Solve ``problem`` as ``request`` asks (see the contract above)."""

    def availability(self) -> str | None:
        return None

    def unsupported_reason(self, problem: Problem) -> str | None:
        if self.capabilities.needs_second_order and problem.second_order is None:
            return f"{self.name} needs a second-order form, which problem {problem.name!r} does not give"
        return None

    @property
    def fingerprint(self) -> str:
        return definition_hash(type(self), self.name, self.version, repr(self.capabilities))

    def __repr__(self) -> str:
        return f"<method {self.name}>"

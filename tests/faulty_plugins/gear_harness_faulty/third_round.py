"""Faulty plugins of issue 20 (the third round of reliability work): plugin code that misbehaves in the parent
process, methods that break the contract inside a sweep, problems whose rhs, Jacobian or reference is wrong,
text that must not reach a report as it is.

Unlike the plugins of :mod:`gear_harness_faulty`, these are never installed all together: a problem factory
that sleeps or a module that raises ``SystemExit`` at import stops every command of a harness that does not
isolate it, and would stop every other trial with it. :func:`install` writes a distribution
(``gear_harness_faulty_third-0.1.dist-info``) holding the entry points of the named plugins only, so each
trial of ``benchmarks/fault_campaign.py`` sees exactly the ones it tests.

Environment variables read here (all optional):

``FAULTY_PIDFILE``        ``faulty3-session-fork`` appends the pid of each ``sleep 600`` it starts;
``FAULTY3_LOG``           ``faulty3-slow`` appends ``"<pid> <t_end>"`` when a solve starts;
``FAULTY3_PAUSE``         how long ``faulty3-slow`` pauses before it solves honestly (default 1.0 s).
"""

from __future__ import annotations

import ctypes
import dataclasses
import faulthandler
import math
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from gear_harness.core import Capabilities, Method, Parameter, Problem, ProblemFactory, Request, Solution, Status
from gear_harness.references import ComputedReferenceSpec

from . import honest

DIST_NAME = "gear_harness_faulty_third"
DIST_VERSION = "0.1"
CITATION = "gear-harness test suite, issue 20 (fault injection); not a numerical method"
MODULE = __name__
#: text with a bare URL and a right-to-left override (U+202E), as a plugin may put into a message
HOSTILE_TEXT = "see https://evil.example/payload and \u202eelif.exe"
#: the relative error ``faulty3-huge-error`` makes: finite, but 10**ceil(log10(.)) overflows a float
HUGE_ERROR = 1.19e308


# ---------------------------------------------------------------------------------------------
# Methods
# ---------------------------------------------------------------------------------------------


class Faulty3(Method):
    """An honest solver (SciPy's RK45, :func:`gear_harness_faulty.honest`) with one fault, ``how``."""

    capabilities = Capabilities(adaptive=True)
    citation = CITATION

    def __init__(self, how: str, description: str):
        self.how = how
        self.name = f"faulty3-{how}"
        self.description = description

    def solve(self, problem: Problem, request: Request) -> Solution:
        return getattr(self, "_" + self.how.replace("-", "_"))(problem, request)

    def _session_fork(self, problem, request):
        """A ``sleep 600`` in a session of its own, holding the cell's stdout and stderr."""
        child = subprocess.Popen(["sleep", "600"], stdin=subprocess.DEVNULL, start_new_session=True)
        pidfile = os.environ.get("FAULTY_PIDFILE")
        if pidfile:
            with open(pidfile, "a") as handle:
                handle.write(f"{child.pid}\n")
        return honest(problem, request)

    def _close_fds(self, problem, request):
        """Closes every inherited descriptor above stderr (as a daemon-style helper does), then solves."""
        os.closerange(3, 4096)
        return honest(problem, request)

    def _slow(self, problem, request):
        log = os.environ.get("FAULTY3_LOG")
        if log:
            with open(log, "a") as handle:
                handle.write(f"{os.getpid()} {problem.t_end!r}\n")
        time.sleep(float(os.environ.get("FAULTY3_PAUSE", "1.0")))
        return honest(problem, request)

    def _y_eval(self, problem, request, change):
        solution = honest(problem, request)
        if solution.y_eval is None:
            return solution
        return dataclasses.replace(solution, y_eval=change(solution.y_eval))

    def _yeval_extra_column(self, problem, request):
        return self._y_eval(problem, request, lambda y: np.column_stack((y, np.zeros(len(y)))))

    def _yeval_complex(self, problem, request):
        return self._y_eval(problem, request, lambda y: y + 1e3j)

    def _yeval_list(self, problem, request):
        return self._y_eval(problem, request, lambda y: y.tolist())

    def _yeval_transposed(self, problem, request):
        return self._y_eval(problem, request, lambda y: y.T.copy())

    def _complex_y(self, problem, request):
        solution = honest(problem, request)
        y_eval = None if solution.y_eval is None else solution.y_eval + 1e3j
        return dataclasses.replace(solution, y_final=solution.y_final + 1e3j, y_eval=y_eval)

    def _list_y_final(self, problem, request):
        solution = honest(problem, request)
        return dataclasses.replace(solution, y_final=solution.y_final.tolist())

    def _str_y_final(self, problem, request):
        solution = honest(problem, request)
        return dataclasses.replace(solution, y_final=" ".join(map(repr, solution.y_final.tolist())))

    def _negative_setup(self, problem, request):
        return dataclasses.replace(honest(problem, request), setup_seconds=-5.0)

    def _infinite_setup(self, problem, request):
        return dataclasses.replace(honest(problem, request), setup_seconds=math.inf)

    def _str_setup(self, problem, request):
        return dataclasses.replace(honest(problem, request), setup_seconds="fast")

    def _huge_error(self, problem, request):
        solution = honest(problem, request)
        y_eval = None if solution.y_eval is None else solution.y_eval * HUGE_ERROR
        return dataclasses.replace(solution, y_final=solution.y_final * HUGE_ERROR, y_eval=y_eval)

    def _hostile_text(self, problem, request):
        return Solution.failure(Status.FAILED, HOSTILE_TEXT)


class AvailabilityRaises(Faulty3):
    """``availability()`` raises instead of returning a reason."""

    def availability(self) -> str | None:
        raise RuntimeError("deliberate RuntimeError in availability() of faulty3-availability-raises")


class CapabilitiesRaises(Faulty3):
    """Its ``capabilities`` is a property that raises."""

    @property
    def capabilities(self) -> Capabilities:  # type: ignore[override]
        raise RuntimeError("deliberate RuntimeError in the capabilities of faulty3-capabilities-raises")


#: what each method does wrong (the method is named ``faulty3-<how>``)
METHOD_FAULTS: dict[str, str] = {
    "session-fork": "starts `sleep 600` with start_new_session=True (holding stdout), then solves",
    "close-fds": "closes every inherited descriptor above 2 (os.closerange(3, 4096)), then solves honestly",
    "slow": "solves honestly after a pause of FAULTY3_PAUSE s, its pid in FAULTY3_LOG (not a fault)",
    "yeval-extra-column": "ok, y_eval with an extra column of zeros",
    "yeval-complex": "ok, y_eval complex with imaginary part 1e3",
    "yeval-list": "ok, y_eval a list of lists",
    "yeval-transposed": "ok, y_eval transposed (n x len(t_eval))",
    "complex-y": "ok, y_final and y_eval complex with imaginary part 1e3",
    "list-y-final": "ok, y_final a list",
    "str-y-final": "ok, y_final a str",
    "negative-setup": "ok, setup_seconds = -5",
    "infinite-setup": "ok, setup_seconds = inf",
    "str-setup": "ok, setup_seconds = 'fast'",
    "huge-error": f"ok, y_final times {HUGE_ERROR:g} (a finite err_final near the largest float)",
    "hostile-text": "fails with a message holding a bare URL and U+202E",
}
METHODS: dict[str, Method] = {f"faulty3-{how}": Faulty3(how, f"{text} (fault injection, tests)")
                              for how, text in METHOD_FAULTS.items()}
METHODS["faulty3-hostile-text"].description = f"{HOSTILE_TEXT} (fault injection, tests)"
METHODS["faulty3-availability-raises"] = AvailabilityRaises("availability-raises", "availability() raises (tests)")
METHODS["faulty3-capabilities-raises"] = CapabilitiesRaises("capabilities-raises",
                                                            "a capabilities property that raises (tests)")


# ---------------------------------------------------------------------------------------------
# Problems
# ---------------------------------------------------------------------------------------------


def _oscillator(name: str, description: str, omega: float = 1.0, **fields: Any) -> Problem:
    """y'' = -omega² y as a first-order system, y(0) = (1, 0) on [0, 1]."""
    square = omega * omega

    def rhs(t, y):
        return np.array([y[1], -square * y[0]])

    options: dict[str, Any] = dict(tags=frozenset({"nonstiff", "faulty"}), atol_for=lambda rtol: rtol)
    options.update(fields)
    return Problem(name=name, rhs=rhs, y0=np.array([1.0, 0.0]), t_span=(0.0, 1.0),
                   description=f"oscillator y'' = -{square:g} y on [0, 1]; {description} (fault injection, tests)",
                   citation=CITATION, **options)


def _sleeping_build(**_: Any) -> Problem:
    time.sleep(600)
    return _oscillator("faulty3-factory-sleep", "built after 600 s")


def _segfault_build(**_: Any) -> Problem:
    faulthandler.disable()
    ctypes.string_at(0)
    raise AssertionError("unreachable: reading address 0 did not crash")


def _exit_build(**_: Any) -> Problem:
    raise SystemExit(0)


def _mathtext_build(label: str) -> Problem:
    return _oscillator("faulty3-mathtext", "a string parameter that is broken mathtext", params={"label": label},
                       reference=_exact_reference())


def _mutating_rhs() -> Problem:
    def rhs(t, y):
        out = np.array([y[1], -y[0]])
        y *= 0.999  # the fault: the caller's state changes under it
        return out

    exact = _oscillator("faulty3-mutating-rhs", "")
    return dataclasses.replace(exact, rhs=rhs, reference=_exact_reference(),
                               description="oscillator whose rhs scales its input y by 0.999 in place "
                                           "(fault injection, tests)")


def _exact_reference():
    from gear_harness.core import ExactReference

    return ExactReference(lambda t: np.column_stack((np.cos(np.asarray(t, dtype=float)),
                                                     -np.sin(np.asarray(t, dtype=float)))), 1.0, "cos t, -sin t")


class NanReference:
    """A published reference whose final value is NaN."""

    kind = "published"
    source = "a table whose final values are NaN (fault injection)"
    error = 0.0

    def final(self) -> np.ndarray:
        return np.array([math.nan, math.nan])

    def values(self, t: np.ndarray) -> np.ndarray:
        return np.full((len(np.atleast_1d(t)), 2), math.nan)


def _flat_jacobian(t, y):
    return np.array([0.0, 1.0])  # the fault: shape (2,) where (2, 2) is due


CACHED_SOLVERS = (("scipy-dop853", 1e-12), ("scipy-rk45", 1e-11))

PROBLEMS: dict[str, ProblemFactory] = {
    "faulty3-factory-sleep": ProblemFactory(name="faulty3-factory-sleep", build=_sleeping_build,
                                            summary="a factory whose build sleeps 600 s (tests)"),
    "faulty3-factory-segfault": ProblemFactory(name="faulty3-factory-segfault", build=_segfault_build,
                                               summary="a factory whose build reads address 0 (tests)"),
    "faulty3-factory-exit": ProblemFactory(name="faulty3-factory-exit", build=_exit_build,
                                           summary="a factory whose build raises SystemExit(0) (tests)"),
    "faulty3-mathtext": ProblemFactory(name="faulty3-mathtext", build=_mathtext_build,
                                       parameters=(Parameter("label", "$x^$", str, "broken mathtext"),),
                                       summary="a problem with the string parameter label='$x^$' (tests)"),
    "faulty3-mutating-rhs": ProblemFactory.of(_mutating_rhs()),
    "faulty3-flat-jacobian": ProblemFactory.of(_oscillator(
        "faulty3-flat-jacobian", "its Jacobian has shape (2,)", jac=_flat_jacobian, reference=_exact_reference())),
    "faulty3-nan-reference": ProblemFactory.of(_oscillator(
        "faulty3-nan-reference", "its published final value is NaN", reference=NanReference())),
    "faulty3-cached": ProblemFactory.of(_oscillator(
        "faulty3-cached", "a computed (cached) reference",
        reference=ComputedReferenceSpec(solvers=CACHED_SOLVERS, source="computed (fault injection)"))),
    "faulty3-cached-other": ProblemFactory.of(_oscillator(
        "faulty3-cached-other", "another computed (cached) reference", omega=2.0,
        reference=ComputedReferenceSpec(solvers=CACHED_SOLVERS, source="computed (fault injection)"))),
}

#: plugins in modules of their own, which misbehave when imported: name -> (group, "module:attr")
IMPORT_FAULTS: dict[str, tuple[str, str]] = {
    "faulty3-import-exit": ("gear_harness.methods", f"{__package__}.import_exit:METHOD"),
    "faulty3-import-argparse": ("gear_harness.methods", f"{__package__}.import_argparse:METHOD"),
    "faulty3-import-interrupt": ("gear_harness.methods", f"{__package__}.import_interrupt:METHOD"),
}

_ATTRS: dict[str, str] = {}
for _name, _obj in {**METHODS, **PROBLEMS}.items():
    _attr = _name.replace("-", "_")
    globals()[_attr] = _obj
    _ATTRS[_name] = _attr


def entry_point(name: str) -> tuple[str, str]:
    """``(group, "module:attr")`` of the plugin ``name``; KeyError for a name this module does not have."""
    if name in IMPORT_FAULTS:
        return IMPORT_FAULTS[name]
    group = "gear_harness.methods" if name in METHODS else "gear_harness.problems"
    if name not in METHODS and name not in PROBLEMS:
        raise KeyError(f"no plugin {name!r} in {MODULE}")
    return group, f"{MODULE}:{_ATTRS[name]}"


def names() -> list[str]:
    """Every plugin :func:`install` can install."""
    return [*METHODS, *PROBLEMS, *IMPORT_FAULTS]


def install(target_dir: str | os.PathLike, selected: list[str] | tuple[str, ...]) -> str:
    """Write ``gear_harness_faulty_third-0.1.dist-info`` into ``target_dir`` with the entry points of ``selected``
    only, and return the ``PYTHONPATH`` entry to put first (``target_dir``; the package itself must be importable
    too, which :func:`gear_harness_faulty.install` arranges)."""
    groups: dict[str, list[str]] = {}
    for name in selected:
        group, value = entry_point(name)
        groups.setdefault(group, []).append(f"{name} = {value}")
    target = Path(target_dir)
    info = target / f"{DIST_NAME}-{DIST_VERSION}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {DIST_NAME}\nVersion: {DIST_VERSION}\n"
                                   "Summary: faulty gear-harness plugins of issue 20 (tests)\n")
    text = "".join(f"[{group}]\n" + "\n".join(lines) + "\n\n" for group, lines in groups.items())
    (info / "entry_points.txt").write_text(text)
    return str(target.resolve())


__all__ = ["HOSTILE_TEXT", "HUGE_ERROR", "IMPORT_FAULTS", "METHODS", "PROBLEMS", "entry_point", "install", "names"]

"""Faulty plugins for gear-harness: a method for every way a solver can misbehave, and problems whose
factory or reference breaks (issue 8: "every fault costs at most its own row, every bad input a clear
error, no file damaged").

Importable once ``tests/faulty_plugins`` is on ``sys.path``. Two ways to use it:

* in-process: :func:`register_all` registers every method and problem at run time (and
  :func:`unregister_all` removes them again);
* in a subprocess (the real command line): :func:`install` writes a minimal
  ``gear_harness_faulty-0.1.dist-info`` into a folder and returns the environment (``PYTHONPATH``) under
  which ``gear-harness`` / ``python -m gear_harness`` find every plugin here through its entry points.

:data:`CONTRACT` says, for each fault, what row the fixed runner must store for it (status and the words
its message must hold); the tests and ``benchmarks/fault_campaign.py`` read it from here.

Environment variables read by the methods (all optional):

``FAULTY_PIDFILE``      ``faulty-fork``/``faulty-fork-hang`` append the pid of each ``sleep 600`` they start;
``FAULTY_SLOW_LOG``     ``faulty-slow`` appends ``"<pid> <rtol>"`` when a solve starts;
``FAULTY_SLOW_SECONDS`` how long ``faulty-slow`` pauses before it solves honestly (default 1.5);
``FAULTY_MEMORY_CAP``   bytes after which ``faulty-memory`` stops by itself, so that a runner without a
                        memory limit never takes the machine down (default 4 GiB).
"""

from __future__ import annotations

import ctypes
import dataclasses
import faulthandler
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gear_harness.core import (
    Capabilities,
    Counters,
    ExactReference,
    Method,
    Problem,
    ProblemFactory,
    Request,
    Solution,
    Status,
)
from gear_harness.references import ComputedReferenceSpec

DIST_NAME = "gear_harness_faulty"
DIST_VERSION = "0.1"
#: what a row's ``method_distribution`` says for the methods of this package, loaded by entry point
DISTRIBUTION = f"{DIST_NAME} {DIST_VERSION}"
#: the folder to put on ``sys.path`` (it holds this package)
PLUGIN_ROOT = Path(__file__).resolve().parent.parent

CITATION = "gear-harness test suite, issue 8 (fault injection); not a numerical method"
DEFAULT_MEMORY_CAP = 4 * 2**30
#: floats in one chunk of ``faulty-memory`` (800 MB)
MEMORY_CHUNK = 10**8


def honest(problem: Problem, request: Request, y0: np.ndarray | None = None, **changes: Any) -> Solution:
    """A correct solve with SciPy's RK45 at the request's tolerances (for the faults that need an ok result);
    ``changes`` replace fields of the returned Solution."""
    from scipy.integrate import solve_ivp

    rtol = request.rtol if request.rtol is not None else 1e-6
    atol = request.atol if request.atol is not None else 1e-6 * rtol
    start = np.array(problem.y0 if y0 is None else y0, dtype=float)
    sol = solve_ivp(problem.rhs, problem.t_span, start, method="RK45", rtol=rtol, atol=atol,
                    dense_output=request.t_eval is not None)
    if sol.status != 0:
        return Solution.failure(Status.FAILED, f"RK45: {sol.message}")
    y_eval = None
    if request.t_eval is not None:
        y_eval = np.asarray(sol.sol(np.asarray(request.t_eval, dtype=float))).T.copy()
    fields = dict(
        status=Status.OK,
        t_final=float(sol.t[-1]),
        y_final=sol.y[:, -1].copy(),
        y_eval=y_eval,
        counters=Counters(nfev_backend=int(sol.nfev), njev=int(sol.njev), nlu=int(sol.nlu), nsteps=len(sol.t) - 1),
    )
    fields.update(changes)
    return Solution(**fields)


def _start_grandchild() -> subprocess.Popen:
    """A ``sleep 600`` child of the cell's process, its pid appended to ``$FAULTY_PIDFILE``."""
    child = subprocess.Popen(["sleep", "600"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    pidfile = os.environ.get("FAULTY_PIDFILE")
    if pidfile:
        with open(pidfile, "a") as handle:
            handle.write(f"{child.pid}\n")
    return child


def _memory_cap() -> int:
    try:
        return int(os.environ.get("FAULTY_MEMORY_CAP", DEFAULT_MEMORY_CAP))
    except ValueError:
        return DEFAULT_MEMORY_CAP


class Faulty(Method):
    """A method that misbehaves in one way, ``how`` (see :data:`FAULTS`)."""

    capabilities = Capabilities(adaptive=True)
    citation = CITATION

    def __init__(self, how: str, description: str):
        self.how = how
        self.name = f"faulty-{how}"
        self.description = description

    def solve(self, problem: Problem, request: Request) -> Solution:
        return getattr(self, "_" + self.how.replace("-", "_"))(problem, request)

    # --- exceptions and deaths of the process ---------------------------------------------------

    def _raise(self, problem, request):
        raise ZeroDivisionError("deliberate division by zero")

    def _systemexit(self, problem, request):
        raise SystemExit(3)

    def _keyboardinterrupt(self, problem, request):
        raise KeyboardInterrupt

    def _segfault(self, problem, request):
        faulthandler.disable()  # a crash, not a traceback dump on the test's terminal
        ctypes.string_at(0)  # reads address 0: SIGSEGV
        raise AssertionError("unreachable: reading address 0 did not crash")

    def _exit(self, problem, request):
        os._exit(3)

    def _abort(self, problem, request):
        faulthandler.disable()
        os.abort()

    def _selfkill9(self, problem, request):
        os.kill(os.getpid(), signal.SIGKILL)  # what the OOM killer does
        time.sleep(600)
        raise AssertionError("unreachable")

    def _selfint(self, problem, request):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)  # the signal is delivered here (or ignored: then the method goes on)
        return honest(problem, request)

    # --- hangs and hunger -----------------------------------------------------------------------

    def _sleep(self, problem, request):
        time.sleep(600)
        return honest(problem, request)

    def _spin(self, problem, request):
        while True:
            problem.rhs(problem.t0, problem.y0)

    def _memory(self, problem, request):
        cap = _memory_cap()
        hoard = []
        while len(hoard) * MEMORY_CHUNK * 8 < cap:
            hoard.append(np.ones(MEMORY_CHUNK))  # np.ones writes every page: the memory is really taken
        return Solution.failure(
            Status.FAILED,
            f"faulty-memory took {len(hoard) * MEMORY_CHUNK * 8 / 2**30:.1f} GiB without being stopped "
            f"(no memory limit below FAULTY_MEMORY_CAP={cap})",
        )

    def _fork(self, problem, request):
        _start_grandchild()
        return honest(problem, request)

    def _fork_hang(self, problem, request):
        _start_grandchild()
        time.sleep(600)
        return honest(problem, request)

    def _slow(self, problem, request):
        """Not a fault: an honest solve after a pause, for tests that interrupt cells in flight."""
        log = os.environ.get("FAULTY_SLOW_LOG")
        if log:
            with open(log, "a") as handle:
                handle.write(f"{os.getpid()} {request.rtol!r}\n")
        time.sleep(float(os.environ.get("FAULTY_SLOW_SECONDS", "1.5")))
        return honest(problem, request)

    # --- contract breaches ------------------------------------------------------------------------

    def _negative_counters(self, problem, request):
        return honest(problem, request, counters=Counters(nfev_backend=10, njev=-1, nlu=-2, nsteps=5))

    def _float_counters(self, problem, request):
        return honest(problem, request, counters=Counters(nsteps=1.5))

    def _bool_counter(self, problem, request):
        return honest(problem, request, counters=Counters(nlu=True))

    def _str_counter(self, problem, request):
        return honest(problem, request, counters=Counters(nlu="many"))

    def _nan_trajectory(self, problem, request):
        solution = honest(problem, request)
        if request.t_eval is None:
            return solution
        return dataclasses.replace(solution, y_eval=np.full((len(request.t_eval), problem.n), np.nan))

    def _empty_message(self, problem, request):
        return Solution.failure(Status.FAILED, "")

    def _writes_y0(self, problem, request):
        """Adds 1 to problem.y0[0] as a C extension would, through the buffer, whatever the array's
        writeable flag says; then solves from the values it was given (the result is right, only the side
        effect is wrong)."""
        y0 = np.asarray(problem.y0)
        start = np.array(y0, dtype=float)
        if y0.dtype == np.float64 and y0.size:
            cell = ctypes.c_double.from_address(y0.ctypes.data)
            cell.value = cell.value + 1.0
        return honest(problem, request, y0=start)

    def _wrong_type(self, problem, request):
        return {"status": "ok", "y_final": list(problem.y0)}

    def _wrong_shape(self, problem, request):
        solution = honest(problem, request)
        return dataclasses.replace(solution, y_final=np.append(solution.y_final, 0.0))

    # --- foreign text -----------------------------------------------------------------------------

    def _surrogate_message(self, problem, request):
        return Solution.failure(Status.FAILED, "bad \udcff byte")

    def _nul_message(self, problem, request):
        return Solution.failure(Status.FAILED, "nul \x00 here")

    def _javascript_message(self, problem, request):
        return Solution.failure(Status.FAILED, "[click](javascript:alert(1))")

    def _long_message(self, problem, request):
        return Solution.failure(Status.FAILED, "long message: " + "0123456789abcdef" * (2**20 // 16))


#: every fault: ``how`` -> what it does (the method is named ``faulty-<how>``)
FAULTS: dict[str, str] = {
    "raise": "raises ZeroDivisionError",
    "systemexit": "raises SystemExit(3)",
    "keyboardinterrupt": "raises KeyboardInterrupt",
    "segfault": "reads address 0 (SIGSEGV)",
    "exit": "calls os._exit(3)",
    "abort": "calls os.abort() (SIGABRT)",
    "selfkill9": "sends itself SIGKILL, as the OOM killer would",
    "selfint": "sends itself SIGINT",
    "sleep": "sleeps 600 s without calling the rhs",
    "spin": "calls the rhs forever",
    "memory": "allocates 800 MB chunks, touched, without bound (up to FAULTY_MEMORY_CAP)",
    "fork": "starts a `sleep 600` grandchild and returns an ok solution",
    "fork-hang": "starts a `sleep 600` grandchild and hangs",
    "negative-counters": "ok, with njev=-1 and nlu=-2",
    "float-counters": "ok, with nsteps=1.5",
    "bool-counter": "ok, with nlu=True",
    "str-counter": "ok, with nlu='many'",
    "nan-trajectory": "ok with a finite y_final but y_eval all NaN",
    "empty-message": "status failed with an empty message",
    "writes-y0": "adds 1 to problem.y0[0] (through its buffer), then solves",
    "wrong-type": "returns a dict",
    "wrong-shape": "ok with y_final one component too long",
    "surrogate-message": "fails with the message 'bad \\udcff byte'",
    "nul-message": "fails with the message 'nul \\x00 here'",
    "javascript-message": "fails with the message '[click](javascript:alert(1))'",
    "long-message": "fails with a 1 MB message",
}
#: honest helpers, not faults (registered too)
HELPERS: dict[str, str] = {"slow": "solves honestly (RK45) after a pause of FAULTY_SLOW_SECONDS"}

METHODS: dict[str, Faulty] = {
    f"faulty-{how}": Faulty(how, f"{text} (fault injection, tests)") for how, text in {**FAULTS, **HELPERS}.items()
}

#: the row the fixed runner must store for each faulty method: (status, words its message must hold; for a
#: contract breach, words the part after "broke its contract" must hold)
CONTRACT: dict[str, tuple[str, tuple[str, ...]]] = {
    "faulty-raise": ("failed", ("ZeroDivisionError",)),
    "faulty-systemexit": ("failed", ("SystemExit",)),
    "faulty-keyboardinterrupt": ("failed", ("KeyboardInterrupt",)),
    "faulty-segfault": ("failed", ("SIGSEGV",)),
    "faulty-exit": ("failed", ("exit code 3",)),
    "faulty-abort": ("failed", ("SIGABRT",)),
    "faulty-selfkill9": ("interrupted", ("SIGKILL",)),
    "faulty-selfint": ("interrupted", ("SIGINT",)),
    "faulty-sleep": ("timeout", ()),
    "faulty-spin": ("timeout", ()),
    "faulty-memory": ("failed", ("memory limit",)),
    "faulty-fork": ("ok", ()),
    "faulty-fork-hang": ("timeout", ()),
    "faulty-negative-counters": ("failed", ("broke its contract", "njev")),
    "faulty-float-counters": ("failed", ("broke its contract", "nsteps")),
    "faulty-bool-counter": ("failed", ("broke its contract", "nlu")),
    "faulty-str-counter": ("failed", ("broke its contract", "nlu")),
    "faulty-nan-trajectory": ("failed", ("broke its contract", "NaN")),
    "faulty-empty-message": ("failed", ("broke its contract", "empty message")),
    "faulty-writes-y0": ("failed", ("broke its contract", "y0")),
    "faulty-wrong-type": ("failed", ("broke its contract", "dict")),
    "faulty-wrong-shape": ("failed", ("broke its contract", "y_final")),
    "faulty-surrogate-message": ("failed", ("bad ", " byte")),
    "faulty-nul-message": ("failed", ("nul ", " here")),
    "faulty-javascript-message": ("failed", ("click",)),
    "faulty-long-message": ("failed", ("long message",)),
}
#: the faults that must cost the cell nothing more than its row: resumed runs do not run them again
FINAL = tuple(name for name, (status, _) in CONTRACT.items() if status != "interrupted")
#: the faults whose rows a resumed run must run again
RETRIED = tuple(name for name, (status, _) in CONTRACT.items() if status == "interrupted")


def message_ok(method: str, message: str | None) -> bool:
    """Whether ``message`` is clean text (no NUL, no lone surrogate) holding the words :data:`CONTRACT` asks
    of ``method``'s row (after "broke its contract" for a contract breach, so that the method's own name does
    not count)."""
    _, words = CONTRACT[method]
    text = message if isinstance(message, str) else ""
    if any(ch == "\x00" or "\ud800" <= ch <= "\udfff" for ch in text):
        return False  # a stored message is clean text: no NUL, no lone surrogate
    if words and words[0] == "broke its contract":
        if "broke its contract" not in text:
            return False
        text, words = text.split("broke its contract", 1)[1], words[1:]
    return all(word in text for word in words)


# ---------------------------------------------------------------------------------------------
# Problems
# ---------------------------------------------------------------------------------------------


def _oscillator(name: str, reference: Any, description: str) -> Problem:
    """y'' = -y as a first-order system, y(0) = (1, 0) on [0, 1]: exact (cos t, -sin t)."""

    def rhs(t, y):
        return np.array([y[1], -y[0]])

    return Problem(
        name=name,
        rhs=rhs,
        y0=np.array([1.0, 0.0]),
        t_span=(0.0, 1.0),
        tags=frozenset({"nonstiff", "faulty"}),
        reference=reference,
        description=f"harmonic oscillator y'' = -y on [0, 1]; {description} (fault injection, tests)",
        citation=CITATION,
        atol_for=lambda rtol: rtol,
    )


def _exact(t):
    t = np.asarray(t, dtype=float)
    return np.column_stack((np.cos(t), -np.sin(t)))


def _exact_raises(t):
    raise ArithmeticError("the exact solution of faulty-ref-exact-raise refuses to be evaluated")


class WrongShapeReference:
    """An exact reference whose ``final()`` has one component where the problem has two; with NumPy's
    broadcasting an unchecked error computation would not even raise."""

    kind = "exact"
    source = "cos t, -sin t, but final() gives only the first component (fault injection)"

    def final(self) -> np.ndarray:
        return np.array([math.cos(1.0)])

    def values(self, t: np.ndarray) -> np.ndarray:
        return _exact(t)

    @property
    def error(self) -> float:
        return 0.0


def _failing_factory(exc_type: type[BaseException], name: str) -> ProblemFactory:
    def build(**_: Any) -> Problem:
        raise exc_type(f"deliberate {exc_type.__name__} in the factory of {name}")

    return ProblemFactory(name=name, build=build, summary=f"a factory that raises {exc_type.__name__} (tests)")


def _computed(name: str, solver: str, what: str) -> ProblemFactory:
    spec = ComputedReferenceSpec(solvers=((solver, 1e-10),), source=f"computed by {solver} (fault injection)")
    problem = _oscillator(name, spec, what)
    return ProblemFactory.of(problem)


PROBLEMS: dict[str, ProblemFactory] = {
    "faulty-factory-zerodiv": _failing_factory(ZeroDivisionError, "faulty-factory-zerodiv"),
    "faulty-factory-runtime": _failing_factory(RuntimeError, "faulty-factory-runtime"),
    "faulty-ref-segfault": _computed("faulty-ref-segfault", "faulty-segfault", "reference computed by faulty-segfault"),
    "faulty-ref-slow": _computed("faulty-ref-slow", "faulty-sleep", "reference computed by faulty-sleep"),
    "faulty-ref-raise": _computed("faulty-ref-raise", "faulty-raise", "reference computed by faulty-raise"),
    "faulty-ref-shape": ProblemFactory.of(_oscillator("faulty-ref-shape", WrongShapeReference(),
                                                      "exact reference whose final() has the wrong shape")),
    "faulty-ref-exact-raise": ProblemFactory.of(_oscillator(
        "faulty-ref-exact-raise", ExactReference(_exact_raises, 1.0, "raises (fault injection)"),
        "exact reference whose solution raises")),
}
#: the problems whose reference breaks, with what the rows must say about it
REFERENCE_FAULTS = ("faulty-ref-segfault", "faulty-ref-slow", "faulty-ref-raise", "faulty-ref-shape",
                    "faulty-ref-exact-raise")
COMPUTED_REFERENCE_FAULTS = ("faulty-ref-segfault", "faulty-ref-slow", "faulty-ref-raise")
FACTORY_FAULTS = ("faulty-factory-zerodiv", "faulty-factory-runtime")

# module attributes for the entry points: faulty-raise -> gear_harness_faulty:faulty_raise
_ATTRS: dict[str, str] = {}
for _name, _obj in {**METHODS, **PROBLEMS}.items():
    _attr = _name.replace("-", "_")
    globals()[_attr] = _obj
    _ATTRS[_name] = _attr


# ---------------------------------------------------------------------------------------------
# Registration
# ---------------------------------------------------------------------------------------------

_SAVED: dict[tuple[str, str], Any] = {}


def register_all() -> None:
    """Register every faulty method and problem in this process (replacing any of the same name)."""
    from gear_harness import registry

    for kind, table, register in (("method", METHODS, registry.register_method),
                                  ("problem", PROBLEMS, registry.register_problem)):
        current = registry.methods() if kind == "method" else registry.problems()
        for name, obj in table.items():
            if (kind, name) not in _SAVED and name in current and current[name] is not obj:
                _SAVED[(kind, name)] = current[name]
            register(obj, replace=True)


def unregister_all() -> None:
    """Undo :func:`register_all` (an entry registered before it, by entry point say, is put back)."""
    from gear_harness import registry

    for kind, table in (("method", METHODS), ("problem", PROBLEMS)):
        for name in table:
            registry.unregister(kind, name)
            if (kind, name) in _SAVED:
                registry.restore(kind, name, _SAVED.pop((kind, name)))


def entry_points_text() -> str:
    lines = ["[gear_harness.methods]"]
    lines += [f"{name} = {__name__}:{_ATTRS[name]}" for name in METHODS]
    lines += ["", "[gear_harness.problems]"]
    lines += [f"{name} = {__name__}:{_ATTRS[name]}" for name in PROBLEMS]
    return "\n".join(lines) + "\n"


def install(target_dir: str | os.PathLike, env: dict[str, str] | None = None) -> dict[str, str]:
    """Write ``gear_harness_faulty-0.1.dist-info`` (METADATA and entry_points.txt) into ``target_dir`` and
    return a copy of ``env`` (default ``os.environ``) whose ``PYTHONPATH`` starts with ``target_dir`` and
    the folder of this package: a ``gear-harness`` started with it sees every plugin here by entry point."""
    target = Path(target_dir)
    info = target / f"{DIST_NAME}-{DIST_VERSION}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {DIST_NAME}\nVersion: {DIST_VERSION}\n"
        "Summary: faulty gear-harness plugins for the fault-injection tests\n"
    )
    (info / "entry_points.txt").write_text(entry_points_text())
    (info / "top_level.txt").write_text(f"{__name__}\n")
    out = dict(os.environ if env is None else env)
    parts = [str(target.resolve()), str(PLUGIN_ROOT)]
    if out.get("PYTHONPATH"):
        parts.append(out["PYTHONPATH"])
    out["PYTHONPATH"] = os.pathsep.join(parts)
    return out


__all__ = [
    "CONTRACT", "DISTRIBUTION", "FAULTS", "FINAL", "METHODS", "PROBLEMS", "REFERENCE_FAULTS", "RETRIED",
    "Faulty", "honest", "install", "message_ok", "register_all", "unregister_all",
]

if __name__ == "__main__":  # pragma: no cover
    print(entry_points_text(), file=sys.stdout)

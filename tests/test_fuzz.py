"""Fuzzing with hypothesis (issue 8, items 7 and 10): hostile command lines and problem parameters.

(a) The command line, called in-process with the runner and the report replaced by recorders, on argument lists
drawn from a grammar of the real options mixed with hostile values: no exception escapes; the exit code is 0 or 2;
a 2 comes with one stderr line ``gear-harness: error: …``; a 0 hands on a matrix whose every cell can be built and
run options the runner takes.

(b) Every registered problem factory, each parameter drawn as command-line text or as a Python value (extremes
included), the others at the factory's quick parameters: either a ``ValueError`` naming the parameter, or a
problem that can start (finite span, initial value, right-hand side and trajectory grid).

Both are derandomized (the same examples on every run) and take some seconds each.
"""

import contextlib
import io
import math
import os
import re
import unittest.mock

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from gear_harness import cli, metrics, registry, report, runner
from gear_harness.report import check_name
from gear_harness.studies import reproduce
from gear_harness.validate import MIN_RTOL

#: derandomized: the same examples on every run (until hypothesis, Python or the test changes); no example database
FUZZ = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])

# ---------------------------------------------------------------------------------------------
# Values: real ones and hostile ones
# ---------------------------------------------------------------------------------------------

#: texts float() or int() would take but the command line must not, and other hostile texts
HOSTILE_TEXTS = [
    "", " ", "1_0e-5", "١e-4", "１", "٣", "\u20031e-4", "1e-4\u00a0", "1e-4\n", "\n", "1\u2028", "nan", "NaN", "-nan",
    "inf", "-inf", "Infinity", "1e309", "-1e309", "1e-400", "5e-324", "1e308", "-1e308", "1e-300", "0", "-0", "-1",
    "0x10", "1e", "e5", ".", "+", "--", "1,2", "1;2", "1=2", "a:b", "ab\ncd", "\udc80", "x\udcff", "\t", "True",
    "10" * 30, "9" * 5000, "١٢٣", "𝟏", "½", "1j", "-1+2j", "(1+2j)", "rk4", "pendulum",
]
NUMBER_TEXTS = ["1e-6", "1e-4", "0.5", "2", "10", "120", "0.01", "1e-3", "1", "3", "+1e-8", "1E-10", ".5", "5."]


def _float_text(value: float) -> str:
    return repr(value)


hostile = st.sampled_from(HOSTILE_TEXTS)
number_text = st.one_of(
    st.sampled_from(NUMBER_TEXTS),
    st.floats(allow_nan=True, allow_infinity=True).map(_float_text),
    st.integers(min_value=-(10**20), max_value=10**20).map(str),
)
#: anything: hostile texts, numbers of every size, any text
bad_text = st.one_of(hostile, number_text, st.text(max_size=12))

OPTION_VALUES = {
    "--atol": st.floats(0.0, 1.0).map(_float_text),
    "--repeats": st.integers(1, 10).map(str),
    "--jobs": st.one_of(st.integers(1, 8).map(str), st.sampled_from(["0", "1000"])),
    "--time-budget": st.floats(0.01, 100.0).map(_float_text),
    "--time-limit": st.one_of(st.floats(0.5, 1e5).map(_float_text), st.sampled_from(["1.1e6", "1e300"])),
    "--memory-limit": st.sampled_from(["0", "1", "1.5", "2", "64", "0.5", "1048576", "1048577"]),
}
METHODS = ["rk4", "euler", "scipy-rk45", "scipy-bdf", "gear", "adams"]
PROBLEMS = sorted(registry.problems())


class Grammar:
    """Draws the parts of a command line: each part plausible, or (with probability ``hostility``) hostile."""

    def __init__(self, draw):
        self.draw = draw
        #: a third of the command lines are all plausible, the others have some or many hostile parts
        self.hostility = draw(st.sampled_from([0, 0, 10, 30, 100]))

    def pick(self, plausible: st.SearchStrategy, bad: st.SearchStrategy = bad_text):
        return self.draw(bad if self.draw(st.integers(0, 99)) < self.hostility else plausible)

    def parameter_text(self, problem: str, parameter) -> str:
        if parameter is None:
            return self.pick(st.just("1"))
        default = parameter.default
        if parameter.choices:
            plausible = st.sampled_from([str(c) for c in parameter.choices])
        elif isinstance(default, bool):
            plausible = st.sampled_from(["true", "false", "yes", "no", "1", "0"])
        elif isinstance(default, int):  # brusselator N is costly: small grids only
            top = 24 if (problem, parameter.name) == ("brusselator-2d", "N") else default + 5
            plausible = st.integers(max(0, min(default - 5, top - 10)), top).map(str)
        elif isinstance(default, float):
            plausible = st.floats(0.5, 1.5).map(lambda f: _float_text(default * f if default else f - 0.5))
        else:
            plausible = st.sampled_from(["-1", "-1;-1e4", "-1 -100", "7j", "(-1+2j)", "-2;-3+4j"])
        bad = bad_text
        if (problem, parameter.name) == ("brusselator-2d", "N"):
            bad = st.one_of(hostile, st.integers(-3, 4).map(str), st.sampled_from(["1e3", "10" * 20, "100000"]))
        return self.pick(plausible, bad)

    def problem_spec(self) -> str:
        name = self.pick(st.sampled_from(PROBLEMS), st.one_of(
            st.sampled_from(["pendulm", "", " ", "gear-pair ", "x\ny", "\udc80", "brusselator"]), st.text(max_size=6)))
        factory = registry.problems().get(name)
        declared = {p.name: p for p in getattr(factory, "parameters", ())}
        items = []
        for _ in range(self.draw(st.integers(0, 3))):
            key = self.pick(st.sampled_from(sorted(declared)) if declared else st.just("colour"),
                            st.sampled_from(["colour", "", "N ", "omega", "=", ":"]))
            items.append((key, self.parameter_text(name, declared.get(key))))
        if items and self.pick(st.just(False), st.booleans()):  # a parameter given twice
            items.append(items[0])
        if not items:
            return name
        return f"{name}:" + ",".join(f"{k}={v}" for k, v in items)

    def numbers(self, plausible: list[str]) -> str:
        return ",".join(self.pick(st.sampled_from(plausible)) for _ in range(self.draw(st.integers(1, 4))))

    def run_options(self) -> list[str]:
        """Options of ``run``."""
        return self.options(4, [*OPTION_VALUES, "--force", "--db"], ["--bogus", "--time", "-x", "--db"])

    def reproduce_options(self) -> list[str]:
        """Options of ``reproduce``: the run options a study does not fix."""
        return self.options(3, ["--jobs", "--memory-limit", "--force", "--db"],
                            ["--time-limit", "--rtol", "--bogus", "-x"])

    def options(self, most: int, names: list[str], wrong: list[str]) -> list[str]:
        """Up to ``most`` options drawn from ``names`` (values from :data:`OPTION_VALUES`), or from ``wrong``."""
        argv: list[str] = []
        for _ in range(self.draw(st.integers(0, most))):
            option = self.pick(st.sampled_from(names), st.sampled_from(wrong))
            if option == "--force":
                argv.append(option)
            elif option == "--db":
                argv += ["--db", self.pick(st.just("{tmp}/fuzz.sqlite"), st.sampled_from(["", "{tmp}", " "]))]
            elif option in OPTION_VALUES:
                argv.append(f"{option}={self.pick(OPTION_VALUES[option])}")
            else:
                argv.append(option)
        return argv

    def command_line(self) -> list[str]:
        command = self.pick(st.sampled_from(["run"] * 6 + ["reproduce", "report", "report", "list"]),
                            st.one_of(st.sampled_from(["run", "report"]), bad_text))
        argv = [command]
        if command == "run":
            for _ in range(self.draw(st.integers(0, 3))):
                argv += [self.draw(st.sampled_from(["-p", "--problem"])), self.problem_spec()]
            for _ in range(self.draw(st.integers(0, 2))):
                argv += ["-m", self.pick(st.sampled_from(METHODS), st.sampled_from(["rk5", "", "scipy-rk45\n"]))]
            if "-m" not in argv:
                argv += ["-m", "rk4", "-m", "scipy-rk45"]  # not every method: keep the examples quick
            if self.draw(st.booleans()):
                argv.append("--rtol=" + self.numbers(["1e-4", "1e-6", "1e-14", "0.5"]))
            if self.draw(st.booleans()):
                argv.append("--h=" + self.numbers(["1e-2", "1e-3", "0.1", "1e-5", "2"]))
            argv += self.run_options()
        elif command == "reproduce":
            if self.draw(st.booleans()):
                argv.append(self.pick(st.just("wang-wen-2006"), st.one_of(st.sampled_from(["wang-wen", "-"]),
                                                                          bad_text)))
            argv += self.reproduce_options()
        elif command == "report":
            if self.draw(st.booleans()):
                argv.append("--name=" + self.pick(st.sampled_from(["latest", "fuzz-1", "a.b_c"]),
                                                  st.one_of(st.sampled_from(["abc\n", "../x", "a b", ".."]), bad_text)))
            for _ in range(self.draw(st.integers(0, 2))):
                argv += ["-p", self.problem_spec()]
            if self.draw(st.booleans()):
                argv += ["-m", self.pick(st.sampled_from(METHODS))]
        elif command == "list":
            argv.append(self.pick(st.sampled_from(["methods", "problems"]), st.sampled_from(["things", ""])))
        return argv


@st.composite
def command_line(draw) -> list[str]:
    return Grammar(draw).command_line()


# ---------------------------------------------------------------------------------------------
# (a) the command line
# ---------------------------------------------------------------------------------------------


class Recorder:
    def __init__(self):
        self.runs, self.reports = [], []

    def run_matrix(self, matrix, db=None, options=None, jobs=1, force=False, progress=False, **kw):
        self.runs.append((matrix, options, jobs))
        return pd.DataFrame({"status": pd.Series([], dtype=str)})

    def write_report(self, name, db=None, problems=None, methods=None, title=None, **kw):
        self.reports.append(name)
        return f"results/{name}/report.md"

    def write_study_report(self, study, db=None, **kw):
        self.reports.append(study.name)
        return f"results/{study.name}/report.md"


def _check_accepted_run(matrix, options, jobs, steps_given):
    assert isinstance(options, runner.RunOptions)  # built (and so validated) by the command line
    assert options.hard_limit <= runner.MAX_WAIT and options.time_limit >= cli.MIN_TIME_LIMIT
    assert 1 <= jobs <= 4 * (os.cpu_count() or 1)
    assert all(MIN_RTOL <= r < 1 for r in matrix.rtols)
    assert matrix.atol is None or (math.isfinite(matrix.atol) and matrix.atol >= 0)
    cells = matrix.cells()  # every cell buildable
    assert cells
    for spec in matrix.problems:
        problem = registry.get_problem(spec)
        span = problem.t_end - problem.t0
        assert math.isfinite(span) and span > 0
        assert all(0 < h for h in matrix.steps)
        if steps_given and any(registry.get_method(c.method).capabilities.fixed_step for c in cells):
            # given steps must suit every problem; the default ones may not (their rows say so)
            assert all(h <= span and span / h <= options.max_steps for h in matrix.steps)


@settings(max_examples=600, **FUZZ)
@given(argv=command_line())
def test_fuzzed_command_lines_exit_0_or_2_with_one_line(tmp_path_factory, argv):
    tmp = str(tmp_path_factory.getbasetemp())
    argv = [a.replace("{tmp}", tmp) for a in argv]
    recorder = Recorder()
    out, err = io.StringIO(), io.StringIO()
    with unittest.mock.patch.object(runner, "run_matrix", recorder.run_matrix), \
            unittest.mock.patch.object(report, "write_report", recorder.write_report), \
            unittest.mock.patch.object(reproduce, "write_study_report", recorder.write_study_report), \
            contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)  # no exception escapes
    err = err.getvalue()
    event(f"{argv[0] if argv[0] in ('run', 'reproduce', 'report', 'list') else 'other'} exit {code}")
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err and "internal error" not in err
    if code == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("gear-harness: error: "), (argv, err)
        assert not recorder.runs and not recorder.reports
        return
    for matrix, options, jobs in recorder.runs:
        _check_accepted_run(matrix, options, jobs, steps_given=any(a.split("=")[0] in ("--h", "--step") for a in argv))
    for name in recorder.reports:
        check_name(name)
    if argv[0] in ("run", "reproduce"):
        assert recorder.runs


# ---------------------------------------------------------------------------------------------
# (b) problem parameters
# ---------------------------------------------------------------------------------------------


def _project_factories() -> dict:
    """The project's own factories (an entry point of gear-harness), not ones other tests register at run time."""
    found = {}
    for name, factory in registry.problems().items():
        source = registry.distribution("problem", name) or ""
        if source.startswith("gear-harness") and getattr(factory, "parameters", ()):
            found[name] = factory
    return found


FACTORIES = _project_factories()
PARAMETERS = [(name, p.name) for name, factory in sorted(FACTORIES.items()) for p in factory.parameters]

python_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([0, 1, -1, 1e308, -1e308, 5e-324, 1e-300, 2**63, True, False, 1j, -1 + 2j, None]),
)


def _value(problem: str, parameter: str) -> st.SearchStrategy:
    if problem == "brusselator-2d" and parameter == "N":  # costly: small grids, or ones beyond any machine
        return st.one_of(st.integers(-3, 48), st.integers(10**5, 10**40), st.sampled_from([8.0, "16", "١٦", "1e3"]))
    declared = next(p for p in FACTORIES[problem].parameters if p.name == parameter)
    default = declared.default
    if declared.choices:
        near = st.sampled_from(declared.choices)
    elif isinstance(default, bool):
        near = st.booleans()
    elif isinstance(default, int):
        near = st.integers(-5, 2 * default + 5)
    elif isinstance(default, float):
        near = st.floats(-2.0, 2.0).map(lambda f: default * f if default else f)
    else:  # dahlquist's eigenvalues
        near = st.sampled_from(["-1", "-1;-1e4", "-1 -100", "7j", "(-1+2j)", "-2;-3+4j", "1e13j", "-1e300"])
    as_text = near.map(lambda v: str(v).lower() if isinstance(v, bool) else v if isinstance(v, str) else repr(v))
    return st.one_of(near, near, as_text, as_text, bad_text, python_numbers, st.text(max_size=8))


def _finite(values) -> bool:
    return bool(np.all(np.isfinite(np.asarray(values, dtype=float))))


@settings(max_examples=1000, **FUZZ)
@given(data=st.data(), which=st.sampled_from(PARAMETERS))
def test_fuzzed_parameters_are_refused_by_name_or_build_a_problem_that_can_start(data, which):
    problem_name, parameter = which
    factory = FACTORIES[problem_name]
    value = data.draw(_value(problem_name, parameter), label=f"{problem_name}:{parameter}")
    params = {**factory.quick_params, parameter: value}
    try:
        problem = factory(**params)
    except ValueError as exc:
        event("refused")
        # named as a word: "parameter g=…", or a joint check that names it ("rate/(2 sqrt(g/l))")
        assert re.search(rf"(?<![\w.]){re.escape(parameter)}(?![\w])", str(exc)), (params, str(exc))
        return
    event("built")
    assert math.isfinite(problem.t0) and math.isfinite(problem.t_end) and problem.t0 < problem.t_end
    assert problem.y0.ndim == 1 and _finite(problem.y0)
    slope = np.asarray(problem.rhs(problem.t0, problem.y0), dtype=float)
    assert slope.shape == problem.y0.shape and _finite(slope), (params, slope)
    assert _finite(metrics.trajectory_grid(problem))

"""Fingerprints: the same in every process whatever was imported before, read from the source files; a
stale row is one the rerun named by the report computes again; the reference is part of a row's identity."""

import dataclasses
import json
import os
import re
import shlex
import sqlite3
import subprocess
import sys
import textwrap

import pytest
from scipy.integrate import solve_ivp

import gear_harness
from gear_harness import references
from gear_harness.cli import main as cli
from gear_harness.core import Capabilities, Method, Solution, Status
from gear_harness.fingerprint import (
    NO_REFERENCE,
    UNRECORDED_REFERENCE,
    Fingerprints,
    changed,
    computed_reference_identity,
)
from gear_harness.hashing import module_closure
from gear_harness.methods.fixed_step import RK4
from gear_harness.problems.linear import dahlquist
from gear_harness.references import ComputedReferenceSpec
from gear_harness.report import stale_reasons
from gear_harness.store import SCHEMA_VERSION, Store
from gear_harness.testing import registered

EXAMPLE = os.path.join(os.path.dirname(__file__), "example_plugin")

#: a plugin laid out as the new user of the issue did: its problem in __init__.py, its method in a submodule
SPLIT_PLUGIN = {
    "pyproject.toml": """
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"

        [project]
        name = "fp-split-plugin"
        version = "0.1.0"

        [project.entry-points."gear_harness.methods"]
        fp-midpoint = "fp_split.adaptive:midpoint"

        [project.entry-points."gear_harness.problems"]
        fp-decay = "fp_split:decay"
        """,
    "fp_split/__init__.py": """
        import numpy as np

        from gear_harness import ExactReference, Problem

        decay = Problem(name="fp-decay", rhs=lambda t, y: -y, y0=[1.0], t_span=(0.0, 1.0),
                        reference=ExactReference(lambda t: np.exp(-np.asarray(t))[:, None], 1.0, "y = exp(-t)"),
                        description="exponential decay", citation="Dahlquist (1963)")
        """,
    "fp_split/adaptive.py": """
        from gear_harness import Capabilities
        from gear_harness.methods.fixed_step import FixedStepMethod


        class Midpoint(FixedStepMethod):
            name = "fp-midpoint"
            capabilities = Capabilities(fixed_step=True, order=2)
            description = "explicit midpoint rule"

            def advance(self, problem, t, y, fy, h):
                return y + h * problem.rhs(t + 0.5 * h, y + 0.5 * h * fy)


        midpoint = Midpoint()
        """,
}

#: prints every registered fingerprint; argv[1] says what is imported first
PROBE = """
import json, sys

first = sys.argv[1]
if first == "every-plugin":
    import gear_harness
    gear_harness.list_methods(), gear_harness.list_problems()
elif first == "submodule":
    import fp_split.adaptive
from gear_harness.fingerprint import definition_hashes
from gear_harness.registry import Unavailable, get_problem, methods, problems

out = {"cell": definition_hashes("fp-decay", {}, "fp-midpoint"),  # first: before the other plugins load
       "example cell": definition_hashes("example-decay", {"rate": 3.0}, "example-midpoint")}
out.update({"problem " + name: get_problem(name).fingerprint for name in sorted(problems())})
out.update({"method " + name: None if isinstance(m, Unavailable) else m.fingerprint for name, m in methods().items()})
print(json.dumps(out, sort_keys=True))
"""


def _write_tree(root, files):
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())


@pytest.fixture(scope="module")
def plugins(tmp_path_factory):
    """The example plugin and the split one installed (with pip, as a user would) into a folder of their own."""
    source = tmp_path_factory.mktemp("split-plugin")
    _write_tree(source, SPLIT_PLUGIN)
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), EXAMPLE, str(source)], check=True, timeout=300)
    return target


def _python(plugins, *args, cwd=None):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugins), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_fingerprints_are_the_same_whatever_was_imported_before(plugins, tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE)
    seen = {first: json.loads(_python(plugins, str(probe), first)) for first in ("nothing", "every-plugin",
                                                                                 "submodule")}
    assert seen["nothing"] == seen["every-plugin"] == seen["submodule"]
    fingerprints = seen["nothing"]
    assert None not in fingerprints["cell"][:2] and None not in fingerprints["example cell"][:2]
    assert fingerprints["problem fp-decay"] and fingerprints["method example-midpoint"]


def test_a_report_in_a_fresh_process_keeps_the_rows_of_a_run(plugins, tmp_path):
    """The issue's new user: `run` in one process, `report` in another; no row may be called stale."""
    db = str(tmp_path / "results.sqlite")
    _python(plugins, "-m", "gear_harness", "run", "-p", "fp-decay", "-m", "fp-midpoint", "--h", "0.01,0.001",
            "--repeats", "1", "--time-budget", "0.05", "--db", db, cwd=tmp_path)
    _python(plugins, "-m", "gear_harness", "report", "--name", "x", "-p", "fp-decay", "--db", db, cwd=tmp_path)
    text = (tmp_path / "results" / "x" / "report.md").read_text()
    summary = [line for line in text.splitlines() if line.startswith("| fp-midpoint | h=")]
    assert sorted(line.split("|")[2].strip() for line in summary) == ["h=0.001", "h=0.01"], summary
    assert "stale" not in text


@pytest.fixture
def package(tmp_path, monkeypatch):
    """A package ``fpstatic`` on sys.path whose imports exercise each rule of the closure."""
    _write_tree(tmp_path, {
        "fpstatic/__init__.py": "def helper():\n    return 1\n",
        "fpstatic/main.py": """
            import json

            import fpstatic.a
            from fpstatic import helper
            from . import b


            def later():
                from .sub.deep import thing
                return json, fpstatic.a, helper, b, thing
            """,
        "fpstatic/a.py": "from .c import x\n",
        "fpstatic/b.py": "",
        "fpstatic/c.py": "x = 1\n",
        "fpstatic/sub/__init__.py": "",
        "fpstatic/sub/deep.py": "thing = 2\n",
        "fpstatic/unused.py": "",
    })
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    for name in [n for n in sys.modules if n == "fpstatic" or n.startswith("fpstatic.")]:
        del sys.modules[name]


def test_the_closure_is_read_from_the_source_without_importing(package):
    import fpstatic.main

    names = [m.name for m in module_closure(fpstatic.main)]
    # a submodule imported, a name of the package (its __init__), relative, transitive, inside a function;
    # not json (another package), not fpstatic.sub (only its submodule is imported), not fpstatic.unused
    assert names == ["fpstatic", "fpstatic.a", "fpstatic.b", "fpstatic.c", "fpstatic.main", "fpstatic.sub.deep"]
    assert "fpstatic.sub" not in sys.modules and "fpstatic.sub.deep" not in sys.modules


def _computed(key, data=""):
    return computed_reference_identity(key, data)


@pytest.mark.parametrize("stored, current, stale", [
    (_computed("K", "D"), _computed("K", "D"), False),
    (_computed("K", "D"), _computed("K", "E"), True),  # recomputed with other results
    (_computed("J", "D"), _computed("K", "D"), True),  # computed from other definitions
    (_computed("K", "D"), _computed("K"), False),  # not in the cache here (a report): only the key is judged
    (_computed("J", "D"), _computed("K"), True),
    (_computed("K"), _computed("K", "D"), True),  # could not be computed then, can now
    ("exact:X", "exact:Y", True),
    (NO_REFERENCE, "exact:X", True),
    (UNRECORDED_REFERENCE, "exact:X", False),  # schema 1: the problem fingerprint covered declared references
    (UNRECORDED_REFERENCE, NO_REFERENCE, False),
    (UNRECORDED_REFERENCE, _computed("K", "D"), True),  # …but not a computed one
    (UNRECORDED_REFERENCE, _computed("K"), True),
    (_computed("K", "D"), None, False),  # cannot be determined here: not judged
])
def test_which_references_are_current(stored, current, stale):
    assert changed(Fingerprints("p", "m", stored), Fingerprints("p", "m", current)) == (["reference"] if stale else [])


# ---------------------------------------------------------------------------------------------
# A stale row comes back by the command the report names
# ---------------------------------------------------------------------------------------------


class Versioned(RK4):
    name = "rk4-versioned"


def _commands(text):
    return re.findall(r"gear-harness run [^;\n]*", text)


def _run_commands(commands):
    for command in commands:
        assert cli(shlex.split(command)[1:]) == 0


@pytest.mark.parametrize("only_stale", [False, True])
def test_a_stale_row_is_computed_again_by_the_command_the_report_names(tmp_path, db, only_stale):
    method = Versioned()
    methods = ["rk4-versioned"] if only_stale else None
    with registered(method):
        first = gear_harness.run(["pendulum:rate=0.5"], ["rk4-versioned", "scipy-rk45"], rtol=[1e-6], h=[0.01], db=db,
                            repeats=1)
        method.version = "2"
        if only_stale:
            with pytest.raises(ValueError, match="stale") as raised:
                gear_harness.write_report("r", db=db, methods=methods, results_dir=tmp_path)
            commands = _commands(str(raised.value))
        else:
            text = gear_harness.write_report("r", db=db, results_dir=tmp_path).read_text()
            assert "| rk4-versioned " not in text and "rk4-versioned: 1 row, changed: method" in text
            commands = _commands(text)
        assert len(commands) == 1 and "-m rk4-versioned" in commands[0] and "scipy-rk45" not in commands[0]
        _run_commands(commands)
        text = gear_harness.write_report("r", db=db, methods=methods, results_dir=tmp_path).read_text()
    assert "| rk4-versioned " in text and "left out as stale" not in text
    rows = Store(db).frame().set_index("method")
    assert rows.loc["rk4-versioned", "run_id"] != first.set_index("method").loc["rk4-versioned", "run_id"]
    assert json.loads(rows.loc["rk4-versioned", "params"])["rate"] == 0.5


# ---------------------------------------------------------------------------------------------
# The reference a row was measured against
# ---------------------------------------------------------------------------------------------


class ReferenceSolver(Method):
    """``solve_ivp`` with SciPy's ``solver``; ``scale`` (not part of the fingerprint) perturbs its answer,
    as another platform or library build might."""

    capabilities = Capabilities(adaptive=True)
    description = "a reference solver (test double)"

    def __init__(self, name, solver):
        self.name, self.solver, self.scale = name, solver, 1.0

    def solve(self, problem, request):
        sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, method=self.solver, rtol=request.rtol,
                        atol=request.atol, t_eval=request.t_eval)
        return Solution(status=Status.OK, t_final=sol.t[-1], y_final=self.scale * sol.y[:, -1],
                        y_eval=self.scale * sol.y.T)


@pytest.fixture
def computed(tmp_path, monkeypatch):
    """A problem with a computed reference, its two reference solvers registered, a fresh cache."""
    monkeypatch.setenv(references.CACHE_ENV, str(tmp_path / "cache"))
    values, estimate = ReferenceSolver("fp-ref-radau", "Radau"), ReferenceSolver("fp-ref-dop853", "DOP853")
    spec = ComputedReferenceSpec(solvers=((values.name, 1e-10), (estimate.name, 1e-10)))
    problem = dataclasses.replace(dahlquist(), name="fp-computed", reference=spec, params={})
    with registered(problem), registered(values), registered(estimate):
        yield problem, values


def _run(db):
    return gear_harness.run(["fp-computed"], ["rk4"], h=[0.01], db=db, repeats=1).iloc[0]


def test_a_reference_computed_from_other_methods_makes_its_rows_stale(computed, db):
    problem, values = computed
    first = _run(db)
    assert first["reference_hash"].startswith("computed:") and _run(db)["run_id"] == first["run_id"]
    values.version = "2"  # as a SciPy upgrade changes the fingerprints of the SciPy methods
    assert list(stale_reasons(Store(db).frame())) == ["reference"]  # the report, which computes nothing
    again = _run(db)
    assert again["run_id"] != first["run_id"] and again["reference_hash"] != first["reference_hash"]
    assert list(stale_reasons(Store(db).frame())) == [""]


def test_a_reference_recomputed_with_other_results_makes_its_rows_stale(computed, db):
    problem, values = computed
    first = _run(db)
    for path in (references.cache_dir()).glob("*.npz"):
        path.unlink()
    assert list(stale_reasons(Store(db).frame())) == [""]  # not in the cache: a report cannot judge the data
    values.scale = 1 + 1e-9
    references.resolve(problem)  # recomputed: same cache key, other data
    assert list(stale_reasons(Store(db).frame())) == ["reference"]
    again = _run(db)
    assert again["run_id"] != first["run_id"] and again["err_final"] != first["err_final"]


V1_RESULTS = """CREATE TABLE results (
    key TEXT PRIMARY KEY, problem TEXT, method TEXT, setting TEXT, status TEXT,
    problem_hash TEXT, method_hash TEXT, run_id INTEGER, finished TEXT, row TEXT)"""


def test_a_schema_1_store_is_migrated_and_its_rows_judged(computed, tmp_path, db):
    """Old rows are kept; without a recorded reference, a row measured against a computed one is stale."""
    gear_harness.run(["fp-computed", "pendulum"], ["rk4"], h=[0.01], db=db, repeats=1)
    old = str(tmp_path / "v1.sqlite")
    with sqlite3.connect(old) as conn:
        conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
        conn.execute("INSERT INTO meta VALUES ('schema_version', '1')")
        conn.execute("CREATE TABLE runs (run_id INTEGER PRIMARY KEY AUTOINCREMENT, started TEXT, provenance TEXT)")
        conn.execute(V1_RESULTS)
        conn.execute("ATTACH DATABASE ? AS new", (db,))
        conn.execute("INSERT INTO runs SELECT * FROM new.runs")
        conn.execute("INSERT INTO results SELECT key, problem, method, setting, status, problem_hash, method_hash, "
                     "run_id, finished, json_remove(row, '$.reference_hash') FROM new.results")
    before = Store(old).frame().set_index("problem")
    assert (before["reference_hash"] == UNRECORDED_REFERENCE).all() and len(before) == 2
    with sqlite3.connect(old) as conn:
        assert conn.execute("SELECT value FROM meta").fetchone() == (str(SCHEMA_VERSION),)
    after = gear_harness.run(["fp-computed", "pendulum"], ["rk4"], h=[0.01], db=old, repeats=1).set_index("problem")
    assert after.loc["pendulum", "run_id"] == before.loc["pendulum", "run_id"]  # exact reference: current
    assert after.loc["fp-computed", "run_id"] != before.loc["fp-computed", "run_id"]  # computed: run again

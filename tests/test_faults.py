"""Issue 8: every fault costs at most its own row, every bad input a clear error, no file damaged.

The faulty plugins of ``tests/faulty_plugins/gear_harness_faulty`` break in every way a solver, a problem
factory or a reference can; these tests hold the runner to its contract for each (the table of rows
expected per faulty method is ``gear_harness_faulty.CONTRACT``). Most share a few runs (module-scoped
fixtures); the faults that would take the test process with them on a runner without isolation (a
reference that crashes or hangs, a cell killed from outside) run through the command line, in a
subprocess that sees the plugins by entry point (``gear_harness_faulty.install``).
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from gear_harness.report import write_report
from gear_harness.runner import Matrix, RunOptions, run_matrix
from gear_harness.store import Store

PLUGINS = Path(__file__).resolve().parent / "faulty_plugins"
if str(PLUGINS) not in sys.path:
    sys.path.insert(0, str(PLUGINS))

import gear_harness_faulty as faulty  # noqa: E402

OPTIONS = RunOptions(time_limit=2, time_budget=0.2, repeats=1)
HEALTHY = ("scipy-rk45", "rk4")
#: the faulty methods of the shared run (faulty-memory runs alone, under a memory limit; faulty-slow is a helper)
METHOD_FAULTS = tuple(name for name in faulty.CONTRACT if name != "faulty-memory")
BUILT_IN = f"gear-harness {importlib.metadata.version('gear-harness')}"
CLI_TIMEOUT = 120


def _matrix(problems, methods) -> Matrix:
    return Matrix(problems=list(problems), methods=list(methods), rtols=(1e-4,), steps=(0.01,))


def _runs(db) -> int:
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]


def _result_count(db) -> int:
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT COUNT(*) FROM results").fetchone()[0]


def _by(frame, method, problem=None):
    rows = frame[frame["method"] == method]
    if problem is not None:
        rows = rows[rows["problem"] == problem]
    assert len(rows) == 1, f"expected one row of {method} on {problem or 'the problem'}, got {len(rows)}"
    return rows.iloc[0]


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            state = handle.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def _pids(path: Path) -> list[int]:
    return [int(line) for line in path.read_text().split()] if path.exists() else []


def _kill_leftovers(pids) -> None:
    for pid in pids:
        if _alive(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.fixture(scope="module")
def plugins():
    faulty.register_all()
    yield faulty
    faulty.unregister_all()


@pytest.fixture(scope="module")
def method_run(plugins, tmp_path_factory):
    """Every faulty method beside two healthy ones on dahlquist, then the same matrix again on the same store."""
    folder = tmp_path_factory.mktemp("method-faults")
    db, pidfile = str(folder / "results.sqlite"), folder / "grandchildren.pids"
    matrix = _matrix(["dahlquist"], METHOD_FAULTS + HEALTHY)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("FAULTY_PIDFILE", str(pidfile))
        try:
            started = time.perf_counter()
            first = run_matrix(matrix, db=db, options=OPTIONS, jobs=2, progress=False)
            ended = time.perf_counter()
            grandchildren = _pids(pidfile)
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and any(map(_alive, grandchildren)):
                time.sleep(0.1)
            left = [pid for pid in grandchildren if _alive(pid)]
            runs_before = _runs(db)
            second = run_matrix(matrix, db=db, options=OPTIONS, jobs=2, progress=False)
            runs_after = _runs(db)
        finally:
            _kill_leftovers(_pids(pidfile))
    yield SimpleNamespace(first=first, second=second, db=db, cells=len(matrix.cells()), seconds=ended - started,
                          grandchildren=grandchildren, left=left, runs_before=runs_before, runs_after=runs_after)


# ---------------------------------------------------------------------------------------------
# Faulty methods
# ---------------------------------------------------------------------------------------------


def test_every_cell_gives_exactly_one_row_and_healthy_cells_are_ok(method_run):
    first = method_run.first
    assert len(first) == method_run.cells == len(METHOD_FAULTS) + len(HEALTHY)
    assert first["key"].is_unique and set(first["method"]) == set(METHOD_FAULTS + HEALTHY)
    assert _result_count(method_run.db) == method_run.cells
    for name in HEALTHY:
        row = _by(first, name)
        assert row["status"] == "ok", f"{name}: {row['status']}: {row.get('message')}"
        assert row["err_final"] < 1e-2 and row["wall_median"] > 0


@pytest.mark.parametrize("method", METHOD_FAULTS)
def test_each_fault_gives_the_contracted_row(method_run, method):
    status, words = faulty.CONTRACT[method]
    row = _by(method_run.first, method)
    assert row["status"] == status, f"{method}: {row['status']}: {str(row.get('message'))[:300]}"
    assert faulty.message_ok(method, row.get("message")), f"{method}: message {str(row.get('message'))[:300]!r} " \
                                                          f"should hold {words}"


@pytest.mark.parametrize("method", ["faulty-raise", "faulty-systemexit", "faulty-keyboardinterrupt",
                                    "faulty-segfault", "faulty-exit", "faulty-abort"])
def test_a_crash_or_an_exception_is_a_failed_row_with_its_cause(method_run, method):
    row = _by(method_run.first, method)
    assert row["status"] == "failed"
    assert faulty.message_ok(method, row["message"]), row["message"]


def test_every_row_has_its_fingerprints(method_run):
    for _, row in method_run.first.iterrows():
        for column in ("problem_hash", "method_hash", "reference_hash"):
            assert isinstance(row.get(column), str) and row[column], f"{row['method']}: {column} is {row.get(column)!r}"


def test_a_second_run_runs_again_only_the_interrupted_cells(method_run):
    first = method_run.first.set_index("key")
    second = method_run.second.set_index("key")
    assert method_run.runs_after == method_run.runs_before + 1  # the second run is recorded
    assert sorted(second.index) == sorted(first.index)
    assert _result_count(method_run.db) == method_run.cells
    rerun = sorted(second.loc[second["run_id"] != first.loc[second.index, "run_id"], "method"])
    assert rerun == sorted(faulty.RETRIED), f"run again: {rerun}"


@pytest.mark.parametrize("method, signal_name", [("faulty-selfkill9", "SIGKILL"), ("faulty-selfint", "SIGINT")])
def test_a_cell_killed_from_outside_is_interrupted(method_run, method, signal_name):
    row = _by(method_run.first, method)
    assert row["status"] == "interrupted", f"{row['status']}: {row['message']}"
    assert signal_name in row["message"] and "killed" in row["message"].lower(), row["message"]


@pytest.mark.parametrize("method", ["faulty-sleep", "faulty-spin", "faulty-fork-hang"])
def test_hangs_time_out(method_run, method):
    assert _by(method_run.first, method)["status"] == "timeout"


def test_the_grandchildren_of_a_cell_end_with_it(method_run):
    assert method_run.grandchildren, "faulty-fork did not run (no grandchild pid recorded)"
    assert method_run.left == [], f"still running after their cells ended: {method_run.left}"


@pytest.mark.parametrize("method", [m for m in METHOD_FAULTS if "broke its contract" in faulty.CONTRACT[m][1]])
def test_a_contract_breach_is_named(method_run, method):
    row = _by(method_run.first, method)
    assert row["status"] == "failed", f"{row['status']}: {row.get('message')}"
    assert faulty.message_ok(method, row["message"]), row["message"]


def test_foreign_text_is_stored_clean_and_reported(method_run, tmp_path):
    with sqlite3.connect(method_run.db) as conn:
        stored = {m: json.loads(r) for m, r in conn.execute("SELECT method, row FROM results")}
    for method in ("faulty-surrogate-message", "faulty-nul-message"):
        for text in (stored[method].get("message", ""), _by(method_run.first, method)["message"]):
            assert "\udcff" not in text and "\x00" not in text, repr(text)
        assert faulty.message_ok(method, stored[method]["message"])
    path = write_report("faults", db=method_run.db, results_dir=tmp_path)
    text = path.read_text(encoding="utf-8")
    assert "\x00" not in text and "\udcff" not in text
    assert "click" in text and "javascript:" not in text and "](javascript" not in text  # shown, not a link


def test_rows_name_the_distribution_of_their_method(method_run):
    for name in HEALTHY:
        assert _by(method_run.first, name)["method_distribution"] == BUILT_IN


def test_memory_hunger_is_stopped_by_the_memory_limit(plugins, tmp_path):
    db = str(tmp_path / "memory.sqlite")
    options = RunOptions(time_limit=10, time_budget=0.2, repeats=1, memory_limit=2 * 2**30)
    frame = run_matrix(_matrix(["dahlquist"], ["faulty-memory", "scipy-rk45"]), db=db, options=options,
                       progress=False)
    row = _by(frame, "faulty-memory")
    assert row["status"] == "failed" and "memory limit" in row["message"], f"{row['status']}: {row['message']}"
    assert _by(frame, "scipy-rk45")["status"] == "ok"


# ---------------------------------------------------------------------------------------------
# Problem factories that raise
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def factory_run(plugins, tmp_path_factory):
    db = str(tmp_path_factory.mktemp("factory-faults") / "results.sqlite")
    matrix = Matrix(problems=list(faulty.FACTORY_FAULTS) + ["dahlquist"], methods=list(HEALTHY), rtols=(1e-4,),
                    steps=(0.01,))
    first = run_matrix(matrix, db=db, options=OPTIONS, progress=False)
    runs_before = _runs(db)
    second = run_matrix(matrix, db=db, options=OPTIONS, progress=False)
    return SimpleNamespace(first=first, second=second, db=db, runs_before=runs_before, runs_after=_runs(db))


@pytest.mark.parametrize("problem, exception", [("faulty-factory-zerodiv", "ZeroDivisionError"),
                                                ("faulty-factory-runtime", "RuntimeError")])
def test_a_factory_that_raises_gives_failed_rows(factory_run, problem, exception):
    rows = factory_run.first[factory_run.first["problem"] == problem]
    assert sorted(rows["method"]) == sorted(HEALTHY)
    for _, row in rows.iterrows():
        assert row["status"] == "failed"
        assert problem in row["message"] and exception in row["message"], row["message"]
        assert isinstance(row["problem_hash"], str) and row["problem_hash"]


def test_other_problems_run_beside_a_broken_factory(factory_run):
    rows = factory_run.first[factory_run.first["problem"] == "dahlquist"]
    assert sorted(rows["method"]) == sorted(HEALTHY) and (rows["status"] == "ok").all()


def test_a_broken_factory_is_not_run_again(factory_run):
    first, second = factory_run.first.set_index("key"), factory_run.second.set_index("key")
    assert factory_run.runs_after == factory_run.runs_before + 1
    assert sorted(first.index) == sorted(second.index)
    assert (second["run_id"] == first.loc[second.index, "run_id"]).all()


# ---------------------------------------------------------------------------------------------
# References that fail
# ---------------------------------------------------------------------------------------------


def _check_healthy_rows_without_errors(frame, problem, computed: bool, status: str = "failed", why: str = "") -> None:
    """The healthy methods' rows on ``problem``: solved and timed, no errors; for a ``computed`` reference
    ``reference_status`` is ``status`` and ``reference_message`` holds ``why``."""
    for name in HEALTHY:
        row = _by(frame, name, problem)
        assert row["status"] == "ok", f"{name} on {problem}: {row['status']}: {row.get('message')}"
        assert row.get("wall_median", 0) > 0, f"{name} on {problem}: not timed"
        assert _missing(row.get("err_final")), f"{name} on {problem}: err_final={row.get('err_final')}"
        if computed:
            assert row.get("reference_status") == status, row.get("reference_status")
            assert isinstance(row.get("reference_message"), str) and why in row["reference_message"]
        else:
            assert isinstance(row.get("metrics_message"), str) and row["metrics_message"]


@pytest.fixture(scope="module")
def reference_run(plugins, tmp_path_factory):
    db = str(tmp_path_factory.mktemp("reference-faults") / "results.sqlite")
    problems = ["faulty-ref-raise", "faulty-ref-shape", "faulty-ref-exact-raise"]
    return run_matrix(_matrix(problems, HEALTHY), db=db, options=OPTIONS, progress=False)


@pytest.mark.parametrize("problem, computed", [("faulty-ref-raise", True), ("faulty-ref-shape", False),
                                               ("faulty-ref-exact-raise", False)])
def test_a_failing_reference_leaves_the_rows_without_errors(reference_run, problem, computed):
    _check_healthy_rows_without_errors(reference_run, problem, computed, why="no solver could compute")


# ---------------------------------------------------------------------------------------------
# Through the command line, with the plugins found by entry point
# ---------------------------------------------------------------------------------------------


def _cli(tmp: Path, args, timeout: float = CLI_TIMEOUT, **extra_env) -> SimpleNamespace:
    """``python -m gear_harness <args>`` in ``tmp`` with the faulty plugins installed; on a time-out the whole
    process group is killed and ``returncode`` is None."""
    env = faulty.install(tmp / "site")
    env.update(GEAR_HARNESS_CACHE=str(tmp / "cache"), **extra_env)
    started = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "gear_harness", *args], cwd=tmp, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        code = None
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # anything the run left in its session
        except (ProcessLookupError, PermissionError):
            pass
    return SimpleNamespace(code=code, out=out, err=err, seconds=time.perf_counter() - started)


def _run_args(db, problems, methods, time_limit=2):
    args = ["run", "--rtol", "1e-4", "--h", "0.01", "--repeats", "1", "--time-budget", "0.2",
            "--time-limit", str(time_limit), "--db", str(db)]
    for problem in problems:
        args += ["-p", problem]
    for method in methods:
        args += ["-m", method]
    return args


def _frame(db):
    with Store(db) as store:
        return store.frame()


def test_a_reference_that_crashes_costs_no_row(tmp_path):
    db = tmp_path / "r.sqlite"
    result = _cli(tmp_path, _run_args(db, ["faulty-ref-segfault", "dahlquist"], [*HEALTHY, "faulty-exit"]))
    assert result.code == 0, result.err[-2000:]
    frame = _frame(db)
    assert len(frame) == 6 and frame["key"].is_unique
    _check_healthy_rows_without_errors(frame, "faulty-ref-segfault", computed=True, why="SIGSEGV")
    assert (frame[frame["method"].isin(HEALTHY) & (frame["problem"] == "dahlquist")]["status"] == "ok").all()
    for problem in ("faulty-ref-segfault", "dahlquist"):
        assert _by(frame, "faulty-exit", problem)["status"] == "failed"
    # entry-point plugins carry their distribution, built-ins the harness's
    assert set(frame.loc[frame["method"] == "faulty-exit", "method_distribution"]) == {faulty.DISTRIBUTION}
    assert set(frame.loc[frame["method"].isin(HEALTHY), "method_distribution"]) == {BUILT_IN}


def test_a_reference_that_hangs_is_stopped_by_the_time_limit(tmp_path):
    db = tmp_path / "r.sqlite"
    result = _cli(tmp_path, _run_args(db, ["faulty-ref-slow", "dahlquist"], HEALTHY), timeout=90)
    assert result.code == 0, f"exit {result.code} after {result.seconds:.0f} s: {result.err[-2000:]}"
    assert result.seconds < 60
    frame = _frame(db)
    assert len(frame) == 4
    _check_healthy_rows_without_errors(frame, "faulty-ref-slow", computed=True, status="timeout", why="time limit")


def test_a_child_killed_from_outside_is_interrupted_and_run_again(tmp_path):
    db, log = tmp_path / "r.sqlite", tmp_path / "slow.log"
    args = _run_args(db, ["dahlquist"], ["faulty-slow", "rk4"], time_limit=10)
    args[args.index("--rtol") + 1] = "1e-4,1e-5"
    env = faulty.install(tmp_path / "site")
    env.update(GEAR_HARNESS_CACHE=str(tmp_path / "cache"), FAULTY_SLOW_LOG=str(log), FAULTY_SLOW_SECONDS="1.5")
    proc = subprocess.Popen([sys.executable, "-m", "gear_harness", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (log.exists() and log.read_text().strip()):
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            time.sleep(0.05)
        pid, rtol = log.read_text().split("\n")[0].split()
        assert int(pid) != proc.pid, "the cell ran in the run's own process"
        os.kill(int(pid), signal.SIGKILL)
        out, err = proc.communicate(timeout=CLI_TIMEOUT)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert proc.returncode == 0, err[-2000:]
    first = _frame(db)
    assert len(first) == 3
    killed = first[(first["method"] == "faulty-slow") & (first["rtol"] == float(rtol))].iloc[0]
    assert killed["status"] == "interrupted" and "SIGKILL" in killed["message"], killed["message"]
    others = first[first["key"] != killed["key"]]
    assert (others["status"] == "ok").all(), others[["method", "status", "message"]].to_dict("records")
    again = _cli(tmp_path, args, FAULTY_SLOW_SECONDS="0.1")
    assert again.code == 0, again.err[-2000:]
    second = _frame(db).set_index("key")
    first = first.set_index("key")
    assert len(second) == 3 and (second["status"] == "ok").all()
    changed = sorted(second.index[second["run_id"] != first.loc[second.index, "run_id"]])
    assert changed == [killed["key"]]


def test_the_command_line_runs_beside_a_factory_that_raises(tmp_path):
    """Through the command line too (it validates the parameters without building the problem): the broken
    factories cost their own rows, and the report shows them."""
    db = tmp_path / "r.sqlite"
    problems = ["faulty-factory-zerodiv", "faulty-factory-runtime", "dahlquist"]
    result = _cli(tmp_path, _run_args(db, problems, HEALTHY))
    assert result.code == 0, result.err[-2000:]
    frame = _frame(db)
    assert len(frame) == 6
    broken = frame[frame["problem"] != "dahlquist"]
    assert (broken["status"] == "failed").all() and broken["message"].str.contains("could not be built").all()
    assert (frame[frame["problem"] == "dahlquist"]["status"] == "ok").all()
    report = _cli(tmp_path, ["report", "--name", "r", "--db", str(db)])
    assert report.code == 0, report.err[-2000:]
    assert (tmp_path / "results" / "r" / "report.md").read_text().count("could not be built") == 4

"""Plugin code that runs in the harness's own process cannot stop a run or a listing (issue 20, items 1, 2, 3,
6 and 15a): problem factories that hang, crash or raise ``SystemExit``/``KeyboardInterrupt``; plugin modules that
raise them at import; method hooks that raise; processes a cell starts in a session of its own; a cell that closes
the descriptors it inherited.

Each command runs once for the module (the real command line, ``python -m gear_harness``, a store of its own),
with the plugins of ``gear_harness_faulty.parent_plugins`` / ``third_round`` it tests installed by entry point.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "faulty_plugins"))

from gear_harness_faulty import parent_plugins  # noqa: E402

#: seconds after which a command counts as hung (each takes a few seconds when nothing hangs)
HANG = 90.0

FACTORIES = ("faulty3-factory-sleep", "faulty3-factory-segfault", "faulty3-factory-exit", "parent-factory-interrupt")
IMPORTS = ("faulty3-import-exit", "faulty3-import-argparse", "faulty3-import-interrupt")
HOOKS = ("faulty3-availability-raises", "faulty3-capabilities-raises")
CELLS = ("parent-session-fork", "parent-close-fds")


class Outcome:
    def __init__(self, code, out: str, err: str, hung: bool, db: Path, pids: list[int]):
        self.code, self.out, self.err, self.hung, self.db, self.pids = code, out, err, hung, db, pids

    def rows(self) -> dict[tuple[str, str], dict]:
        if not self.db.is_file():
            return {}
        conn = sqlite3.connect(self.db)
        try:
            return {(p, m): json.loads(row) for p, m, row in conn.execute("SELECT problem, method, row FROM results")}
        finally:
            conn.close()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as stat:
            return stat.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except OSError:
        return False


def _in_session(sid: int) -> list[int]:
    """The live processes of session ``sid``."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", "rb") as stat:
                    fields = stat.read().rsplit(b")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != b"Z":
                found.append(int(entry))
    return found


def cli(tmp: Path, plugins, *args: str) -> Outcome:
    """``python -m gear_harness *args`` (``DB`` replaced by a store of its own) with ``plugins`` installed; a hang
    is killed after :data:`HANG` s (with whatever it started in sessions of their own, recorded in the pidfile)."""
    tmp.mkdir(parents=True, exist_ok=True)
    env = parent_plugins.install(tmp / "site", list(plugins))
    env["FAULTY_PIDFILE"] = str(tmp / "pids")
    env["COLUMNS"] = "250"
    db = tmp / "results.sqlite"
    args = tuple(str(db) if a == "DB" else a for a in args)
    proc = subprocess.Popen([sys.executable, "-m", "gear_harness", *args], cwd=tmp, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    hung = False
    try:
        out, err = proc.communicate(timeout=HANG)
    except subprocess.TimeoutExpired:
        hung = True
        os.killpg(proc.pid, signal.SIGKILL)
    pids = [int(p) for p in (tmp / "pids").read_text().split()] if (tmp / "pids").exists() else []
    if hung:
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        out, err = proc.communicate()
    return Outcome(proc.returncode, out, err, hung, db, pids)


@pytest.fixture(scope="module")
def factories_run(tmp_path_factory) -> Outcome:
    args = ["run", "--db", "DB", "-m", "rk4", "--h", "0.01", "--time-limit", "1"]
    for name in (*FACTORIES, "dahlquist"):
        args += ["-p", name]
    return cli(tmp_path_factory.mktemp("factories"), FACTORIES, *args)


def _run_methods(tmp: Path, installed, methods) -> Outcome:
    args = ["run", "--db", "DB", "-p", "dahlquist", "--rtol", "1e-6", "--h", "0.01"]
    for name in (*methods, "rk4"):
        args += ["-m", name]
    return cli(tmp, installed, *args)


@pytest.fixture(scope="module")
def imports_run(tmp_path_factory) -> Outcome:
    return _run_methods(tmp_path_factory.mktemp("imports"), IMPORTS, ())


@pytest.fixture(scope="module")
def hooks_run(tmp_path_factory) -> Outcome:
    return _run_methods(tmp_path_factory.mktemp("hooks"), HOOKS, HOOKS)


@pytest.fixture(scope="module")
def cells_run(tmp_path_factory) -> Outcome:
    outcome = _run_methods(tmp_path_factory.mktemp("cells"), CELLS, CELLS)
    yield outcome
    for pid in outcome.pids:
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)


# --- item 1: problem factories built in the parent ----------------------------------------------


def test_factories_that_hang_crash_or_exit_cost_only_their_rows(factories_run):
    o = factories_run
    assert not o.hung, "a factory's build stopped the run"
    assert o.code == 0, o.err
    rows = o.rows()
    assert rows[("dahlquist", "rk4")]["status"] == "ok"
    expected = {"faulty3-factory-sleep": ("timeout", "time limit of 1 s"),
                "faulty3-factory-segfault": ("failed", "SIGSEGV"),
                "faulty3-factory-exit": ("failed", "SystemExit(0)"),
                "parent-factory-interrupt": ("failed", "KeyboardInterrupt")}
    for name, (status, words) in expected.items():
        row = rows[(name, "rk4")]
        assert row["status"] == status, (name, row)
        assert f"problem {name!r} could not be built" in row["message"] and words in row["message"], row["message"]
    assert "Traceback" not in o.err


def test_list_problems_shows_broken_factories_as_unavailable(tmp_path):
    broken = ("faulty3-factory-segfault", "faulty3-factory-exit", "parent-factory-interrupt")
    o = cli(tmp_path, broken, "list", "problems")
    assert not o.hung and o.code == 0, o.err
    assert "dahlquist (n=" in o.out
    for name, words in zip(broken, ("SIGSEGV", "SystemExit(0)", "KeyboardInterrupt")):
        assert f"{name}: unavailable" in o.out
        block = o.out.split(f"{name}: unavailable", 1)[1].splitlines()[1]
        assert words in block, block


def test_build_problem_guards_a_run_time_factory():
    """In this process (a run-time registration is built here): an alarm bounds a sleeping factory, a guard
    catches SystemExit; the registry and the process go on."""
    from gear_harness import registry
    from gear_harness.core import ProblemFactory
    from gear_harness.options import BuildFailure, build_problem

    def sleeping(**_):
        time.sleep(30)

    def exiting(**_):
        raise SystemExit(4)

    before = signal.getitimer(signal.ITIMER_REAL)
    for name, build in (("parent-test-sleep", sleeping), ("parent-test-exit", exiting)):
        registry.register_problem(ProblemFactory(name=name, build=build, summary="tests"), replace=True)
    try:
        slept = build_problem("parent-test-sleep", time_limit=0.2)
        exited = build_problem("parent-test-exit")
    finally:
        registry.unregister("problem", "parent-test-sleep")
        registry.unregister("problem", "parent-test-exit")
    assert isinstance(slept, BuildFailure) and slept.status == "timeout" and slept.fatal
    assert "time limit of 0.2 s" in slept.message
    assert isinstance(exited, BuildFailure) and "SystemExit(4)" in exited.message
    assert (signal.getitimer(signal.ITIMER_REAL)[0] > 0) == (before[0] > 0)  # a test runner's timer is put back


# --- item 2: plugin modules that raise SystemExit / KeyboardInterrupt at import -----------------


def test_list_methods_shows_plugins_whose_import_raised(tmp_path):
    o = cli(tmp_path, (*IMPORTS, *HOOKS), "list", "methods")
    assert not o.hung and o.code == 0, o.err
    lines = {line.split()[0]: line for line in o.out.splitlines() if line.strip()}
    assert "available" in lines["rk4"]
    assert "unavailable" in lines["faulty3-import-exit"] and "its import raised SystemExit(0)" in o.out
    assert "its import raised SystemExit(2)" in lines["faulty3-import-argparse"]
    assert "unrecognized arguments" in lines["faulty3-import-argparse"]  # what it printed, quoted, not on stderr
    assert "its import raised KeyboardInterrupt" in lines["faulty3-import-interrupt"]
    assert "usage:" not in o.err


def test_run_goes_on_beside_plugins_whose_import_raised(imports_run):
    o = imports_run
    assert not o.hung and o.code == 0, o.err
    assert o.rows()[("dahlquist", "rk4")]["status"] == "ok"
    assert "usage:" not in o.err and "Traceback" not in o.err


def test_a_real_interrupt_during_an_import_still_stops():
    from gear_harness import registry

    class Interrupted:
        def load(self):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)

    class RaisesItself:
        def load(self):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        registry._import_entry_point(Interrupted())
    with pytest.raises(registry.ImportRaised, match=r"its import raised KeyboardInterrupt\(\)"):
        registry._import_entry_point(RaisesItself())
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# --- item 3: method hooks evaluated in the parent -------------------------------------------------


def test_list_methods_shows_methods_whose_hooks_raise(tmp_path):
    o = cli(tmp_path, HOOKS, "list", "methods")
    assert not o.hung and o.code == 0, o.err
    lines = {line.split()[0]: line for line in o.out.splitlines() if line.strip()}
    for name, words in (("faulty3-availability-raises", "availability()"),
                        ("faulty3-capabilities-raises", "capabilities")):
        assert lines[name].split()[1] == "unavailable" and "RuntimeError" in lines[name] and words in lines[name]


def test_run_gives_methods_whose_hooks_raise_their_rows(hooks_run):
    assert hooks_run.code == 0 and "Traceback" not in hooks_run.err, hooks_run.err
    rows = hooks_run.rows()
    assert rows[("dahlquist", "rk4")]["status"] == "ok"
    for name in HOOKS:
        row = rows[("dahlquist", name)]
        assert row["status"] in ("failed", "unavailable") and "deliberate RuntimeError" in row["message"], row


# --- item 6: processes a cell starts in a session of its own ------------------------------------


def test_a_cells_new_session_ends_with_it(cells_run):
    o = cells_run
    assert not o.hung, "the run (its stdout a pipe) waited for a process holding it"
    assert o.rows()[("dahlquist", "parent-session-fork")]["status"] == "ok"
    assert o.pids, "the method started no process"
    assert not [pid for pid in o.pids if _alive(pid) or _in_session(pid)]


def _new_session_then(conn, pidfile: str, how: str) -> None:
    """A job that starts ``sleep 600`` in a session of its own, then hangs (``"hang"``) or dies at once."""
    child = subprocess.Popen(["sleep", "600"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             start_new_session=True)
    Path(pidfile).write_text(str(child.pid))
    if how == "hang":
        time.sleep(600)
    os._exit(3)  # no clean-up of its own


@pytest.mark.parametrize("how, kind", [("hang", "timeout"), ("exit", "died")])
def test_a_killed_or_dead_childs_new_session_is_killed_with_it(tmp_path, how, kind):
    from gear_harness.sandbox import run_in_child

    pidfile = tmp_path / "pid"
    assert run_in_child(_new_session_then, (str(pidfile), how), 2.0)[0] == kind
    pid = int(pidfile.read_text())
    for _ in range(50):
        if not _alive(pid):
            break
        time.sleep(0.1)
    alive = _alive(pid)
    if alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive


# --- item 15a: a cell that closes its inherited descriptors --------------------------------------


def test_closed_descriptors_give_a_row_and_no_traceback(cells_run):
    o = cells_run
    assert "Traceback" not in o.err, o.err
    row = o.rows()[("dahlquist", "parent-close-fds")]
    assert row["status"] == "failed" and "pipe" in row["message"], row


@pytest.mark.parametrize("name", ["faulty3-availability-raises"])
def test_a_cell_in_this_process_gives_a_hook_that_raises_its_row(name):
    """Without the sandbox (isolate=False) a hook that raises is the cell's failed row, not an exception."""
    from gear_harness_faulty import third_round

    from gear_harness.cell import run_cell
    from gear_harness.core import Setting
    from gear_harness.options import Cell, RunOptions
    from gear_harness.testing import registered

    with registered(third_round.METHODS[name]):
        row = run_cell(Cell("dahlquist", (), name, Setting(h=0.01)), RunOptions(isolate=False, repeats=1))
    assert row["status"] == "failed" and "availability() raised RuntimeError" in row["message"], row


def test_a_step_that_does_not_fit_a_plugin_problem_is_refused_up_front(tmp_path):
    """run builds a plugin's problem (sandboxed first, under the run's time limit) to check --h against its span."""
    o = cli(tmp_path, ["faulty3-mutating-rhs"], "run", "--db", "DB", "-p", "faulty3-mutating-rhs", "-m", "rk4",
            "--h", "5", "--time-limit", "20")
    assert not o.hung and o.code == 2, (o.code, o.err)
    assert "faulty3-mutating-rhs" in o.err and "h=5" in o.err and not o.db.exists(), o.err


def test_a_sigterm_during_a_plugins_import_stops_the_command(tmp_path):
    """A SIGTERM while a plugin module is imported is the user's (or the system's), not the plugin's: the command
    ends as it does on any SIGTERM (exit 143), instead of taking it for the plugin's failure and going on."""
    site = tmp_path / "site"
    info = site / "slow_import_plugin-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: slow_import_plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[gear_harness.methods]\nslow-import = slow_import_plugin:method\n")
    marker = tmp_path / "importing"
    (site / "slow_import_plugin.py").write_text(
        f"import pathlib, time\npathlib.Path({str(marker)!r}).touch()\ntime.sleep(60)\nmethod = None\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "gear_harness", "list", "methods"], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + HANG
        while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert marker.exists(), proc.communicate()[1] if proc.poll() is not None else "the import never began"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=HANG)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, (proc.returncode, out[-500:], err[-500:])
    assert "slow-import" not in out, out  # the listing did not go on as if the plugin had failed


def test_a_serial_sweeps_points_end_what_they_start(tmp_path):
    """A sweep with one job solves its points in this process: what a point starts (in a session of its own)
    ends with the point, so `sweep … | cat` does not wait for it."""
    o = cli(tmp_path, ["parent-session-fork"], "sweep", "--db", "DB", "--from", "0.6", "--to", "0.62", "--step",
            "0.01", "--settle", "5", "--periods", "4", "--direction", "up", "--method", "parent-session-fork")
    assert not o.hung, "the sweep (its stdout a pipe) waited for a process holding it"
    assert o.code == 0 and "3 points, 3 ok" in o.out + o.err, (o.code, o.out[-400:], o.err[-400:])
    assert len(o.pids) == 3, o.pids
    assert not [pid for pid in o.pids if _alive(pid) or _in_session(pid)]

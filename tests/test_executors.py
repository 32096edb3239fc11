"""Issue 11, section 3: the cells on Dask distributed through the runner's executor seam.

The same deterministic matrix gives the same rows serially, on the local pool and on a ``LocalCluster``; every row
carries its host; a worker killed mid-run loses only its running cell, whose row says *interrupted*, and a rerun
completes it; the command line's ``--executor``/``--scheduler`` refuse bad combinations. The tests that need
dask.distributed are skipped without it, except in CI (CI=true), where they fail: scripts/bootstrap.sh installs
the extra.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import io
import os
import re
import signal
import socket
import sys
import threading
import time
import unittest.mock

import pandas as pd
import pytest
from conftest import IN_CI

from gear_harness import cli, dispatch, runner
from gear_harness.runner import Matrix, RunOptions, run_matrix
from gear_harness.store import Store

OPTIONS = RunOptions(repeats=1, time_budget=0.05, time_limit=30)
#: fast and deterministic: fixed-step methods at two steps, the handwritten Gear at one tolerance
MATRIX = Matrix(problems=["pendulum:t_end=1"], methods=["rk4", "euler", "gear"], rtols=(1e-6,), steps=(0.01, 0.005))
#: columns that depend on when or where a cell ran, not on what it computed
VARYING = re.compile(r"^(wall_|cpu_)|^(host|repeats|timer|setup_s|run_id|finished)$")


def _distributed_or_skip():
    try:
        import distributed  # noqa: F401
    except ImportError:
        hint = "dask.distributed is not installed: pip install 'gear-harness[distributed]'"
        if IN_CI:
            pytest.fail(f"{hint} (scripts/bootstrap.sh installs it in CI)")
        pytest.skip(hint)


@pytest.fixture(scope="module")
def dask(tmp_path_factory):
    """A :class:`gear_harness.executors.DaskExecutor` on a LocalCluster of 2 workers, started; a task whose
    worker dies is not retried elsewhere (``allowed-failures: 0``), so that a killed worker costs its cell."""
    _distributed_or_skip()
    import dask as dask_module

    from gear_harness.executors import dask_executor

    with dask_module.config.set({"distributed.scheduler.allowed-failures": 0}), dask_executor(None, 2) as executor:
        assert executor.client is None  # started by the first cell, not before
        executor.submit(os.getpid).result()
        yield executor


def _comparable(frame: pd.DataFrame) -> pd.DataFrame:
    frame = frame.drop(columns=[c for c in frame.columns if VARYING.search(c)])
    return frame.sort_values("key").reset_index(drop=True)


def test_serial_local_pool_and_local_cluster_give_the_same_rows(tmp_path, dask):
    serial = run_matrix(MATRIX, db=tmp_path / "serial.sqlite", options=OPTIONS, progress=False)
    pool = run_matrix(MATRIX, db=tmp_path / "pool.sqlite", options=OPTIONS, jobs=2, progress=False)
    cluster = run_matrix(MATRIX, db=tmp_path / "dask.sqlite", options=OPTIONS, jobs=2, executor=dask, progress=False)
    assert len(serial) == len(MATRIX.cells()) == 5
    assert (serial["status"] == "ok").all(), serial[["method", "setting", "message"]]
    for frame in (pool, cluster):
        pd.testing.assert_frame_equal(_comparable(frame), _comparable(serial))
    for frame in (serial, pool, cluster):  # every row says where it ran (all here: one machine)
        assert (frame["host"] == socket.gethostname()).all()
        assert frame["wall_median"].notna().all()


def test_local_cluster_workers_may_start_the_cells_child_processes(dask):
    from gear_harness.executors import _daemonic

    assert not any(dask.client.run(_daemonic).values())


def test_an_existing_scheduler_runs_the_cells_through_the_command_line(tmp_path, dask, capsys):
    db = str(tmp_path / "remote.sqlite")
    address = dask.client.scheduler.address
    argv = ["run", "-p", "dahlquist", "-m", "rk4", "--h", "0.01,0.005", "--repeats", "1", "--time-budget", "0.05",
            "--executor", "dask", "--scheduler", address, "--jobs", "2", "--db", db]
    assert cli.main(argv) == 0, capsys.readouterr().err
    assert "2 run (2 ok)" in capsys.readouterr().out
    with Store(db) as store:
        frame = store.frame()
    assert len(frame) == 2 and (frame["host"] == socket.gethostname()).all()


def test_a_killed_worker_loses_only_its_running_cell_and_a_rerun_completes_it(tmp_path, dask):
    # two fast cells, then two slow ones (a few seconds each) running on both workers when one worker is killed;
    # the slow cells take ten times longer on a loaded machine: their own time limit keeps them from timing out
    options = RunOptions(repeats=1, time_budget=0.05, time_limit=300)
    matrix = Matrix(problems=["pendulum:t_end=1"], methods=["rk4"], steps=(0.01, 0.005, 1e-5, 1.2e-5))
    db = tmp_path / "killed.sqlite"
    fast_done = threading.Event()
    killed: list[str] = []

    def kill_a_busy_worker() -> None:
        fast_done.wait(60)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            busy = [worker for worker, keys in dask.client.processing().items() if keys]
            if len(busy) == 2:
                break
            time.sleep(0.05)
        time.sleep(0.5)
        pids = dask.client.run(os.getpid)
        killed.append(busy[0])
        os.kill(pids[busy[0]], signal.SIGKILL)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    first = run_matrix(matrix, db=db, options=options, jobs=2, executor=dask, progress=False,
                       on_progress=lambda done, total: done >= 2 and fast_done.set())
    killer.join(5)
    assert killed, "no worker was killed"
    statuses = dict(zip(first["setting"], first["status"]))
    assert statuses["h=0.01"] == statuses["h=0.005"] == "ok"  # finished before: stored
    assert sorted(statuses[s] for s in ("h=1e-05", "h=1.2e-05")) == ["interrupted", "ok"], statuses
    lost = first[first["status"] == "interrupted"].iloc[0]
    assert "worker" in lost["message"] and "resumed run" in lost["message"]

    dask.client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker
    second = run_matrix(matrix, db=db, options=options, jobs=2, executor=dask, progress=False)
    assert second.attrs["ran"] == [lost["key"]]  # only the lost cell runs again
    assert (second["status"] == "ok").all()


def _cli(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(argv)
    return code, err.getvalue()


RUN = ["run", "-p", "dahlquist", "-m", "rk4", "--h", "0.01"]


@pytest.mark.parametrize("argv, named", [
    (RUN + ["--executor", "threads"], "'threads'"),
    (RUN + ["--scheduler", "tcp://127.0.0.1:8786"], "scheduler='tcp://127.0.0.1:8786' needs --executor dask"),
    (RUN + ["--executor", "local", "--scheduler", "tcp://h:1"], "only with --executor dask"),
    (RUN + ["--executor", "dask", "--scheduler", ""], "is not an address"),
    (RUN + ["--executor", "dask", "--scheduler", "tcp://a b:1"], "is not an address"),
    (["reproduce", "--scheduler", "tcp://h:1"], "needs --executor dask"),
    (["reproduce", "--executor", "ray"], "'ray'"),
])
def test_bad_executor_options_exit_2_with_one_line(argv, named):
    with unittest.mock.patch.object(runner, "run_matrix") as run:
        code, err = _cli(argv)
    assert code == 2 and not run.called
    assert len(err.splitlines()) == 1 and err.startswith("gear-harness: error: ") and named in err, err


def test_without_dask_the_executor_is_refused_with_the_install_hint():
    with unittest.mock.patch.dict(sys.modules, {"distributed": None}), \
            unittest.mock.patch.object(runner, "run_matrix") as run:
        code, err = _cli(RUN + ["--executor", "dask"])
    assert code == 2 and not run.called
    assert "pip install 'gear-harness[distributed]'" in err and len(err.splitlines()) == 1, err


def test_a_run_that_never_reaches_the_runner_starts_no_cluster():
    """``--executor dask`` hands run_matrix an executor that has started nothing yet (a patched run_matrix, as in
    tests/test_fuzz.py, or a run whose cells are all stored, starts no cluster)."""
    _distributed_or_skip()
    seen = {}

    def recorder(matrix, **kw):
        seen["executor"] = kw["executor"]
        return pd.DataFrame({"status": pd.Series([], dtype=str)})

    with unittest.mock.patch.object(runner, "run_matrix", recorder):
        code, err = _cli(RUN + ["--executor", "dask", "--jobs", "2"])
    assert code == 0, err
    assert seen["executor"] is not None and seen["executor"].client is None


def test_a_report_says_when_its_timings_come_from_several_hosts(tmp_path):
    import sqlite3

    from gear_harness.report import write_report

    db = str(tmp_path / "hosts.sqlite")
    matrix = Matrix(problems=["dahlquist"], methods=["rk4"], steps=(0.01, 0.005))
    run_matrix(matrix, db=db, options=OPTIONS, progress=False)
    one_host = write_report("one-host", db=db, results_dir=tmp_path).read_text()
    assert "hosts**" not in one_host
    with sqlite3.connect(db) as conn:  # as if the second cell had run on another machine
        key = conn.execute("SELECT key FROM results ORDER BY key LIMIT 1").fetchone()[0]
        conn.execute("UPDATE results SET row = json_set(row, '$.host', 'node-b') WHERE key = ?", (key,))
    text = write_report("two-hosts", db=db, results_dir=tmp_path).read_text()
    line = next(line for line in text.splitlines() if "hosts**" in line)
    listed = ", ".join(f"{host} (1 row)" for host in sorted([socket.gethostname(), "node-b"]))
    assert line == f"**Timings from 2 hosts**: {listed}; compare times within one host.", line


def test_reproduce_runs_its_stages_on_the_dask_executor():
    _distributed_or_skip()
    from gear_harness.studies import reproduce

    seen = []

    def run_study(study, **kw):
        seen.append(dispatch.current_executor())  # what every stage's run_matrix dispatches on
        return {}

    with unittest.mock.patch.object(reproduce, "run_study", run_study), \
            unittest.mock.patch.object(reproduce, "write_study_report", lambda study, db=None: "report.md"):
        code, err = _cli(["reproduce", "--executor", "dask", "--jobs", "2"])
    assert code == 0, err
    assert len(seen) == 1 and type(seen[0]).__name__ == "DaskExecutor" and seen[0].client is None
    assert dispatch.current_executor() is None  # and only within the command


# -- sweeps side by side (gear_harness.studies.sweep.run_sweeps) ---------------------------------------------

#: two continued sweeps (both directions of one range) and one without continuation, short and deterministic
SWEEP_COMMON = {"settle_periods": 10, "measured_periods": 4, "method": "scipy-dop853", "rtol": 1e-6}


def _sweep_specs():
    from gear_harness.studies.sweep import SweepSpec

    up = SweepSpec(0.7, 0.74, 0.02, "up", fixed={"backlash": "exact"}, **SWEEP_COMMON)
    return [up, up.reversed(), SweepSpec(0.7, 0.74, 0.02, "up", fixed={"backlash": "poly7"}, continuation=False,
                                         **SWEEP_COMMON)]


def _same_points(points):
    """The points without what depends on when and where they ran."""
    import dataclasses

    return [dataclasses.replace(p, wall_s=0.0, host="", commit="") for p in points]


def test_sweeps_give_the_same_points_serially_on_the_local_pool_and_on_a_local_cluster(tmp_path, dask):
    from gear_harness.studies.sweep import SweepStore, run_sweeps

    specs = _sweep_specs()
    serial = run_sweeps(specs, db=tmp_path / "serial.sqlite")
    pool = run_sweeps(specs, db=tmp_path / "pool.sqlite", jobs=2)
    cluster = run_sweeps(specs, db=tmp_path / "dask.sqlite", jobs=2, executor=dask)
    assert [len(points) for points in serial] == [3, 3, 3]
    assert all(p.ok for points in serial for p in points), [p.message for points in serial for p in points]
    for other in (pool, cluster):
        assert [_same_points(points) for points in other] == [_same_points(points) for points in serial]
    # every point says where it ran and on which commit; the stored ones are what was returned
    assert {p.host for points in cluster for p in points} == {socket.gethostname()}
    assert all(p.commit and p.fingerprint for points in pool for p in points)
    with SweepStore(tmp_path / "dask.sqlite") as store:
        assert [store.points(spec) for spec in specs] == cluster


def test_a_sweep_without_continuation_starts_every_point_from_rest_and_runs_them_side_by_side(tmp_path):
    from gear_harness.studies.sweep import run_sweeps, solve_point

    spec = _sweep_specs()[2]
    started = []
    (points,) = run_sweeps([spec], db=tmp_path / "s.sqlite", jobs=2, on_point=lambda s, p: started.append(p.index))
    assert sorted(started) == [0, 1, 2]
    assert all(not p.continued and p.start_state == (0.0, 0.0) for p in points)
    # each point is the one solved alone from the problem's own initial state
    assert _same_points(points) == _same_points([solve_point(spec, i, v, None) for i, v in enumerate(spec.values())])
    assert "continuation" in spec.key and "continuation" not in _sweep_specs()[0].key


class _LosingExecutor(concurrent.futures.Executor):
    """Runs calls here, but loses the call of one (spec direction, index) as a dead worker would."""

    def __init__(self, direction, index):
        self.lose = (direction, index)

    def submit(self, fn, /, *args, **kwargs):
        future = concurrent.futures.Future()
        spec, index = args[0], args[1]
        if (spec.direction, index) == self.lose:
            future.set_exception(dispatch.CellLost("the worker running the point was lost"))
        else:
            future.set_result(fn(*args, **kwargs))
        return future


def test_a_lost_point_stops_only_its_sweep_and_a_rerun_resumes_it(tmp_path):
    from gear_harness.studies.sweep import SweepStore, run_sweeps

    specs = _sweep_specs()[:2]
    db = tmp_path / "s.sqlite"
    with pytest.warns(UserWarning, match=r"stopped after 1 of 3 points \(point 1 lost"):
        up, down = run_sweeps(specs, db=db, jobs=2, executor=_LosingExecutor("up", 1))
    assert [p.index for p in up] == [0] and [p.index for p in down] == [0, 1, 2]
    solved = []
    up, down = run_sweeps(specs, db=db, on_point=lambda s, p: solved.append((s.direction, p.index)))
    assert solved == [("up", 1), ("up", 2)]  # only what was lost, continued from the stored point 0
    assert up[1].continued and up[1].start_state == up[0].end_state
    with SweepStore(db) as store:
        assert len(store.points(specs[0])) == 3


def test_a_point_whose_process_is_killed_from_outside_is_not_stored(tmp_path):
    """A point's child process killed by SIGKILL (an OOM kill, a user's kill) is *interrupted*: not stored, its
    sweep stops with a warning, and the next run solves it."""
    from gear_harness import registry
    from gear_harness.core import Capabilities, Method
    from gear_harness.studies.sweep import SweepSpec, SweepStore, run_sweeps

    class Killed(Method):
        name = "killed-in-its-process"
        capabilities = Capabilities(adaptive=True)

        def solve(self, problem, request):
            os.kill(os.getpid(), signal.SIGKILL)

    registry.register_method(Killed())
    try:
        spec = SweepSpec(0.7, 0.72, 0.02, fixed={"backlash": "exact"}, settle_periods=4, measured_periods=2,
                         method="killed-in-its-process")
        with pytest.warns(UserWarning, match="killed by SIGKILL from outside"):
            (points,) = run_sweeps([spec], db=tmp_path / "s.sqlite", jobs=2)
        assert points == []
        with SweepStore(tmp_path / "s.sqlite") as store:
            assert store.points(spec) == []
    finally:
        registry.unregister("method", "killed-in-its-process")


def test_the_sweep_command_runs_points_side_by_side_and_refuses_a_scheduler_without_dask(tmp_path, capsys):
    db = str(tmp_path / "s.sqlite")
    argv = ["sweep", "--from", "0.7", "--to", "0.72", "--step", "0.02", "--settle", "4", "--periods", "2",
            "--direction", "up", "--no-continuation", "--jobs", "2", "--method", "scipy-dop853", "--db", db]
    assert cli.main(argv) == 0
    assert "up-sweep Omega 0.7 → 0.72 step 0.02 (each point from rest): 2 points, 2 ok" in capsys.readouterr().out
    assert cli.main([*argv, "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "needs --executor dask" in capsys.readouterr().err
    assert cli.main([*argv[:-2], "--jobs", "0", "--db", db]) == 2


class _FailingExecutor(_LosingExecutor):
    """Runs calls here, but one (spec direction, index) fails in the executor itself (not in the method)."""

    def submit(self, fn, /, *args, **kwargs):
        spec, index = args[0], args[1]
        if (spec.direction, index) == self.lose:
            future = concurrent.futures.Future()
            future.set_exception(RuntimeError("the scheduler broke"))
            return future
        return super().submit(fn, *args, **kwargs)


def test_an_executor_failure_stops_its_sweep_without_storing_a_point(tmp_path):
    from gear_harness.studies.sweep import SweepStore, run_sweeps

    specs = _sweep_specs()[:2]
    db = tmp_path / "s.sqlite"
    with pytest.warns(UserWarning, match=r"stopped after 1 of 3 points \(point 1: the executor failed: RuntimeError"):
        up, down = run_sweeps(specs, db=db, jobs=2, executor=_FailingExecutor("up", 1))
    assert [p.index for p in up] == [0] and len(down) == 3
    with SweepStore(db) as store:
        assert [p.index for p in store.points(specs[0])] == [0]


def test_a_point_that_hangs_is_a_stored_timeout_that_a_rerun_keeps(tmp_path):
    """A hung point is killed at the hard limit and stored as *timeout*, with the fingerprint a solved point
    would have: a rerun keeps it (and the point continued after it) instead of hanging on it again."""
    from gear_harness import registry
    from gear_harness.core import Capabilities, Method
    from gear_harness.studies.sweep import SweepSpec, current_fingerprint, run_sweeps

    class Hangs(Method):
        name = "hangs-in-its-process"
        capabilities = Capabilities(adaptive=True)

        def solve(self, problem, request):
            time.sleep(60)

    registry.register_method(Hangs())
    try:
        spec = SweepSpec(0.7, 0.72, 0.02, fixed={"backlash": "exact"}, settle_periods=4, measured_periods=2,
                         method="hangs-in-its-process")
        db = tmp_path / "s.sqlite"
        (points,) = run_sweeps([spec], db=db, jobs=2, hard_limit=1.0)
        assert [p.status for p in points] == ["timeout", "timeout"]
        assert all(p.fingerprint and p.fingerprint == current_fingerprint(spec, p) for p in points)
        assert not points[1].continued  # the point after a failed one starts from the problem's own state
        again = []
        run_sweeps([spec], db=db, jobs=2, hard_limit=1.0, on_point=lambda s, p: again.append(p))
        assert again == []
    finally:
        registry.unregister("method", "hangs-in-its-process")


def test_the_workers_import_what_a_cell_imports_before_their_first_cell(tmp_path, dask):
    """Each Dask worker runs :func:`gear_harness.executors.warm_worker` before the call it is given, so that the
    cells' forked children inherit the registry's methods and problems instead of importing them each."""
    from gear_harness import executors

    def state():
        import sys

        from gear_harness import executors as worker_executors

        return worker_executors._WARM, "gear_harness.methods.cvode" in sys.modules

    run_matrix(MATRIX, db=tmp_path / "warm.sqlite", options=OPTIONS, jobs=2, executor=dask, progress=False)
    assert set(dask.client.run(state).values()) == {(True, True)}
    assert executors._on_worker(pow, 2, 5) == 32  # the call itself, after the warm-up

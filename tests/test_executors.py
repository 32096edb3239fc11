"""Issue 11, section 3: the cells on Dask distributed through the runner's executor seam.

The same deterministic matrix gives the same rows serially, on the local pool and on a ``LocalCluster``; every row
carries its host; a worker killed mid-run loses only its running cell, whose row says *interrupted*, and a rerun
completes it; the command line's ``--executor``/``--scheduler`` refuse bad combinations. The tests that need
dask.distributed are skipped without it, except in CI (CI=true), where they fail: scripts/bootstrap.sh installs
the extra.
"""

from __future__ import annotations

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

from gear_harness import cli, runner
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
    # two fast cells, then two slow ones (a few seconds each) running on both workers when one worker is killed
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
    first = run_matrix(matrix, db=db, options=OPTIONS, jobs=2, executor=dask, progress=False,
                       on_progress=lambda done, total: done >= 2 and fast_done.set())
    killer.join(5)
    assert killed, "no worker was killed"
    statuses = dict(zip(first["setting"], first["status"]))
    assert statuses["h=0.01"] == statuses["h=0.005"] == "ok"  # finished before: stored
    assert sorted(statuses[s] for s in ("h=1e-05", "h=1.2e-05")) == ["interrupted", "ok"], statuses
    lost = first[first["status"] == "interrupted"].iloc[0]
    assert "worker" in lost["message"] and "resumed run" in lost["message"]

    dask.client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker
    second = run_matrix(matrix, db=db, options=OPTIONS, jobs=2, executor=dask, progress=False)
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
    from gear_harness import reproduce

    seen = []

    def run_study(study, **kw):
        seen.append(runner._EXECUTOR.get())  # what every stage's run_matrix dispatches on
        return {}

    with unittest.mock.patch.object(reproduce, "run_study", run_study), \
            unittest.mock.patch.object(reproduce, "write_study_report", lambda study, db=None: "report.md"):
        code, err = _cli(["reproduce", "--executor", "dask", "--jobs", "2"])
    assert code == 0, err
    assert len(seen) == 1 and type(seen[0]).__name__ == "DaskExecutor" and seen[0].client is None
    assert runner._EXECUTOR.get() is None  # and only within the command

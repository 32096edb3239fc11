"""Two runs on one database at once: each cell is run by one of them, never by both (issue 8, item 11)."""

import json
import os
import sqlite3
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import os, sys, time
    import numpy as np
    from scipy.integrate import solve_ivp
    from gear_harness.core import Capabilities, Counters, Method, Solution, Status
    from gear_harness.registry import register_method
    from gear_harness.runner import Matrix, RunOptions, run_matrix

    class Logged(Method):
        '''Solves with RK45 after a pause, and logs each cell it runs.'''
        name = "logged"
        description = "logs its cells (tests)"
        capabilities = Capabilities(adaptive=True)

        def solve(self, problem, request):
            if request.t_eval is not None:  # the accuracy run: once per cell (timing runs have no grid)
                time.sleep(0.3)
                with open(os.environ["LOG"], "a") as log:
                    log.write(f"{os.getppid()} {request.rtol!r}\\n")
            sol = solve_ivp(problem.rhs, (problem.t0, problem.t_end), problem.y0, rtol=request.rtol,
                            atol=request.atol, t_eval=request.t_eval)
            return Solution(status=Status.OK, t_final=problem.t_end, y_final=sol.y[:, -1].copy(),
                            y_eval=None if request.t_eval is None else sol.y.T.copy(),
                            counters=Counters(nsteps=int(sol.t.size)))

    register_method(Logged())
    rtols = tuple(10.0 ** -k for k in range(3, 11))
    run_matrix(Matrix(problems=["dahlquist"], methods=["logged"], rtols=rtols), db=sys.argv[1],
               options=RunOptions(repeats=1, time_budget=0.05, time_limit=20), progress=False)
    """
)


@pytest.mark.timeout(120)
def test_two_runs_on_one_database_run_each_cell_once(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    log = tmp_path / "cells.log"
    db = tmp_path / "results.sqlite"
    env = {**os.environ, "LOG": str(log)}
    runs = [subprocess.Popen([sys.executable, str(script), str(db)], env=env, stderr=subprocess.PIPE, text=True)
            for _ in range(2)]
    errors = [run.communicate(timeout=110)[1] for run in runs]
    assert [run.returncode for run in runs] == [0, 0], errors
    ran = log.read_text().split("\n")[:-1]
    rtols = [line.split()[1] for line in ran]
    assert sorted(rtols) == sorted(set(rtols)), f"a cell ran twice: {ran}"
    assert len(rtols) == 8
    owners = {line.split()[0] for line in ran}
    assert len(owners) == 2, "both runs should have shared the work"
    with sqlite3.connect(db) as conn:
        statuses = [json.loads(r)["status"] for (r,) in conn.execute("SELECT row FROM results")]
        claims = conn.execute("SELECT COUNT(*) FROM claims").fetchone()[0]
    assert statuses == ["ok"] * 8
    assert claims == 0, "a finished run leaves no claim behind"


@pytest.mark.timeout(120)
def test_a_claim_whose_owner_died_is_taken_over(tmp_path):
    from gear_harness.runner import Matrix, RunOptions, run_matrix
    from gear_harness.store import Store

    db = tmp_path / "results.sqlite"
    matrix = Matrix(problems=["dahlquist"], methods=["scipy-rk45"], rtols=(1e-4, 1e-6))
    with Store(db) as store:
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        run_id = store.start_run({})
        for cell in matrix.cells():
            # a claim taken by a run whose process is gone (its pid is not running)
            store.conn.execute("INSERT INTO claims (key, run_id, pid, host) VALUES (?, ?, ?, ?)",
                               (cell.key, run_id, dead.pid, os.uname().nodename))
    frame = run_matrix(matrix, db=db, options=RunOptions(repeats=1, time_budget=0.05), progress=False)
    assert list(frame["status"]) == ["ok", "ok"]
    assert sorted(frame.attrs["ran"]) == sorted(c.key for c in matrix.cells()) and frame.attrs["held"] == []
    with Store(db) as store:
        assert store.running().empty  # the dead run's claims were taken over, then released

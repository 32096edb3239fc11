"""Interleaved timing rounds and BLAS pools at one thread in the timed solves (issue 18, items 3 and 4).

The test methods log each solve to a file (a cell's rounds run in forked children, which share nothing else with
the test): the process, the cell (its rtol), whether it is the accuracy run (with a grid) or a timing run, the
threads the BLAS pools had inside the solve and ``OMP_NUM_THREADS`` there.
"""

import json
import os
import signal
import socket
import statistics
from concurrent.futures import Executor, ThreadPoolExecutor
from itertools import groupby

import numpy as np
import pandas as pd
import pytest

from gear_harness.cell import run_round_isolated
from gear_harness.core import Capabilities, Method, Solution, Status
from gear_harness.registry import get_method, register_method, unregister
from gear_harness.runner import Matrix, RunOptions, run_matrix
from gear_harness.store import Store
from gear_harness.studies import reproduce
from gear_harness.timing import TimingRound, add_round, pool_threads, round_share

RTOLS = (1e-3, 1e-4)
#: 3 rounds of 1 timing run each
OPTIONS = RunOptions(repeats=3, time_budget=0.05, time_limit=20.0, rounds=3)


class Probe(Method):
    """Solves with RK45 after a small linear solve through NumPy's BLAS, and logs the solve. ``how`` is what it
    does in a later round's process (one whose first solve has no grid: round 1 begins with the accuracy run):
    ``"solve"``, ``"fail"``, ``"crash"``, or ``"kill"`` (SIGKILL itself, as a kill from outside would, while the
    file ``<log>.kill`` exists)."""

    capabilities = Capabilities(adaptive=True)
    description = "logs its solves (tests)"

    def __init__(self, name, log, how="solve"):
        self.name, self.log, self.how = name, str(log), how
        self._pid, self._later = None, False

    def solve(self, problem, request):
        np.linalg.solve(2.0 * np.eye(64), np.ones(64))
        kind = "accuracy" if request.t_eval is not None else "timing"
        with open(self.log, "a") as log:
            log.write(f"{os.getpid()} {request.rtol!r} {kind} {pool_threads()} {os.environ.get('OMP_NUM_THREADS')}\n")
        if self._pid != os.getpid():  # the first solve of this process
            self._pid, self._later = os.getpid(), kind == "timing"
        if self._later and self.how == "fail":
            return Solution.failure(Status.FAILED, "deliberate failure in a later round")
        if self._later and self.how == "crash":
            os._exit(3)
        if self._later and self.how == "kill" and os.path.exists(self.log + ".kill"):
            os.kill(os.getpid(), signal.SIGKILL)
        return get_method("scipy-rk45").solve(problem, request)


def solves(log):
    """The logged solves: ``(pid, rtol, kind, pool threads, OMP_NUM_THREADS)``."""
    return [line.split() for line in log.read_text().splitlines()]


@pytest.fixture
def probe(tmp_path):
    made = []

    def make(how="solve"):
        method = Probe(f"probe-{how}", tmp_path / f"{how}.log", how)
        register_method(method, replace=True)
        made.append(method.name)
        return method

    yield make
    for name in made:
        unregister("method", name)


def run(method, db, options=OPTIONS, **kwargs):
    return run_matrix(Matrix(["dahlquist"], [method.name], rtols=RTOLS), db=db, options=options, progress=False,
                      **kwargs)


def samples(row):
    return json.loads(row["wall_samples"])


def test_three_rounds_time_every_cell_once_each_round_in_the_cells_order(probe, db, tmp_path):
    method = probe()
    frame = run(method, db)
    assert (frame["status"] == "ok").all() and (frame["rounds"] == 3).all() and (frame["rounds_planned"] == 3).all()
    for _, row in frame.iterrows():
        walls = samples(row)
        assert len(walls) == row["repeats"] == 3 and len(json.loads(row["cpu_samples"])) == 3
        assert row["wall_median"] == statistics.median(walls) and row["wall_min"] == min(walls)
        assert row["wall_iqr"] == pytest.approx(np.percentile(walls, 75) - np.percentile(walls, 25))
    timing = [s for s in solves(tmp_path / "solve.log") if s[2] == "timing"]
    # one group of timing solves (warm-up and timed runs) per cell and round, each in a process of its own
    groups = [(rtol, pid) for (pid, rtol), _ in groupby(timing, key=lambda s: (s[0], s[1]))]
    assert [float(rtol) for rtol, _ in groups] == list(RTOLS) * 3, "not round-robin: A B A B A B"
    assert len({pid for _, pid in groups}) == 3 * len(RTOLS)


class Recording(Executor):
    """A thread pool that records what is submitted to it: (rtol, round) of each cell round."""

    def __init__(self, jobs):
        self.pool, self.submitted = ThreadPoolExecutor(max_workers=jobs), []

    def submit(self, fn, /, *args, **kwargs):
        cell = args[0]
        self.submitted.append((cell.setting.rtol, args[3] if fn is run_round_isolated else 1))
        return self.pool.submit(fn, *args, **kwargs)

    def shutdown(self, wait=True, *, cancel_futures=False):
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def test_with_two_jobs_the_rounds_are_still_dispatched_round_robin(probe, db):
    executor = Recording(jobs=2)
    try:
        frame = run(probe(), db, jobs=2, executor=executor)
    finally:
        executor.shutdown()
    assert executor.submitted == [(rtol, number) for number in (1, 2, 3) for rtol in RTOLS]
    assert (frame["rounds"] == 3).all()


@pytest.mark.parametrize("how, words", [("fail", "deliberate failure in a later round"),
                                        ("crash", "exit code 3")])
def test_a_later_round_that_fails_keeps_the_row_with_a_timing_message(probe, db, how, words):
    method = probe(how)
    frame = run(method, db)
    assert (frame["status"] == "ok").all() and (frame["rounds"] == 1).all()
    for _, row in frame.iterrows():
        assert len(samples(row)) == row["repeats"] == 1 and row["wall_median"] == samples(row)[0]
        assert "timing round 2 of 3" in row["timing_message"] and words in row["timing_message"]
    assert run(method, db).attrs["ran"] == []  # a round that failed is not tried again


def no_timing_message(frame):
    return frame.get("timing_message", pd.Series(dtype=object)).isna().all()


def test_an_interrupted_later_round_is_run_on_resume_without_timing_round_one_again(probe, db, tmp_path):
    method = probe("kill")
    log = tmp_path / "kill.log"
    (tmp_path / "kill.log.kill").touch()
    first = run(method, db).set_index("key")
    # round 1 of every cell is stored; their round 2 was killed from outside, so nothing more was added
    assert (first["status"] == "ok").all() and (first["rounds"] == 1).all() and no_timing_message(first)
    (tmp_path / "kill.log.kill").unlink()
    before = len(solves(log))
    resumed = run(method, db).set_index("key")
    assert sorted(resumed.attrs["ran"]) == sorted(first.index) and resumed.attrs["skipped"] == []
    assert (resumed["rounds"] == 3).all() and no_timing_message(resumed)
    for key, row in resumed.iterrows():
        assert samples(row)[:1] == samples(first.loc[key]) and len(samples(row)) == 3
        assert row["wall_accuracy"] == first.loc[key, "wall_accuracy"]  # round 1 (and its accuracy run) kept
    assert {s[2] for s in solves(log)[before:]} == {"timing"}, "the resumed run ran an accuracy solve again"
    assert run(method, db).attrs["ran"] == []  # every round done: nothing more to run


def test_a_stale_row_with_rounds_left_is_run_again_from_round_one(probe, db, tmp_path):
    method = probe("kill")
    log = tmp_path / "kill.log"
    (tmp_path / "kill.log.kill").touch()
    first = run(method, db).set_index("key")
    (tmp_path / "kill.log.kill").unlink()
    method.version = "2"  # its definition changed: the stored samples are stale
    before = len(solves(log))
    rerun = run(method, db).set_index("key")
    assert (rerun["rounds"] == 3).all() and (rerun["run_id"] != first["run_id"]).all()
    assert [s[2] for s in solves(log)[before:]].count("accuracy") == len(RTOLS)  # every cell from round 1


def test_blas_pools_are_at_one_thread_in_every_solve_and_the_row_says_so(probe, db, tmp_path):
    frame = run(probe(), db)
    logged = solves(tmp_path / "solve.log")
    assert {(threads, omp) for *_, threads, omp in logged} == {("1", "1")}
    assert (frame["blas_threads"] == 1).all() and (frame["thread_limit"] == 1).all()


def test_with_no_thread_limit_the_pools_are_left_alone_and_the_row_says_so(probe, db, tmp_path, monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    options = RunOptions(repeats=1, time_budget=0.05, thread_limit=None)
    frame = run(probe(), db, options=options)
    seen = {int(threads) for *_, threads, _ in solves(tmp_path / "solve.log")}
    assert frame["thread_limit"].isna().all() and set(frame["blas_threads"]) == seen == {pool_threads()}


def test_a_run_in_this_process_pins_its_solves_and_restores_the_environment(probe, db, tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    threads = pool_threads()
    frame = run(probe(), db, options=RunOptions(repeats=1, time_budget=0.05, isolate=False, rounds=2))
    assert {(t, omp) for *_, t, omp in solves(tmp_path / "solve.log")} == {("1", "1")}
    assert (frame["rounds"] == 2).all() and (frame["blas_threads"] == 1).all()
    assert os.environ["OMP_NUM_THREADS"] == "7" and pool_threads() == threads


@pytest.mark.parametrize("rounds", [0, 101, True, 2.0, "3"])
def test_rounds_out_of_range_are_refused_naming_the_value_and_what_is_allowed(rounds):
    with pytest.raises(ValueError, match=rf"rounds={rounds!r} is not allowed: .*1 ≤ rounds ≤ 100"):
        RunOptions(rounds=rounds)


@pytest.mark.parametrize("limit", [0, -1, True, 1.5])
def test_a_thread_limit_must_be_a_positive_integer_or_none(limit):
    with pytest.raises(ValueError, match=rf"thread_limit={limit!r} is not allowed: it must be an integer ≥ 1, or None"):
        RunOptions(thread_limit=limit)


def test_the_repeats_and_the_budget_are_shared_over_the_rounds():
    options = RunOptions(repeats=5, time_budget=0.9)
    assert [round_share(options, 3, n) for n in (1, 2, 3)] == [(2, 0.3), (2, 0.3), (1, 0.3)]
    assert [round_share(RunOptions(repeats=1), 3, n)[0] for n in (1, 2, 3)] == [1, 1, 1]  # at least one a round
    assert round_share(options, 1, 1) == (5, 0.9)


def test_a_round_timed_on_another_machine_is_not_mixed_in():
    row = {"status": "ok", "host": socket.gethostname(), "rounds": 1, "rounds_planned": 3, "wall_samples": "[0.5]",
           "cpu_samples": "[0.5]", "blas_threads": 1}
    mixed = add_round(row, TimingRound((0.1,), (0.1,), 1, "elsewhere"), 2)
    assert mixed["wall_samples"] == "[0.5]" and mixed["rounds"] == 1 and "'elsewhere'" in mixed["timing_message"]
    added = add_round(row, TimingRound((0.1, 0.2), (0.1, 0.2), 2, socket.gethostname()), 2)
    assert json.loads(added["wall_samples"]) == [0.5, 0.1, 0.2] and added["wall_median"] == 0.2
    assert added["rounds"] == 2 and added["repeats"] == 3 and added["blas_threads"] == 2


def test_the_study_stages_are_timed_in_three_rounds(db):
    from gear_harness.studies import paper

    assert {stage.options().rounds for stage in paper.STAGES} == {reproduce.STUDY_ROUNDS} == {3}
    assert "shared over 3 rounds" in paper.STAGES[0].settings_text()


def test_rows_stored_before_rounds_are_finished(db):
    """A row of an older harness (no ``rounds``): kept as it is, never timed again."""
    from gear_harness.timing import rounds_left

    assert rounds_left({"status": "ok", "wall_median": 0.1, "repeats": 5}) == 0
    with Store(db) as store:
        assert store.rows([]) == {}


def test_a_later_round_warms_up_unless_the_solve_is_long_and_keeps_no_set_up():
    from gear_harness.timing import later_round_warm_up

    options = RunOptions(time_budget=1.0, rounds=3)
    assert later_round_warm_up({"wall_median": 0.1}, options)
    assert not later_round_warm_up({"wall_median": 0.6}, options)  # a warm-up would double its cost
    assert later_round_warm_up({"wall_median": 0.6, "setup_s": 0.2}, options)  # a per-process compile to pay first

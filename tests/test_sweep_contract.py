"""Sweeps held to the runner's rules (issue 20, items 4, 10, 12 and 14).

4. a cap on the number of points of a sweep, computed from from/to/step before any list is built;
10. every point's solution checked against the method contract, as a cell's is (a breach is a failed point);
12. sweep inputs range-checked as ``run``'s are (rtol, Ω, periods, from/to), one line and exit 2;
14. an incomplete sweep says so, names its missing points, draws no conclusion and exits non-zero; a rerun resumes.
"""

from __future__ import annotations

import dataclasses
import os
import re
import resource
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from gear_harness import cli, registry
from gear_harness.core import Capabilities, Method
from gear_harness.studies import sweep_spec
from gear_harness.studies.sweep import SweepSpec, SweepStore, run_sweeps

#: a sweep whose points take a fraction of a second: two short windows of the exact dead zone
FAST = ["--settle", "4", "--periods", "2", "-P", "backlash=exact", "--method", "scipy-dop853"]
SHORT = {"fixed": {"backlash": "exact"}, "settle_periods": 4, "measured_periods": 2}
CLI_TIMEOUT = 60.0


def _sweep(tmp_path: Path, *args: str) -> list[str]:
    return ["sweep", "--from", "0.7", "--to", "0.72", "--step", "0.02", "--direction", "up", *FAST, *args,
            "--db", str(tmp_path / "s.sqlite")]


def _cli_process(args: list[str], cwd: Path, timeout: float = CLI_TIMEOUT,
                 address_space: int | None = None) -> subprocess.CompletedProcess:
    """``python -m gear_harness <args>`` in ``cwd``, its session killed when it outlives ``timeout``; with
    ``address_space``, the bytes of address space it may take (so that a command that fills memory fails)."""

    def limit() -> None:
        if address_space is not None:
            resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))

    proc = subprocess.Popen([sys.executable, "-m", "gear_harness", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=limit)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"gear-harness {' '.join(args)} ran for more than {timeout:g} s")
    return subprocess.CompletedProcess(args, proc.returncode, out, err)


def _without_progress(err: str) -> str:
    """``err`` without the `k/N points` progress lines of a sweep (gear_harness.cli.studies.PointProgress)."""
    return "".join(line for line in err.splitlines(keepends=True)
                   if not re.match(r"gear-harness: \d+/\d+ points", line))


def _one_error_line(err: str) -> str:
    lines = _without_progress(err).strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gear-harness: error: "), err
    return lines[0]


# -- item 4: a cap on the number of points ---------------------------------------------------------


@pytest.mark.parametrize("step", ["1e-300", "1e-7"])
def test_a_tiny_step_is_refused_at_once_with_the_cap_named(tmp_path, step):
    # refused before the points are listed: seconds and a few hundred MB (without the cap: GB, for minutes)
    result = _cli_process(_sweep(tmp_path, "--from", "0.4", "--to", "1.2", "--step", step), tmp_path,
                          timeout=30.0, address_space=2 << 30)
    assert result.returncode == 2, result.stderr
    line = _one_error_line(result.stderr)
    assert f"step={float(step)!r}" in line and f"at most {sweep_spec.MAX_POINTS} points" in line and "step ≥" in line
    assert not (tmp_path / "s.sqlite").exists()


def test_the_point_count_is_arithmetic_and_an_overflowing_one_is_refused():
    cap = sweep_spec.MAX_POINTS
    assert len(SweepSpec(0.4, 1.2, 0.002).values()) == 401
    assert len(SweepSpec(1.2, 0.4, 0.002, "down").values()) == 401
    for start, stop, step in ((0.4, 1.2, 1e-300), (1e-8, 1e300, 1e-8), (0.4, 0.4 + cap * 1e-3, 1e-3)):
        with pytest.raises(ValueError, match=f"at most {cap} points"):
            SweepSpec(start, stop, step)
    assert len(SweepSpec(0.4, 0.4 + (cap - 1) * 1e-3, 1e-3).values()) == cap


# -- item 12: the inputs range-checked as run's ----------------------------------------------------


@pytest.mark.parametrize(("args", "named", "allowed"), [
    (["--rtol", "5"], "rtol=5.0", "rtol < 1"),
    (["--rtol", "1"], "rtol=1.0", "rtol < 1"),
    (["--rtol", "1e-300"], "rtol=1e-300", "1e-14 ≤ rtol"),
    (["--rtol", "nan"], "rtol=nan", "1e-14 ≤ rtol < 1"),
    (["--from", "-0.72", "--to", "-0.7"], "-0.72", "> 0"),
    (["--from", "0", "--to", "0.02"], "=0.0", "> 0"),
    (["--from", "1e300", "--to", "1e300"], "Omega=1e+300", "Omega ≤ 100"),
    (["--from", "1e300"], "--from 1e+300", "0.05 ≤ Omega ≤ 100"),  # before the points are counted
    (["--from", "1e-300", "--to", "1e-300"], "--from 1e-300", "0.05 ≤ Omega ≤ 100"),
    (["--from", "inf"], "inf", "finite"),
    (["--to", "nan"], "nan", "finite"),
    (["--from", "0.01", "--to", "0.72"], "Omega=0.01", "0.05 ≤ Omega"),
    (["--periods", "1000000000"], "error: problem 'gear-pair': parameter periods=1000000000", "periods ≤ 1000"),
    (["--settle", "100000"], "settle_periods=100000", "settle_periods ≤ 1000"),
    (["--periods", "1"], "periods=1", "--periods ≥ 2"),
    (["--settle", "150", "--periods", "64", "--from", "0.06", "--to", "0.07"], "Omega=0.06", "cycles"),
    (["--step", "nan"], "step=nan", "finite"),
])
def test_bad_sweep_inputs_are_one_line_and_exit_2(tmp_path, capsys, args, named, allowed):
    assert cli.main(_sweep(tmp_path, *args)) == 2
    captured = capsys.readouterr()
    line = _one_error_line(captured.err)
    assert named in line and allowed in line, line
    assert captured.out == "" and not (tmp_path / "s.sqlite").exists()


def test_run_and_sweep_share_the_rtol_rule():
    from gear_harness.validate import check_rtol, check_settings

    for rtol in (5.0, 1.0, 1e-300, float("nan")):
        with pytest.raises(ValueError) as by_run:
            check_settings([rtol], [], None, 1)
        with pytest.raises(ValueError) as by_sweep:
            SweepSpec(0.7, 0.72, 0.02, rtol=rtol)
        with pytest.raises(ValueError) as shared:
            check_rtol(rtol)
        assert str(by_run.value) == str(by_sweep.value) == str(shared.value)
    SweepSpec(0.7, 0.72, 0.02, rtol=1e-14)


def test_a_swept_value_that_rounds_to_zero_is_refused():
    with pytest.raises(ValueError, match="rounds to 0"):
        SweepSpec(1e-300, 1e-300, 1.0, parameter="zeta")
    with pytest.raises(ValueError, match="step=1e-12"):
        SweepSpec(0.5, 0.5 + 1e-10, 1e-12, parameter="zeta")
    assert SweepSpec(0.0, 0.02, 0.01, parameter="zeta").values() == (0.0, 0.01, 0.02)
    with pytest.raises(ValueError, match="start=1e-300 rounds to 0 .*allowed: Omega ≥ 1e-8"):
        SweepSpec(1e-300, 1e-300, 1.0)
    for start, stop in ((-0.72, -0.7), (0.0, 0.02)):
        with pytest.raises(ValueError, match=f"start={start!r} is not allowed: Omega must be > 0"):
            SweepSpec(start, stop, 0.02)


# -- item 10: the method contract ------------------------------------------------------------------


class _Mangled(Method):
    """A method whose solutions are scipy-dop853's with ``y_eval`` changed by :meth:`mangle`."""

    capabilities = Capabilities(adaptive=True)

    def mangle(self, y: np.ndarray):
        raise NotImplementedError

    def solve(self, problem, request):
        solution = registry.get_method("scipy-dop853").solve(problem, request)
        return dataclasses.replace(solution, y_eval=self.mangle(np.asarray(solution.y_eval)))


class ExtraColumn(_Mangled):
    name = "test-sweep-extra-column"
    said = "y_eval has shape (129, 3), expected (129, 2)"

    def mangle(self, y):
        return np.hstack([y, y[:, :1]])


class Complex(_Mangled):
    name = "test-sweep-complex"
    said = "y_eval is complex with imaginary parts up to 1e+03"

    def mangle(self, y):
        return y + 1e3j


class AsList(_Mangled):
    name = "test-sweep-list"
    said = "y_eval is a list, not a NumPy array"

    def mangle(self, y):
        return y.tolist()


class Transposed(_Mangled):
    name = "test-sweep-transposed"
    said = "y_eval has shape (2, 129), expected (129, 2)"

    def mangle(self, y):
        return y.T


class NotASolution(Method):
    name = "test-sweep-not-a-solution"
    said = "solve() returned a dict, not a Solution"
    capabilities = Capabilities(adaptive=True)

    def solve(self, problem, request):
        return {"y": 1}


BREAKING = (ExtraColumn, Complex, AsList, Transposed, NotASolution)


@pytest.fixture
def breaking_methods():
    for cls in BREAKING:
        registry.register_method(cls())
    yield [cls.name for cls in BREAKING]
    for cls in BREAKING:
        registry.unregister("method", cls.name)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_point_that_breaks_the_method_contract_is_a_failed_point(tmp_path, breaking_methods, jobs):
    specs = [SweepSpec(0.7, 0.72, 0.02, method=cls.name, **SHORT) for cls in BREAKING]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning, no "stopped after" warning
        results = run_sweeps(specs, db=tmp_path / "s.sqlite", jobs=jobs)
    for cls, points in zip(BREAKING, results, strict=True):
        assert [p.index for p in points] == [0, 1], cls.name
        for point in points:
            assert point.status == "failed" and f"{cls.name} broke its contract: {cls.said}" in point.message, point
            assert not point.continued and point.end_state is None


def test_the_sweep_command_reports_contract_breaches_as_failed_points(tmp_path, capsys, breaking_methods):
    for cls in BREAKING:
        argv = _sweep(tmp_path)
        argv[argv.index("scipy-dop853")] = cls.name
        assert cli.main(argv) == cli.EXIT_FAILED, cls.name  # points not solved: exit 1, the first one's reason
        captured = capsys.readouterr()
        line = _one_error_line(captured.err)
        assert "2 of 2 points not solved" in line and f"{cls.name} broke its contract: {cls.said}" in line, line
        assert "2 points, 0 ok" in captured.out, captured
        # the message, not only a count: what a run's failed cell says
        assert f"  not solved: 2 failed (Omega 0.7, 0.72): {cls.name} broke its contract: {cls.said}" in captured.out
    with SweepStore(tmp_path / "s.sqlite") as store:
        spec = SweepSpec(0.7, 0.72, 0.02, method=Transposed.name, **SHORT)
        assert all("y_eval has shape (2, 129)" in p.message for p in store.points(spec))


class Overflowing(_Mangled):
    """Finite states, so large that the window's RMS overflows: no contract breach, but no response either."""

    name = "test-sweep-overflowing"

    def mangle(self, y):
        return y * 1e306  # the squares of the RMS overflow


def test_a_response_that_overflows_is_a_diverged_point_without_a_raw_warning(tmp_path):
    registry.register_method(Overflowing())
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no RuntimeWarning: overflow encountered in reduce
            (points,) = run_sweeps([SweepSpec(0.7, 0.72, 0.02, method=Overflowing.name, **SHORT)])
    finally:
        registry.unregister("method", Overflowing.name)
    assert [p.status for p in points] == ["diverged", "diverged"], points
    assert all("the response overflows" in p.message and p.end_state is None for p in points)


def test_failure_text_groups_the_points_not_solved_by_status_and_message():
    from gear_harness.studies.dynamics import failure_text
    from gear_harness.studies.sweep_spec import SweepPoint

    def point(index, status, message=""):
        return SweepPoint(index=index, value=0.7 + index / 100, status=status, message=message,
                          start_state=(0.0, 0.0), continued=False, amplitude=1.0 if status == "ok" else float("nan"))

    points = [point(0, "ok"), point(1, "failed", "m broke its contract: y_eval is a list"), point(2, "ok"),
              point(3, "failed", "m broke its contract: y_eval is a list"), point(4, "timeout", "x" * 400),
              *(point(5 + i, "invalid", f"Omega={i}") for i in range(3))]
    text = failure_text(points)
    assert text.startswith("2 failed (Omega 0.71, 0.73): m broke its contract: y_eval is a list; 1 timeout (Omega "
                           "0.74): " + "x" * 300 + " …; 1 invalid (Omega 0.75): Omega=0; and 2 more kinds"), text
    assert failure_text(points[:1]) == ""


# -- item 14: an incomplete sweep ------------------------------------------------------------------


class KilledOnce(Method):
    """scipy-dop853, except that a continued point at Ω = 0.74 kills its own process while the file named by
    ``TEST_SWEEP_KILL`` exists; every solve's Ω is appended to the file named by ``TEST_SWEEP_LOG``."""

    name = "test-sweep-killed-once"
    capabilities = Capabilities(adaptive=True)

    def solve(self, problem, request):
        omega = float(problem.params["Omega"])
        with open(os.environ["TEST_SWEEP_LOG"], "a") as log:
            log.write(f"{omega:g} {float(problem.y0[0]) != 0.0}\n")
        if omega == 0.74 and float(problem.y0[0]) != 0.0 and os.path.exists(os.environ["TEST_SWEEP_KILL"]):
            os.kill(os.getpid(), signal.SIGKILL)
        return registry.get_method("scipy-dop853").solve(problem, request)


def test_an_incomplete_sweep_says_so_draws_no_conclusion_and_a_rerun_resumes(tmp_path, capsys, monkeypatch):
    log, kill = tmp_path / "solves.log", tmp_path / "kill"
    monkeypatch.setenv("TEST_SWEEP_LOG", str(log))
    monkeypatch.setenv("TEST_SWEEP_KILL", str(kill))
    kill.touch()
    registry.register_method(KilledOnce())
    try:
        argv = ["sweep", "--from", "0.7", "--to", "0.74", "--step", "0.02", "--direction", "both", *FAST,
                "--method", KilledOnce.name, "--jobs", "2", "--db", str(tmp_path / "s.sqlite")]
        assert cli.main(argv) == 1
        captured = capsys.readouterr()
        line = _one_error_line(captured.err)
        assert "incomplete" in line and "2 of 3 points" in line and "point 2" in line and "0.74" in line, line
        assert "run the same command again" in line
        assert "branches" not in captured.out and "hysteresis" not in captured.out, captured.out
        assert "up-sweep Omega 0.7 → 0.74 step 0.02: 2 of 3 points (incomplete)" in captured.out, captured.out
        kill.unlink()
        log.write_text("")
        assert cli.main(argv) == 0
        captured = capsys.readouterr()
        assert log.read_text().split() == ["0.74", "True"]  # only the missing point is solved again
        assert "3 points, 3 ok" in captured.out and _without_progress(captured.err) == ""
        assert "branches" in captured.out
    finally:
        registry.unregister("method", KilledOnce.name)


def test_run_sweeps_names_the_missing_points_of_an_unfinished_sweep(tmp_path, monkeypatch):
    from gear_harness.studies.sweep import Unfinished

    monkeypatch.setenv("TEST_SWEEP_LOG", str(tmp_path / "solves.log"))
    monkeypatch.setenv("TEST_SWEEP_KILL", str(tmp_path / "kill"))
    (tmp_path / "kill").touch()
    registry.register_method(KilledOnce())
    try:
        spec = SweepSpec(0.7, 0.74, 0.02, method=KilledOnce.name, **SHORT)
        seen: list[Unfinished] = []
        (points,) = run_sweeps([spec], db=tmp_path / "s.sqlite", jobs=2, on_unfinished=seen.append)
        assert [p.index for p in points] == [0, 1]
        (unfinished,) = seen
        assert unfinished.spec == spec and unfinished.missing == (2,) and unfinished.total == 3
        assert "killed by SIGKILL" in unfinished.reason and "Omega 0.74" in unfinished.describe()
        with pytest.warns(UserWarning, match=r"stopped after 2 of 3 points .*missing: point 2 \(Omega 0.74\)"):
            run_sweeps([spec], db=tmp_path / "s.sqlite", jobs=2)
    finally:
        registry.unregister("method", KilledOnce.name)


def test_the_dynamics_command_writes_no_report_from_an_unfinished_sweep(tmp_path, capsys, monkeypatch):
    from gear_harness.studies import dynamics
    from gear_harness.studies.sweep import Unfinished

    def stopping(specs, *, db, on_point, jobs, executor, on_unfinished):
        on_unfinished(Unfinished(specs[0], "point 3 lost: the worker running the point was lost", (3, 4),
                                 len(specs[0].values())))
        return [[] for _ in specs]

    monkeypatch.setattr(dynamics, "run_sweeps", stopping)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["dynamics", "--db", str(tmp_path / "s.sqlite")]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert "incomplete" in line and "missing: points 3–4 (Omega 0.43 … 0.44)" in line and "no report" in line, line
    assert not (tmp_path / "results").exists()

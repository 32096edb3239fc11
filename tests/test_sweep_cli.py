"""Sweeps as first-class citizens of the command line (issue 22): progress like `run` (a bar on a terminal,
`k/N points` lines otherwise), a fixed-step method swept with its --h, a sweep whose points fail says why and exits
1, and the points exported (CSV, JSON, Parquet) and loaded from Python (gear_harness.load_sweep_points)."""

from __future__ import annotations

import json
import sys

import pandas as pd
import pytest

import gear_harness
from gear_harness import cli
from gear_harness.cli import studies as cli_studies
from gear_harness.sqlite_file import StoreError
from gear_harness.studies import sweep
from gear_harness.studies.sweep import SweepSpec, run_sweeps, sweep_progress
from gear_harness.studies.sweep_store import POINT_FIELDS, SPEC_COLUMNS

#: three short points (Ω 0.6, 0.62, 0.64; 5 settling and 4 measured periods each)
SWEEP = ["sweep", "--from", "0.6", "--to", "0.64", "--step", "0.02", "--settle", "5", "--periods", "4",
         "--direction", "up"]
RK4 = ["--method", "rk4", "--h", "0.1"]
SPEC = SweepSpec(0.6, 0.64, 0.02, settle_periods=5, measured_periods=4, method="rk4", h=0.1)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A sweep store holding two sweeps of three points: rk4 h 0.1 (solved) and rk4 h 5 (diverged)."""
    db = tmp_path_factory.mktemp("swept") / "sweeps.sqlite"
    assert cli.main([*SWEEP, *RK4, "--db", str(db)]) == 0
    assert cli.main([*SWEEP, "--method", "rk4", "--h", "5", "--db", str(db)]) == cli.EXIT_FAILED
    return db


# -- progress --------------------------------------------------------------------------------------------


def test_a_sweep_prints_k_of_n_points_lines_without_a_terminal(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert cli.main([*SWEEP, *RK4, "--db", str(tmp_path / "s.sqlite")]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if " points" in line]
    assert [line.split(",")[0] for line in lines] == [f"gear-harness: {k}/3 points" for k in range(4)], err
    assert all(line.endswith("s elapsed") for line in lines)
    assert cli.main([*SWEEP, *RK4, "--db", str(tmp_path / "s.sqlite")]) == 0  # all stored: nothing to show
    assert "points," not in capsys.readouterr().err


def test_progress_lines_come_every_tenth_of_the_points_and_count_those_not_solved(capsys):
    progress = cli_studies.PointProgress(tty=False)
    bad = sweep.SweepPoint(index=0, value=0.6, status="failed")
    for done in range(51):
        if done == 7:
            progress.point(SPEC, bad)
        progress(done, 50)
    lines = capsys.readouterr().err.splitlines()
    assert [line.split(",")[0].split()[1] for line in lines] == [f"{k}/50" for k in range(0, 51, 5)]
    assert "1 not solved" in lines[-1] and "not solved" not in lines[1]


def test_runs_in_a_row_add_up(capsys):
    progress = cli_studies.PointProgress(tty=False)
    for total in (2, 0, 3):  # a study calling run_sweeps three times, the second with every point stored
        for done in range(total + 1):
            progress(done, total)
    counts = [line.split(",")[0].split()[1] for line in capsys.readouterr().err.splitlines()]
    assert counts == ["0/2", "1/2", "2/2", "2/5", "3/5", "4/5", "5/5"]


def test_a_terminal_gets_a_bar(capsys):
    progress = cli_studies.PointProgress(tty=True)
    for done in range(4):
        progress(done, 3)
    progress.close()
    err = capsys.readouterr().err
    assert "3/3" in err and "point" in err and "gear-harness:" not in err


def test_run_sweeps_reports_progress_to_its_callback_or_to_an_enclosing_block(tmp_path):
    calls = []
    run_sweeps([SPEC], db=tmp_path / "s.sqlite", on_progress=lambda done, total: calls.append((done, total)))
    assert calls == [(0, 3), (1, 3), (2, 3), (3, 3)]
    calls.clear()
    with sweep_progress(lambda done, total: calls.append((done, total))):
        sweep.run_sweep(SPEC, db=tmp_path / "s.sqlite")  # every point stored: none to solve
        assert calls == [(0, 0)]
        sweep.run_sweep(SPEC, db=tmp_path / "s.sqlite", on_progress=None)
    assert calls == [(0, 0)] * 2


def test_dynamics_shows_the_progress_of_its_sweeps(tmp_path, capsys, monkeypatch):
    from gear_harness.studies import dynamics

    def run_dynamics(db, on_point=None, **kwargs):  # the report's sweeps, here one short one
        return {"x": run_sweeps([SPEC], db=db, on_point=on_point)}

    monkeypatch.setattr(dynamics, "run_dynamics", run_dynamics)
    monkeypatch.setattr(dynamics, "write_dynamics_report", lambda db: tmp_path / "report.md")
    assert cli.main(["dynamics", "--db", str(tmp_path / "s.sqlite")]) == 0
    err = capsys.readouterr().err
    assert "gear-harness: 0/3 points" in err and "gear-harness: 3/3 points" in err


# -- fixed-step methods and failures ------------------------------------------------------------------------


def test_a_fixed_step_sweep_is_stored_with_its_h(swept):
    points = gear_harness.load_sweep_points(swept)
    assert sorted(set(points["h"])) == [0.1, 5.0] and set(points["method"]) == {"rk4"}


@pytest.mark.parametrize(("args", "words"), [
    (["--method", "euler"], "euler is a fixed-step method: give its step with --h"),
    (["--method", "scipy-dop853", "--h", "0.1"], "not allowed with --method scipy-dop853"),
])
def test_h_is_required_by_a_fixed_step_method_and_refused_by_an_adaptive_one(tmp_path, capsys, args, words):
    assert cli.main([*SWEEP, *args, "--db", str(tmp_path / "s.sqlite")]) == cli.EXIT_BAD_INPUT
    assert words in capsys.readouterr().err and not (tmp_path / "s.sqlite").exists()


def test_a_sweep_whose_points_fail_says_why_and_exits_1(tmp_path, capsys):
    argv = [*SWEEP, "--direction", "both", "--method", "rk4", "--h", "5", "--db", str(tmp_path / "s.sqlite")]
    assert cli.main(argv) == cli.EXIT_FAILED
    out, err = capsys.readouterr()
    assert "3 points, 0 ok" in out and "not solved: 3 diverged" in out
    assert "do not part" not in out and "not compared" in out  # no conclusion from branches without a point
    error = [line for line in err.splitlines() if line.startswith("gear-harness: error:")]
    assert len(error) == 1, err
    assert ("6 of 6 points not solved; the first, up-sweep Omega 0.6 (rk4 h 5): diverged: non-finite state"
            in error[0])
    assert "RuntimeWarning" not in err  # the overflows on the way to a diverged point are not shown
    assert cli.main(argv) == cli.EXIT_FAILED  # a rerun keeps the points, and says so again
    assert "6 of 6 points not solved" in capsys.readouterr().err


def test_a_sweep_with_one_failed_point_exits_1_naming_it(tmp_path, capsys, monkeypatch):
    solve = sweep.solve_point

    def one_fails(spec, index, value, start):
        if index == 1:
            return sweep.SweepPoint(index=index, value=value, status="failed", message="the method broke")
        return solve(spec, index, value, start)

    monkeypatch.setattr(sweep, "solve_point", one_fails)
    assert cli.main([*SWEEP, *RK4, "--db", str(tmp_path / "s.sqlite")]) == cli.EXIT_FAILED
    out, err = capsys.readouterr()
    assert "3 points, 2 ok" in out
    assert "1 of 3 points not solved; the first, up-sweep Omega 0.62 (rk4 h 0.1): failed: the method broke" in err


# -- export and load ------------------------------------------------------------------------------------------


def test_load_sweep_points_has_the_spec_then_the_point_one_row_per_point(swept):
    points = gear_harness.load_sweep_points(swept)
    assert list(points.columns) == [*SPEC_COLUMNS, *POINT_FIELDS, "sweep_key"]
    assert len(points) == 6 and points["sweep_id"].nunique() == 2
    assert list(points["index"]) == [0, 1, 2] * 2 and list(points["value"]) == [0.6, 0.62, 0.64] * 2
    solved, failed = points[points["h"] == 0.1], points[points["h"] == 5.0]
    assert set(solved["status"]) == {"ok"} and (solved["amplitude"] > 0).all()
    assert set(solved["regime"]) <= {"no impact", "single-sided impact", "double-sided impact"}
    assert set(failed["status"]) == {"diverged"} and failed["message"].str.contains("non-finite").all()
    assert failed["amplitude"].isna().all()
    # the spec's fields a key leaves out are filled in with their defaults
    assert set(points["continuation"]) == {True} and set(points["restart_at_switches"]) == {False}
    assert set(points["parameter"]) == {"Omega"} and set(points["direction"]) == {"up"}
    assert len(gear_harness.load_sweep_points(swept, methods=["rk4"])) == 6
    assert gear_harness.load_sweep_points(swept, methods=["cvode-bdf"]).empty


def test_load_sweep_points_refuses_a_results_database(tmp_path):
    from gear_harness.store import Store

    Store(tmp_path / "results.sqlite").close()
    with pytest.raises(StoreError, match="is a results database, not a sweep store"):
        gear_harness.load_sweep_points(tmp_path / "results.sqlite")
    with pytest.raises(StoreError, match="no sweep store at"):
        gear_harness.load_sweep_points(tmp_path / "none.sqlite")


@pytest.mark.parametrize("fmt", ["csv", "json", "parquet"])
def test_export_of_a_sweep_store_round_trips(swept, tmp_path, capsys, fmt):
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    out = tmp_path / f"points.{fmt}"
    assert cli.main(["export", "--db", str(swept), "--format", fmt, "--out", str(out)]) == 0
    assert f"wrote 6 rows (points of 2 sweeps) to {out}" in capsys.readouterr().out
    table = {"csv": pd.read_csv, "json": pd.read_json, "parquet": pd.read_parquet}[fmt](out)
    expected = gear_harness.load_sweep_points(swept)
    assert list(table.columns) == list(expected.columns)
    for name in ("sweep_id", "method", "status", "message", "index", "regime"):
        assert list(table[name].fillna("")) == list(expected[name].fillna("")), name
    for name in ("value", "h", "amplitude", "rms"):
        assert table[name].tolist() == pytest.approx(expected[name].tolist(), nan_ok=True), name
    if fmt == "json":
        assert len(json.loads(out.read_text())) == 6


def test_export_of_a_sweep_store_filters_and_refuses_an_empty_selection(swept, tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert cli.main(["export", "--db", str(swept), "-m", "cvode-bdf", "--out", str(out)]) == cli.EXIT_FAILED
    assert "no stored points in" in capsys.readouterr().err and not out.exists()


def test_export_of_a_missing_sweeps_sqlite_names_a_sweep_store(tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert cli.main(["export", "--db", str(tmp_path / "sweeps.sqlite"), "--out", str(out)]) == cli.EXIT_BAD_INPUT
    assert "no sweep store at" in capsys.readouterr().err and not out.exists()

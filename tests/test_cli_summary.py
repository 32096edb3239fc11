"""What a run says it did, progress lines without a terminal, help texts with defaults, load() and export."""

import json
import sys

import pandas as pd
import pytest

import gear_harness
from gear_harness import cli
from gear_harness.core import Capabilities, Method
from gear_harness.registry import register_method, unregister
from gear_harness.runner import Matrix, RunOptions, run_matrix

OPTIONS = RunOptions(repeats=1, time_budget=0.05)
FAST = ["--repeats", "1", "--time-budget", "0.05", "--rtol", "1e-4"]


@pytest.fixture
def stored(db):
    """A small real run: dahlquist with scipy-rk45 at rtol 1e-4."""
    return run_matrix(Matrix(["dahlquist"], ["scipy-rk45"], rtols=[1e-4]), db=db, options=OPTIONS, progress=False)


class Missing(Method):
    name = "missing-for-summary"
    capabilities = Capabilities(adaptive=True)
    description = "never available (tests)"

    def availability(self):
        return "libnothing is not installed"

    def solve(self, problem, request):
        raise AssertionError("must not be called")


@pytest.fixture
def missing():
    register_method(Missing(), replace=True)
    yield Missing.name
    unregister("method", Missing.name)


# 1. a run says what it did -------------------------------------------------------------------------


def test_run_matrix_attrs_tell_ran_and_skipped(db, stored):
    assert stored.attrs["ran"] == list(stored["key"]) and stored.attrs["skipped"] == [] and stored.attrs["held"] == []
    again = run_matrix(Matrix(["dahlquist"], ["scipy-rk45"], rtols=[1e-4]), db=db, options=OPTIONS, progress=False)
    assert again.attrs["ran"] == [] and again.attrs["skipped"] == list(stored["key"])


def test_run_matrix_counts_refused_claims_as_held(db, monkeypatch):
    from gear_harness.store import Store

    monkeypatch.setattr(Store, "claim", lambda self, key, run_id, since, **kw: False)
    frame = run_matrix(Matrix(["dahlquist"], ["scipy-rk45"], rtols=[1e-4]), db=db, options=OPTIONS, progress=False)
    assert frame.attrs["ran"] == [] and len(frame.attrs["held"]) == 1


def test_run_prints_stored_and_run_counts(db, capsys):
    args = ["run", "-p", "dahlquist", "-m", "scipy-rk45", *FAST, "--db", db]
    assert cli.main(args) == 0
    assert capsys.readouterr().out.strip() == f"1 cell in {db}: 0 already stored, 1 run (1 ok)"
    assert cli.main(args) == 0
    assert capsys.readouterr().out.strip() == f"1 cell in {db}: 1 already stored, 0 run"


def test_run_where_every_method_is_unavailable_exits_1_with_the_reason(db, missing, capsys):
    code = cli.main(["run", "-p", "dahlquist", "-m", missing, *FAST, "--db", db])
    out = capsys.readouterr()
    assert code == cli.EXIT_FAILED
    assert "1 run (1 unavailable)" in out.out
    assert "every method is unavailable" in out.err and "libnothing is not installed" in out.err


def test_a_run_with_some_unavailable_methods_succeeds(db, missing, capsys):
    assert cli.main(["run", "-p", "dahlquist", "-m", missing, "-m", "scipy-rk45", *FAST, "--db", db]) == 0
    assert "2 run (1 ok, 1 unavailable)" in capsys.readouterr().out


# 2. progress without a terminal ------------------------------------------------------------------


def test_progress_lines_on_stderr_when_it_is_not_a_terminal(db, capsys, monkeypatch):
    monkeypatch.setattr(cli.run, "PROGRESS_INTERVAL", 0.0)  # read by cli.run.progress_lines
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert cli.main(["run", "-p", "dahlquist", "-m", "scipy-rk45", "-m", "scipy-dop853", *FAST, "--db", db]) == 0
    err = capsys.readouterr().err
    assert "1/2 cells," in err and "2/2 cells," in err and "elapsed" in err


def test_no_progress_lines_within_the_interval(db, capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert cli.main(["run", "-p", "dahlquist", "-m", "scipy-rk45", *FAST, "--db", db]) == 0
    assert "cells," not in capsys.readouterr().err


# 3. help texts show defaults ---------------------------------------------------------------------


def test_run_help_shows_the_defaults(capsys):
    assert cli.main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in ("(default 1e-4,1e-6,1e-8,1e-10)", "(default 1e-2,1e-3)", "(default 5)", "(default 2)",
                  "(default 120)", "(default 1, best for timing)", "(default results/harness.sqlite)",
                  "(default: 75% of the machine's memory", "(default: each problem's suggestion)",
                  "(repeatable; default pendulum)", "(repeatable; default: all)"):
        assert words in text, words


@pytest.mark.parametrize("command", ["list", "run", "report", "reproduce", "export"])
def test_every_option_is_explained(command):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    for action in sub._actions:
        assert action.help, (command, action.dest)


# 4. load and export ------------------------------------------------------------------------------


def test_load_reads_the_store_and_filters(db, stored, missing):
    run_matrix(Matrix(["pendulum"], [missing], rtols=[1e-4]), db=db, options=OPTIONS, progress=False)
    everything = gear_harness.load(db)
    assert sorted(everything["problem"]) == ["dahlquist", "pendulum"]
    assert list(gear_harness.load(db, problems=["dahlquist:lam=-2"])["method"]) == ["scipy-rk45"]
    assert list(gear_harness.load(db, methods=[missing])["problem"]) == ["pendulum"]
    assert gear_harness.load(db, problems=["dahlquist"], methods=[missing]).empty


def test_load_of_a_missing_store_is_a_store_error(tmp_path):
    from gear_harness.store import StoreError

    with pytest.raises(StoreError):
        gear_harness.load(tmp_path / "none.sqlite")
    assert not (tmp_path / "none.sqlite").exists()


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_export_round_trip(db, stored, tmp_path, fmt, capsys):
    out = tmp_path / "out" / f"rows.{fmt}"
    assert cli.main(["export", "--format", fmt, "--out", str(out), "--db", db]) == 0
    assert "wrote 1 rows" in capsys.readouterr().out
    back = pd.read_csv(out) if fmt == "csv" else pd.DataFrame(json.loads(out.read_text()))
    assert list(back.columns) == list(stored.columns)
    assert list(back["key"]) == list(stored["key"]) and list(back["status"]) == ["ok"]
    assert back["err_final"].iloc[0] == pytest.approx(stored["err_final"].iloc[0], rel=1e-14)
    assert back["nfev"].iloc[0] == stored["nfev"].iloc[0]
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]


def test_export_filters_and_refuses_an_empty_selection(db, stored, tmp_path, capsys):
    out = tmp_path / "rows.csv"
    assert cli.main(["export", "--out", str(out), "--db", db, "-m", "scipy-dop853"]) == cli.EXIT_FAILED
    assert "nothing written" in capsys.readouterr().err and not out.exists()
    assert cli.main(["export", "--out", str(out), "--db", db, "-p", "dahlquist", "-m", "scipy-rk45"]) == 0


def test_export_refuses_an_unknown_format(db, stored, tmp_path, capsys):
    assert cli.main(["export", "--format", "xlsx", "--out", str(tmp_path / "x"), "--db", db]) == cli.EXIT_BAD_INPUT
    assert "invalid choice: 'xlsx'" in capsys.readouterr().err


def test_export_of_a_missing_store_exits_2(tmp_path, capsys):
    assert cli.main(["export", "--out", str(tmp_path / "x.csv"), "--db", str(tmp_path / "none.sqlite")]) == 2
    assert "no results database at" in capsys.readouterr().err


def test_parquet_without_an_engine_says_to_install_pyarrow(db, stored, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    monkeypatch.setitem(sys.modules, "fastparquet", None)
    out = tmp_path / "rows.parquet"
    assert cli.main(["export", "--format", "parquet", "--out", str(out), "--db", db]) == cli.EXIT_BAD_INPUT
    assert "pip install pyarrow" in capsys.readouterr().err and not out.exists()

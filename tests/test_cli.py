"""The command line: listings, exit codes, messages that name the bad input."""

import json
import subprocess
import sys

import pytest

from gear_harness.cli import main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "gear_harness", *args], capture_output=True, text=True, timeout=120)


def test_list_methods_shows_capabilities_and_availability():
    out = run_cli("list", "methods")
    assert out.returncode == 0
    for name in ("euler", "rk4", "scipy-bdf", "scipy-lsoda", "scipy-radau", "scipy-rk45", "scipy-dop853",
                 "cvode-bdf", "cvode-adams"):
        assert name in out.stdout
    assert "fixed_step, order=4" in out.stdout


def test_list_problems_shows_tags_and_citations():
    out = run_cli("list", "problems")
    assert out.returncode == 0 and "pendulum" in out.stdout and "exact-reference" in out.stdout
    assert "Wang & Wen" in out.stdout


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "-p", "pendulm"], "did you mean pendulum"),
        (["run", "-m", "rk5"], "did you mean rk4"),
        (["run", "--rtol", "0"], "rtol=0.0"),
        (["run", "--rtol", "nan"], "rtol=nan"),
        (["run", "--rtol", "abc"], "rtol='abc' is not a number"),
        (["run", "--h", "-0.1", "-m", "rk4"], "h=-0.1"),
        (["run", "--h", "20", "-m", "rk4"], "longer than the span"),
        (["run", "--repeats", "0"], "repeats=0"),
        (["run", "--rounds", "0"], "rounds=0 is not allowed: it must be an integer with 1 ≤ rounds ≤ 100"),
        (["run", "--rounds", "2.5"], "rounds='2.5' is not an integer"),
        (["run", "-p", "pendulum:rate=fast"], "rate='fast' is not a float"),
        (["run", "-p", "pendulum:colour=red"], "allowed: g, length, rate, t_end"),
        (["report", "--name", "../escape"], "report name '../escape' is not allowed"),
    ],
)
def test_bad_input_exits_2_with_a_message_naming_it(args, words, capsys):
    assert main(args) == 2
    assert words in capsys.readouterr().err


def test_run_and_report_from_the_command_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    db = str(tmp_path / "r.sqlite")
    assert main(["run", "-p", "pendulum", "-m", "rk4", "-m", "scipy-rk45", "--rtol", "1e-6", "--h", "0.01",
                 "--repeats", "1", "--db", db]) == 0
    assert main(["report", "--name", "cli-test", "--db", db]) == 0
    text = (tmp_path / "results" / "cli-test" / "report.md").read_text()
    assert "| rk4 " in text and "| scipy-rk45 " in text and "Provenance" in text


def test_rounds_from_the_command_line_time_each_cell_in_that_many_rounds(db):
    from gear_harness.store import Store

    assert main(["run", "-p", "dahlquist", "-m", "rk4", "--h", "0.1", "--repeats", "4", "--time-budget", "0.05",
                 "--rounds", "2", "--db", db]) == 0
    with Store(db, readonly=True) as store:
        row = store.frame().iloc[0]
    assert row["rounds"] == row["rounds_planned"] == 2 and row["repeats"] == len(json.loads(row["wall_samples"]))


def test_report_of_an_empty_store_is_an_error_not_a_crash(tmp_path, capsys):
    from gear_harness.store import Store

    Store(tmp_path / "empty.sqlite").close()  # a store with no rows yet
    assert main(["report", "--name", "empty", "--db", str(tmp_path / "empty.sqlite")]) == 1
    assert "holds no results" in capsys.readouterr().err


def test_report_of_a_missing_store_is_bad_input_and_creates_nothing(tmp_path, capsys):
    assert main(["report", "--name", "none", "--db", str(tmp_path / "none.sqlite")]) == 2
    assert "no results database at" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_list_problems_fits_100_columns_and_shows_the_suggested_atol():
    import os

    out = subprocess.run([sys.executable, "-m", "gear_harness", "list", "problems"], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "COLUMNS": "100"})
    assert out.returncode == 0
    lines = out.stdout.splitlines()
    assert max(len(line) for line in lines) <= 100
    pendulum = lines.index(next(line for line in lines if line.startswith("pendulum ")))
    assert "suggested atol: atol = 0.01·rtol" in lines[pendulum + 1]  # the pendulum's atol_for: 1e-2 * rtol
    dahlquist = lines.index(next(line for line in lines if line.startswith("dahlquist ")))
    assert "suggested atol: atol = rtol" in lines[dahlquist + 1]


def test_the_atol_rule_of_a_problem():
    from types import SimpleNamespace

    import numpy as np

    from gear_harness.cli.listing import _atol_rule

    def rule(atol_for, **extra):
        return _atol_rule(SimpleNamespace(suggested_atol=atol_for, **extra))

    assert rule(lambda r: r) == "atol = rtol"
    assert rule(lambda r: 1e-3 * r) == "atol = 0.001·rtol"
    assert rule(lambda r: r * np.array([1e-6, 1.0])) == "atol = (1e-6…1)·rtol per component"
    assert rule(lambda r: 1e-12) == "atol(1e-6) = 1e-12"  # not proportional: its value at rtol=1e-6
    assert rule(lambda r: r, atol_rule="atol = rtol × the species' scale") == "atol = rtol × the species' scale"


def test_every_option_has_a_help_that_states_its_default():
    import argparse

    from gear_harness.cli import build_parser

    def parsers(parser):
        yield parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    yield from parsers(sub)

    for parser in parsers(build_parser()):
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            assert action.help, f"{parser.prog} {action.dest} has no help"
            assert "default" in action.help or "required" in action.help, f"{parser.prog} {action.option_strings}"


def test_a_reader_that_stops_early_is_not_an_error():
    """``gear-harness list methods | head -1``: the closed pipe ends the command quietly, with exit 0."""
    proc = subprocess.Popen([sys.executable, "-m", "gear_harness", "list", "methods"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # at once: the child is still importing, so its first write meets a closed pipe
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, stderr
    assert "Error" not in stderr and "Traceback" not in stderr, stderr


def test_reproduce_runs_and_reports_the_built_in_methods_only(monkeypatch, tmp_path):
    """An installed or registered plugin method neither runs in `reproduce` nor enters its report."""
    import pandas as pd

    import gear_harness.cli as cli
    import gear_harness.studies.reproduce as reproduce
    from gear_harness import registry
    from gear_harness.methods.fixed_step import Euler
    from gear_harness.registry import distribution, methods
    from gear_harness.studies import catalog
    from gear_harness.testing import registered

    runs, reports = [], []

    def run_matrix(matrix, **kw):
        runs.append(list(matrix.methods))
        return pd.DataFrame({"status": pd.Series([], dtype=str)})

    monkeypatch.setattr("gear_harness.runner.run_matrix", run_matrix)
    monkeypatch.setattr(reproduce, "write_study_report", lambda study, db=None: reports.append(study.name) or
                        tmp_path / "report.md")
    plugin, installed = Euler(), Euler()
    plugin.name, installed.name = "my-plugin-euler", "installed-euler"
    builtins = sorted(n for n in methods() if (distribution("method", n) or "").startswith("gear-harness "))
    # an installed plugin: its entry point's distribution is another (whose name begins like ours)
    real = registry.distribution
    monkeypatch.setattr(registry, "distribution", lambda kind, name: "gear-harness-example 0.1"
                        if name == "installed-euler" else real(kind, name))
    with registered(plugin), registered(installed):
        assert {"my-plugin-euler", "installed-euler"} <= set(methods())
        assert cli.main(["reproduce", "--db", str(tmp_path / "r.sqlite")]) == 0
    assert {"gear", "cvode-bdf", "rk4", "gear-k", "instantaneous-linear", "gear-k6"} <= set(builtins)
    assert runs[0] == builtins  # the pendulum stage: every built-in method
    assert all(set(r) <= set(builtins) for r in runs)
    assert len(runs) == len(catalog.get_study("wang-wen-2006").stages)
    assert reports == ["wang-wen-2006"]

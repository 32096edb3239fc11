"""The command line answers without guessing (issue 22's CLI items): `list` alone lists both, a misspelt parameter
is named with its likely meaning, a sweep of a fixed-step method takes --h, the top-level help names every
command."""

from __future__ import annotations

import pytest

from gear_harness import cli
from gear_harness.registry import get_problem

SWEEP = ["sweep", "--from", "0.6", "--to", "0.62", "--step", "0.01", "--settle", "5", "--periods", "4",
         "--direction", "up"]


def test_list_alone_lists_methods_then_problems(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert out.index("methods:") < out.index("problems:")
    assert "rk4" in out[:out.index("problems:")] and "pendulum" in out[out.index("problems:"):]


def test_a_misspelt_parameter_is_named_with_the_one_meant():
    with pytest.raises(ValueError, match=r"no parameter Omga \(did you mean Omega\?\); allowed: .*Omega"):
        get_problem("gear-pair", Omga=0.8)
    with pytest.raises(ValueError, match=r"no parameter zzz; allowed"):  # nothing close: no guess
        get_problem("gear-pair", zzz=1)


def test_run_says_which_parameter_was_meant(tmp_path, capsys):
    code = cli.main(["run", "-p", "gear-pair:Omga=0.8", "-m", "rk4", "--h", "0.1", "--db", str(tmp_path / "r.sqlite")])
    assert code == 2 and "did you mean Omega?" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "words"), [
    (["--method", "rk4"], "rk4 is a fixed-step method: give its step with --h"),
    (["--method", "cvode-bdf", "--h", "0.05"], "--h 0.05 is not allowed with --method cvode-bdf"),
    (["--method", "rk4", "--h", "-1"], "--h -1.0 is not allowed"),
])
def test_a_sweep_takes_h_for_fixed_step_methods_only(tmp_path, capsys, args, words):
    assert cli.main([*SWEEP, *args, "--db", str(tmp_path / "s.sqlite")]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "s.sqlite").exists()


def test_a_sweep_of_a_fixed_step_method_solves_with_its_h(tmp_path, capsys):
    assert cli.main([*SWEEP, "--method", "rk4", "--h", "0.05", "--db", str(tmp_path / "s.sqlite")]) == 0
    assert "3 points, 3 ok" in capsys.readouterr().out


def test_the_top_level_help_names_every_command_in_plain_text(capsys):
    try:
        assert cli.main(["--help"]) == 0
    except SystemExit as exc:  # argparse's own exit, when main lets it through
        assert exc.code == 0
    out = capsys.readouterr().out
    first = out.split("\n\n")[1]
    assert "``" not in out
    for command in ("list", "run", "report", "export", "reproduce", "sweep", "dynamics"):
        assert command in first, first

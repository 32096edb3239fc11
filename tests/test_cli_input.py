"""Bad command lines (issue 8, items 7 and 10): each gets exit code 2 and one line on stderr naming the bad value
and what is allowed, and nothing accepted makes every cell fail. The runner and the report are replaced by
recorders: these tests check what the command line accepts and hands on, not the runs."""

import math
import os

import pandas as pd
import pytest

from gear_harness import cli, report, runner
from gear_harness.core import Parameter
from gear_harness.registry import get_problem
from gear_harness.store import StoreError

METHOD = ["-m", "scipy-rk45"]  # an adaptive method: the step axis is not used
FIXED = ["-m", "rk4"]  # a fixed-step one: the steps are checked against the spans


@pytest.fixture
def recorded(monkeypatch, tmp_path):
    """What the command line handed to run_matrix and write_report (the runs are not made)."""
    calls = {"run": [], "report": []}

    def run_matrix(matrix, db=None, options=None, jobs=1, force=False, progress=False, **kw):
        calls["run"].append({"matrix": matrix, "db": db, "options": options, "jobs": jobs})
        return pd.DataFrame({"status": pd.Series([], dtype=str)})

    def write_report(name, db=None, problems=None, methods=None, title=None, **kw):
        calls["report"].append({"name": name, "db": db})
        return tmp_path / "results" / name / "report.md"

    monkeypatch.setattr(runner, "run_matrix", run_matrix)
    monkeypatch.setattr(report, "write_report", write_report)
    monkeypatch.chdir(tmp_path)
    return calls


def refused(capsys, argv, *words):
    """Run ``argv``; assert exit code 2 and one stderr line ``gear-harness: error: …`` holding ``words``."""
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("gear-harness: error: "), err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def accepted(capsys, argv, recorded):
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 0, err
    return recorded["run"][-1]


# ---------------------------------------------------------------------------------------------
# 1. Limits the platform cannot wait for; --memory-limit
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--time-limit", "1.1e6"], ["time_limit=1100000.0", "allowed: time_limit ≤"]),
        (["--time-limit", "1e300"], ["time_limit=1e+300", "allowed: time_limit ≤"]),
        (["--time-budget", "1e300"], ["time_budget=1e+300", "allowed: time_budget <"]),
    ],
)
def test_limits_the_platform_cannot_wait_for_are_refused(capsys, recorded, argv, words):
    refused(capsys, ["run", *METHOD, *argv], *words)
    assert not recorded["run"]


def test_a_time_limit_every_solve_would_exceed_is_refused(capsys, recorded):
    refused(capsys, ["run", *METHOD, "--time-limit", "1e-300"], "time-limit=1e-300", "allowed: time-limit ≥ 0.001")
    refused(capsys, ["run", *METHOD, "--time-limit", "0"], "time_limit=0.0", "must be a finite number > 0")


@pytest.mark.parametrize("bad, named", [("0.5", "memory-limit=0.5 "), ("-1", "memory-limit=-1.0 "),
                                        ("nan", "memory-limit=nan "), ("inf", "memory-limit=inf "),
                                        ("1e300", "memory-limit=1e+300 "), ("2**30", "memory-limit='2**30'"),
                                        ("abc", "memory-limit='abc'"), ("١", "memory-limit='١'")])
def test_memory_limit_must_be_0_or_at_least_one_gib(capsys, recorded, bad, named):
    refused(capsys, ["run", *METHOD, "--memory-limit", bad], named)
    assert not recorded["run"]


@pytest.mark.parametrize(("given", "expected"), [([], None), (["--memory-limit", "0"], 0),
                                                 (["--memory-limit", "2"], 2 * 2**30),
                                                 (["--memory-limit", "1.5"], 3 * 2**29)])
def test_memory_limit_is_passed_to_the_run_options_in_bytes(capsys, recorded, given, expected):
    call = accepted(capsys, ["run", *METHOD, "--rtol", "1e-6", *given], recorded)
    assert isinstance(call["options"], runner.RunOptions) and call["options"].memory_limit == expected


def test_memory_limit_message_says_what_is_allowed(capsys, recorded):
    refused(capsys, ["run", *METHOD, "--memory-limit", "0.5"], "0 (no limit)", "1 ≤ memory-limit ≤")


# ---------------------------------------------------------------------------------------------
# 2. Numbers: ASCII literals only
# ---------------------------------------------------------------------------------------------

#: what float() and int() take that is not an ASCII decimal literal
NOT_ASCII_NUMBERS = ["1_0e-5", "١e-4", "１", "\u20031e-4", "1e-4\u00a0", "1e-4\n", "\u30001", "1e-4\u2028"]
FLOAT_OPTIONS = ["--rtol", "--h", "--atol", "--time-limit", "--time-budget", "--memory-limit"]
INT_OPTIONS = ["--repeats", "--rounds", "--jobs"]


@pytest.mark.parametrize("option", FLOAT_OPTIONS + INT_OPTIONS)
@pytest.mark.parametrize("text", NOT_ASCII_NUMBERS)
def test_numeric_options_take_ascii_literals_only(capsys, recorded, option, text):
    name = option.lstrip("-")
    line = refused(capsys, ["run", *FIXED, option, text], f"argument {option}", f"{name}=", "allowed: an ASCII")
    assert "\n" not in line
    assert not recorded["run"]


@pytest.mark.parametrize("option", INT_OPTIONS)
@pytest.mark.parametrize("text", ["2.0", "1e3", "0x10", "+", ""])
def test_integer_options_take_integer_literals_only(capsys, recorded, option, text):
    refused(capsys, ["run", *METHOD, option, text], f"{option.lstrip('-')}={text!r}", "allowed: an ASCII integer")


@pytest.mark.parametrize(
    ("option", "text", "words"),
    [
        ("--rtol", "nan", ["rtol=nan"]),
        ("--rtol", "1e-4,inf", ["rtol=inf"]),
        ("--h", "inf", ["h=inf", "finite"]),
        ("--atol", "nan", ["atol=nan", "finite"]),
        ("--atol", "-inf", ["atol=-inf"]),
        ("--time-limit", "inf", ["time_limit=inf", "finite"]),
        ("--time-budget", "nan", ["time_budget=nan", "finite"]),
        ("--memory-limit", "inf", ["memory-limit=inf"]),
    ],
)
def test_non_finite_numbers_are_refused_with_what_is_allowed(capsys, recorded, option, text, words):
    line = refused(capsys, ["run", *FIXED, f"{option}={text}"], *words)  # "--atol -inf" would read as two options
    assert "allowed" in line or "must be" in line


@pytest.mark.parametrize(("text", "words"), [("1e400", ["too large", "overflows"]),
                                             ("1e-400", ["too small", "underflows"])])
def test_literals_beyond_a_double_are_refused(capsys, recorded, text, words):
    refused(capsys, ["run", *METHOD, "--atol", text], f"atol={text!r}", *words)


def test_ascii_numbers_with_spaces_around_list_items_are_read(capsys, recorded):
    call = accepted(capsys, ["run", *METHOD, "--rtol", "1e-4, 1E-6,+1e-8", "--repeats", "+2", "--atol", "0"],
                    recorded)
    assert list(call["matrix"].rtols) == [1e-4, 1e-6, 1e-8] and call["options"].repeats == 2
    assert call["matrix"].atol == 0.0


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("pendulum:rate=1_0e-1", ["rate='1_0e-1' is not a float", "allowed: an ASCII decimal number"]),
        ("pendulum:rate=٠.٣", ["rate='٠.٣' is not a float"]),
        ("pendulum:rate=０.３", ["rate='０.３' is not a float"]),
        ("pendulum:rate=nan", ["rate='nan' is not a float", "finite"]),
        ("pendulum:t_end=inf", ["t_end='inf' is not a float", "finite"]),
        ("gear-pair:harmonics=١", ["harmonics='١' is not an int", "allowed: an ASCII integer"]),
        ("gear-pair:harmonics=5.0", ["harmonics='5.0' is not an int"]),
        ("brusselator-2d:N=１６", ["N='１６' is not an int"]),
        ("brusselator-2d:N=1_6", ["N='1_6' is not an int"]),
        ("gear-pair:locate_switches=ｔｒｕｅ", ["locate_switches='ｔｒｕｅ' is not a bool", "allowed: true or false"]),
        ("dahlquist:lam=-1_0", ["lam='-1_0'", "not an ASCII number"]),
        ("dahlquist:lam=-١+2j", ["lam='-١+2j'", "not an ASCII number"]),
    ],
)
def test_problem_parameters_take_ascii_literals_only(capsys, recorded, spec, words):
    refused(capsys, ["run", "-p", spec, *METHOD], "problem ", *words)
    assert not recorded["run"]


@pytest.mark.parametrize("text", ["1_0j", "１j", "nanj", "inf", "1e400j", "1+", "j j", "(1+2j"])
def test_complex_parameters_take_pythons_ascii_complex_literal_only(text):
    parameter = Parameter("z", -1 + 0j, complex)
    with pytest.raises(ValueError, match=r"parameter z=.* is not a complex number"):
        parameter.coerce(text, "example")


@pytest.mark.parametrize(("text", "value"), [("-1+10j", -1 + 10j), ("(2-1e3j)", 2 - 1e3j), ("3j", 3j),
                                             ("-4", -4 + 0j), (" 1.5e2J ", 150j)])
def test_complex_parameters_read_ascii_complex_literals(text, value):
    assert Parameter("z", -1 + 0j, complex).coerce(text, "example") == value


@pytest.mark.parametrize(("kind", "value"), [(int, 5.0), (int, True), (float, True), (float, "0x1p3"),
                                             (bool, 1), (complex, False)])
def test_python_values_of_the_wrong_kind_are_refused(kind, value):
    with pytest.raises(ValueError, match="parameter p="):
        Parameter("p", kind(1), kind).coerce(value, "example")


# ---------------------------------------------------------------------------------------------
# 3. Values whose cells would all fail
# ---------------------------------------------------------------------------------------------


def test_omega_that_overflows_the_right_hand_side_is_refused(capsys, recorded):
    refused(capsys, ["run", "-p", "gear-pair:Omega=1e308", *METHOD], "Omega=1e+308", "allowed: 0.05 ≤ Omega ≤ 100")


def test_omega_that_makes_the_span_endless_is_refused(capsys, recorded):
    refused(capsys, ["run", "-p", "gear-pair:Omega=1e-300", *METHOD], "Omega=1e-300", "allowed: 0.05 ≤ Omega ≤ 100")


def test_mesh_periods_a_solve_cannot_do_are_refused(capsys, recorded):
    refused(capsys, ["run", "-p", "gear-pair:Omega=0.05,settle_periods=1000", *METHOD],
            "settle_periods=1000 + periods=4", "allowed: at most 2000 cycles", "settle_periods + periods ≤ 100")


def test_a_step_with_more_steps_than_max_steps_is_refused_naming_the_smallest(capsys, recorded):
    line = refused(capsys, ["run", "-p", "pendulum", *FIXED, "--h", "5e-324"], "h=5e-324",
                   "allowed: 1e-5 ≤ h ≤ 10", "max_steps=1000000")
    assert "infinity" not in line
    refused(capsys, ["run", "-p", "pendulum", *FIXED, "--h", "9.99e-6"], "h=9.99e-06", "allowed: 1e-5 ≤ h")
    accepted(capsys, ["run", "-p", "pendulum", *FIXED, "--h", "1e-5"], recorded)


def test_the_smallest_step_named_is_allowed(capsys, recorded):
    """The bounds in the message are rounded inwards: typed back, they are accepted."""
    line = refused(capsys, ["run", "-p", "gear-pair", *FIXED, "--h", "1e-9"], "allowed: ")
    low, high = line.split("allowed: ")[1].split(" (")[0].split(" ≤ h ≤ ")
    accepted(capsys, ["run", "-p", "gear-pair", *FIXED, "--h", f"{low},{high}"], recorded)


def test_a_grid_larger_than_the_machine_is_refused_without_a_traceback(capsys, recorded):
    line = refused(capsys, ["run", "-p", "brusselator-2d:N=100000", *METHOD], "N=100000", "allowed here: 5 ≤ N ≤")
    largest = int(line.rsplit("≤ N ≤ ", 1)[1].split()[0])
    assert 64 <= largest < 100000
    assert "GiB" in line and "Traceback" not in line


def test_jobs_are_bounded_by_the_cpus(capsys, recorded):
    most = 4 * (os.cpu_count() or 1)
    refused(capsys, ["run", *METHOD, "--jobs", "1000"], "jobs=1000", f"allowed: 1 ≤ jobs ≤ {most}")
    refused(capsys, ["run", *METHOD, "--jobs", "0"], "jobs=0", "allowed: 1 ≤ jobs")
    assert accepted(capsys, ["run", *METHOD, "--rtol", "1e-6", "--jobs", str(most)], recorded)["jobs"] == most


@pytest.mark.parametrize("rtol", ["1e-300", "1e-15"])
def test_tolerances_below_double_precision_are_refused(capsys, recorded, rtol):
    refused(capsys, ["run", *METHOD, "--rtol", rtol], f"rtol={float(rtol)!r}", "1e-14 ≤ rtol < 1")


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("pendulum:g=1e308", ["g=1e+308", "allowed: 0.001 ≤ g ≤ 1000"]),
        ("pendulum:t_end=1e300", ["t_end=1e+300", "allowed: 1e-6 ≤ t_end ≤ 10000"]),
        ("pendulum:t_end=5000", ["t_end=5000.0", "swings", "allowed: t_end ≤ 2007"]),
        ("prothero-robinson:lam=-1e308", ["lam=-1e+308", "allowed: -1e12 ≤ lam < 0"]),
        ("dahlquist:lam=-1e300", ["lam='-1e300'", "|λ| ≤ 1e12"]),
        ("dahlquist:lam=1e9j", ["oscillations", "|Im λ| ≤"]),
        ("brusselator-2d:alpha=1e308", ["alpha=1e+308", "allowed: 0 < alpha ≤ 100"]),
        ("gear-pair:zeta=1e308", ["zeta=1e+308", "allowed: 0 ≤ zeta ≤ 10"]),
        ("gear-pair:fit_step=1e-300", ["fit_step=1e-300", "allowed: 0.0001 ≤ fit_step ≤ 0.5"]),
        ("gear-pair:x0=1e308", ["x0=1e+308", "allowed: -3 ≤ x0 ≤ 3"]),
        ("gear-pair:harmonics=1000000000", ["harmonics=1000000000", "allowed: 0 ≤ harmonics ≤ 50"]),
    ],
)
def test_parameters_that_cannot_run_are_refused_with_the_range(capsys, recorded, spec, words):
    refused(capsys, ["run", "-p", spec, *METHOD], *words)


def test_every_accepted_extreme_builds_a_problem_that_can_start():
    for spec in ("gear-pair:Omega=0.05", "gear-pair:Omega=100", "gear-pair:zeta=10,x0=3,v0=-3,Fm=-3,Fah=1,FaT=3",
                 "pendulum:g=1000,length=0.001,t_end=6", "prothero-robinson:lam=-1e12,t_end=1e4",
                 "dahlquist:lam=-1e12;1e3j,t_end=6", "brusselator-2d:N=5,alpha=100,t_end=1e-6"):
        problem = get_problem(spec)
        assert math.isfinite(problem.t_end) and problem.t_end > problem.t0
        assert all(math.isfinite(v) for v in problem.rhs(problem.t0, problem.y0))


# ---------------------------------------------------------------------------------------------
# 4. Report names
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["abc\n", "abc\r\n", "\nabc", "a/b", "..", "ab c"])
def test_report_name_with_a_newline_or_a_path_is_refused(capsys, recorded, tmp_path, name):
    line = refused(capsys, ["report", "--name", name], f"report name {name!r}", "is not allowed")
    assert "\n" not in line
    assert not recorded["report"] and not (tmp_path / "results").exists()


# ---------------------------------------------------------------------------------------------
# 5. No tracebacks
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("code", [1, 2])
def test_a_store_error_exits_with_its_code_and_one_line(capsys, monkeypatch, code):
    def broken(*args, **kwargs):
        raise StoreError("results.sqlite is locked by another process", exit_code=code)

    monkeypatch.setattr(runner, "run_matrix", broken)
    assert cli.main(["run", *METHOD, "--rtol", "1e-6"]) == code
    assert capsys.readouterr().err == "gear-harness: error: results.sqlite is locked by another process\n"


def test_an_unexpected_error_is_one_line_and_debug_shows_it(capsys, monkeypatch):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug\nin two lines")

    monkeypatch.setattr(runner, "run_matrix", broken)
    assert cli.main(["run", *METHOD, "--rtol", "1e-6"]) == 1
    err = capsys.readouterr().err
    assert err == ("gear-harness: internal error: ZeroDivisionError: a bug\\nin two lines (run with --debug for the "
                   "traceback)\n")
    with pytest.raises(ZeroDivisionError):
        cli.main(["--debug", "run", *METHOD, "--rtol", "1e-6"])
    with pytest.raises(ZeroDivisionError):
        cli.main(["run", "--debug", *METHOD, "--rtol", "1e-6"])


def test_an_interrupt_exits_130(capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_matrix", interrupted)
    assert cli.main(["run", *METHOD, "--rtol", "1e-6"]) == 130
    assert "interrupted" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        ([], ["the following arguments are required: command"]),
        (["run", "--bogus"], ["unrecognized arguments: --bogus"]),
        (["run", "--rtol"], ["argument --rtol: expected one argument"]),
        (["list", "things"], ["invalid choice: 'things'"]),
        (["fly"], ["invalid choice: 'fly'"]),
        (["run", "--db", ""], ["db='' is empty"]),
        (["run", "extra\nline"], ["unrecognized arguments: extra\\nline"]),
    ],
)
def test_argument_errors_are_one_line_not_a_usage_block(capsys, recorded, argv, words):
    refused(capsys, argv, *words)


def test_help_returns_0_without_raising(capsys):
    assert cli.main(["run", "--help"]) == 0
    assert "--memory-limit GIB" in capsys.readouterr().out


def test_repeats_beyond_what_a_time_budget_can_take_are_refused(capsys):
    from gear_harness.cli import main

    assert main(["run", "-p", "dahlquist", "-m", "rk4", "--repeats", "1" + "0" * 40]) == 2
    assert "1 ≤ repeats ≤ 10000" in capsys.readouterr().err

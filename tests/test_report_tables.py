"""The report's analysis tables (issue 9, sections 3 and 4): cost to accuracy, observed order, one time unit,
the IQR only with repeats, a glossary; and the report options --error/--cost/--targets with their query."""

import json
import math

import numpy as np
import pandas as pd
import pytest

import gear_harness
from gear_harness.cli import main
from gear_harness.report import ReportOptionError, summary_table, write_report
from gear_harness.tables import (
    cost_to_accuracy,
    default_targets,
    has_repeats,
    least_cost,
    observed_order,
    time_unit,
)

# --- synthetic frames ----------------------------------------------------------------------------


def curve(method, errors, walls, nfevs=None, rtols=None, hs=None, status=None):
    """Rows of one method along its axis (loosest first): rtol or h, an error and two costs each."""
    n = len(errors)
    return pd.DataFrame({
        "method": method,
        "setting": [f"rtol={r:g}" if rtols else f"h={h:g}" for r, h in zip(rtols or [None] * n, hs or [None] * n)],
        "status": status or ["ok"] * n,
        "rtol": rtols or [np.nan] * n,
        "h": hs or [np.nan] * n,
        "err_traj": errors,
        "wall_median": walls,
        "nfev": nfevs or [w * 100 for w in walls],
    })


A = curve("a", [1e-2, 1e-4, 1e-6], [10.0, 100.0, 1000.0], rtols=[1e-2, 1e-4, 1e-6])


def test_the_cost_is_interpolated_log_log_between_the_neighbours_that_cross_the_target():
    reach = least_cost(A.assign(_err=A["err_traj"]), "wall_median", 1e-3)
    # log-log: halfway between 1e-2 and 1e-4 in log error is halfway between 10 and 100 in log cost
    assert reach.cost == pytest.approx(10**1.5, rel=1e-12) and "rtol=0.01" in reach.how and "rtol=0.0001" in reach.how
    assert least_cost(A.assign(_err=A["err_traj"]), "wall_median", 1e-5).cost == pytest.approx(10**2.5, rel=1e-12)
    # a quarter of the way in log error (1e-2 -> 10^-2.5)
    assert least_cost(A.assign(_err=A["err_traj"]), "wall_median", 10**-2.5).cost == pytest.approx(10**1.25)


def test_the_reach_names_the_rows_and_weights_its_cost_is_made_of():
    """What the summary's bootstrap follows (harness/report_summary.py): cost = prod(cost_i ** weight_i)."""
    points = A.assign(_err=A["err_traj"])
    work = points["wall_median"].to_numpy(float)
    quarter = least_cost(points, "wall_median", 10**-2.5)
    assert [i for i, _ in quarter.points] == [0, 1] and quarter.points[1][1] == pytest.approx(0.25)
    assert math.prod(work[i] ** w for i, w in quarter.points) == pytest.approx(quarter.cost, rel=1e-12)
    assert least_cost(points, "wall_median", 1e-1).points == ((0, 1.0),)
    assert least_cost(points, "wall_median", 1e-7).points == ()


def test_a_target_beyond_the_curve_is_not_reached_and_never_extrapolated():
    points = A.assign(_err=A["err_traj"])
    assert math.isnan(least_cost(points, "wall_median", 1e-7).cost)
    assert least_cost(points, "wall_median", 1e-7).how == "not reached"
    # a target looser than the loosest point: that point counts as measured, no extrapolation to cheaper
    reach = least_cost(points, "wall_median", 1e-1)
    assert reach.cost == 10.0 and reach.how == "measured at rtol=0.01"
    assert least_cost(points, "wall_median", 1e-4).cost == pytest.approx(100.0)  # exactly on a point


def test_a_measured_point_below_the_target_that_is_cheaper_than_the_crossing_counts():
    # the loosest setting was slow (noise): the next one, below the target, is cheaper than any crossing
    noisy = curve("n", [1e-2, 1e-4, 1e-6], [50.0, 20.0, 1000.0], rtols=[1e-2, 1e-4, 1e-6])
    reach = least_cost(noisy.assign(_err=noisy["err_traj"]), "wall_median", 1e-3)
    assert reach.cost == 20.0 and reach.how == "measured at rtol=0.0001"


def test_failed_rows_are_not_on_the_curve():
    failed = curve("f", [1e-2, 1e-8, 1e-6], [10.0, 20.0, 1000.0], rtols=[1e-2, 1e-4, 1e-6],
                   status=["ok", "failed", "ok"])
    table = cost_to_accuracy(failed, "err_traj", ["wall_median"], [1e-7])
    assert math.isnan(table["wall_median"].iloc[0]) and table["how"].iloc[0] == "not reached"


def test_the_table_ranks_by_the_first_cost_and_puts_not_reached_last():
    b = curve("b", [1e-2, 1e-4], [1.0, 5.0], nfevs=[900.0, 9000.0], rtols=[1e-2, 1e-4])
    c = curve("c", [1e-1, 1e-2], [0.5, 1.0], hs=[0.1, 0.01])
    table = cost_to_accuracy(pd.concat([A, b, c]), "err_traj", ["wall_median", "nfev"], [1e-3])
    assert list(table["method"]) == ["b", "a", "c"]
    assert list(table["rank"].iloc[:2]) == [1, 2] and pd.isna(table["rank"].iloc[2])
    assert table["wall_median"].iloc[0] == pytest.approx(math.sqrt(5.0))  # 10^(log10(5)/2)
    assert table["nfev"].iloc[0] == pytest.approx(10 ** ((math.log10(900) + math.log10(9000)) / 2))
    by_nfev = cost_to_accuracy(pd.concat([A, b]), "err_traj", ["nfev"], [1e-3])
    assert list(by_nfev["method"]) == ["b", "a"]  # 2846 < 3162


def test_default_targets_are_the_decades_inside_the_measured_errors():
    assert default_targets(A, "err_traj") == (1e-3, 1e-6)  # 1e-6 is on the edge: inside; 1e-9 is not
    wide = curve("w", [1e-2, 1e-7, 1e-10], [1.0, 2.0, 3.0], rtols=[1e-2, 1e-6, 1e-9])
    assert default_targets(wide, "err_traj") == (1e-3, 1e-6, 1e-9)
    narrow = curve("n", [5e-5, 2e-5], [1.0, 2.0], rtols=[1e-4, 1e-5])
    (target,) = default_targets(narrow, "err_traj")
    assert 2e-5 <= target <= 5e-5
    assert default_targets(curve("e", [np.nan], [1.0], rtols=[1e-4]), "err_traj") == ()


@pytest.mark.parametrize("p", [1.0, 2.0, 4.0])
def test_the_observed_order_recovers_p_from_errors_c_h_to_the_p(p):
    hs = [0.1, 0.05, 0.02, 0.01, 0.005]
    rows = curve("m", [3.0 * h**p for h in hs], [1.0] * 5, hs=hs)
    order = observed_order(rows, "err_traj")
    assert order.order == pytest.approx(p, rel=1e-9)
    assert (order.h_from, order.h_to, order.points, order.left_out) == (0.1, 0.005, 5, 0)


def test_the_observed_order_leaves_out_the_round_off_floor_and_cells_not_ok():
    hs = [0.1, 0.05, 0.02, 0.01, 0.005, 0.002]
    errors = [2.0 * h**4 for h in hs[:4]] + [3e-8, 5e-8]  # 2e-8 at h=0.01, then the floor
    rows = curve("m", errors, [1.0] * 6, hs=hs, status=["ok", "failed", "ok", "ok", "ok", "ok"])
    order = observed_order(rows, "err_traj")
    assert order.order == pytest.approx(4.0, rel=1e-9)
    assert (order.h_from, order.h_to, order.points, order.left_out) == (0.1, 0.01, 3, 3)
    assert math.isnan(observed_order(rows.iloc[:1], "err_traj").order)  # one point: no slope


@pytest.mark.parametrize("median, unit", [(5e-4, "µs"), (5e-2, "ms"), (5.0, "s")])
def test_the_time_unit_follows_the_median_time(median, unit):
    frame = pd.DataFrame({"wall_median": [median / 10, median, median * 10]})
    assert time_unit(frame)[0] == unit


def summary(repeats):
    frame = A.assign(repeats=repeats, wall_iqr=0.5, scd=2.0, err_final=1e-3, nfev=10, njev=None, nlu=None,
                     nsteps=5, nreject=0, params="{}")
    return summary_table(frame, ("ms", 1e-3)).splitlines()


def test_the_iqr_column_is_there_only_when_a_cell_was_timed_more_than_once():
    assert "IQR" not in summary([1, 1, 1])[0] and not has_repeats(pd.DataFrame({"repeats": [1, 1]}))
    header = summary([1, 3, 3])
    assert "IQR [ms]" in header[0] and "wall_median [ms]" in header[0]
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in header]
    iqr = cells[0].index("IQR [ms]")
    assert [row[iqr] for row in cells[2:]] == ["", "500", "500"]  # timed once: no spread; 0.5 s = 500 ms


# --- whole reports -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """Two stores: dahlquist with fixed-step and adaptive methods timed once, and pendulum:t_end=1 with rk4
    timed up to three times."""
    folder = tmp_path_factory.mktemp("tables")
    once, repeated = str(folder / "once.sqlite"), str(folder / "repeated.sqlite")
    gear_harness.run(["dahlquist"], ["euler", "rk4", "scipy-rk45"], rtol=[1e-3, 1e-6, 1e-9],
                     h=[0.1, 0.05, 0.02, 0.01], db=once, repeats=1, progress=False)
    gear_harness.run(["pendulum:t_end=1"], ["rk4"], h=[0.01, 0.005], db=repeated, repeats=3, time_budget=1.0,
                     progress=False)
    return once, repeated


def test_a_report_has_the_glossary_cost_and_order_tables(stores, tmp_path):
    text = write_report("t", db=stores[0], results_dir=tmp_path).read_text()
    assert "## Columns" in text and "**atol used**" in text and "**IQR" in text and "errors not measured" in text
    assert "### Cost to reach an error target" in text or "## Cost to reach an error target" in text
    assert "interpolated linearly in log10(cost) against log10(error)" in text
    orders = {line.split("|")[1].strip(): line for line in text.splitlines()
              if line.startswith("| euler ") or line.startswith("| rk4 ")}
    euler = [c.strip() for c in orders["euler"].strip("|").split("|")]
    rk4 = [c.strip() for c in orders["rk4"].strip("|").split("|")]
    assert len(euler) == 7 and abs(float(euler[1]) - 1) < 0.2 and euler[2] == "1"
    assert abs(float(rk4[1]) - 4) < 0.5 and rk4[2] == "4"


def test_one_time_unit_throughout_and_no_iqr_without_repeats(stores, tmp_path):
    text = write_report("t", db=stores[0], results_dir=tmp_path).read_text()
    header = next(line for line in text.splitlines() if line.startswith("Times are in "))
    unit = header.split()[3]
    assert unit in ("µs", "ms", "s")
    units = {part.split("]")[0] for part in text.split("wall_median [")[1:]}
    assert units == {unit}
    assert "| IQR [" not in text and "IQR [" not in next(line for line in text.splitlines() if "| method " in line)


def test_the_iqr_is_shown_with_repeats(stores, tmp_path):
    text = write_report("t", db=stores[1], results_dir=tmp_path).read_text()
    header = next(line for line in text.splitlines() if line.startswith("| method ") and "setting" in line)
    assert "IQR [" in header


def test_the_error_and_cost_columns_are_recorded_and_make_another_query(stores, tmp_path):
    path = write_report("t", db=stores[0], results_dir=tmp_path, error="err_final", cost=["nfev", "nsteps"],
                        targets=[1e-4])
    record = json.loads((path.parent / "report.json").read_text())["query"]
    assert (record["error"], record["cost"], record["targets"]) == ("err_final", ["nfev", "nsteps"], [1e-4])
    text = path.read_text()
    assert "--error err_final --cost nfev,nsteps --targets 0.0001" in text
    assert "| target | rank | method | nfev | nsteps |" in text and "| 1e-4 |" in text
    with pytest.raises(ValueError, match="--replace"):
        write_report("t", db=stores[0], problems=["dahlquist"], results_dir=tmp_path, error="err_traj")
    with pytest.raises(ValueError, match="--replace"):
        write_report("t", db=stores[0], problems=["dahlquist"], results_dir=tmp_path, cost=["nfev"])
    write_report("t", db=stores[0], problems=["dahlquist"], results_dir=tmp_path, error="err_traj", replace=True)
    assert json.loads((path.parent / "report.json").read_text())["query"]["error"] == "err_traj"


def test_no_selection_makes_the_recorded_query_again(stores, tmp_path):
    write_report("t", db=stores[0], methods=["rk4"], results_dir=tmp_path, error="err_final")
    text = write_report("t", db=stores[0], results_dir=tmp_path).read_text()  # no -p/-m: rk4 only, err_final
    assert "| rk4 " in text and "| euler " not in text and "--error err_final" in text
    assert json.loads((tmp_path / "t" / "report.json").read_text())["query"]["methods"] == ["rk4"]


def test_the_cli_says_it_makes_the_recorded_query_again(stores, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["report", "--name", "r", "-m", "rk4", "--db", stores[0]]) == 0
    capsys.readouterr()
    assert main(["report", "--name", "r", "--db", stores[0]]) == 0
    out = capsys.readouterr().out
    assert "making the query recorded in" in out and "-m rk4" in out


@pytest.mark.parametrize("args, words", [
    (["--error", "bogus"], ["error='bogus'", "err_final, err_traj", "_pct_err"]),
    (["--error", "peak_angle_pct_err"], ["error='peak_angle_pct_err'", "allowed here: err_final, err_traj"]),
    (["--cost", "wall_median,flops"], ["cost='flops'", "wall_median, nfev, nsteps, njev, nlu"]),
    (["--targets", "0"], ["targets=0.0", "> 0"]),
    (["--targets", "1e-3,nan"], ["targets=nan"]),
    (["--targets", "abc"], ["targets='abc'"]),
])
def test_bad_report_options_exit_2_naming_the_value_and_the_allowed_ones(stores, tmp_path, monkeypatch, capsys,
                                                                         args, words):
    monkeypatch.chdir(tmp_path)
    assert main(["report", "--name", "bad", "--db", stores[0], *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(word in err for word in words), err
    assert not (tmp_path / "results" / "bad" / "report.md").exists()


def test_the_api_refuses_a_column_the_rows_do_not_hold(stores, tmp_path):
    with pytest.raises(ReportOptionError, match="nlu"):
        write_report("t", db=stores[0], methods=["rk4"], results_dir=tmp_path, cost=["nlu"])


def test_the_package_write_report_passes_every_option_on(monkeypatch, tmp_path):
    import inspect

    from gear_harness.studies.table1 import REPORT_SECTIONS

    seen = {}
    monkeypatch.setattr("gear_harness.report.write_report", lambda name, **kw: seen.update(name=name, **kw))
    gear_harness.write_report("n", problems=["p"], methods=["m"], db="d", title="t", error="err_final",
                              cost=["nfev"], targets=[1e-3], replace=True, results_dir=tmp_path)
    assert seen == {"name": "n", "problems": ["p"], "methods": ["m"], "db": "d", "title": "t", "error": "err_final",
                    "cost": ["nfev"], "targets": [1e-3], "replace": True, "results_dir": tmp_path,
                    "sections": REPORT_SECTIONS}  # the paper's Table 1 beside the pendulum's rows
    parameters = inspect.signature(gear_harness.write_report).parameters
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for name, p in parameters.items() if name != "name")


def test_a_report_json_from_before_the_options_were_recorded_is_the_default_query(stores, tmp_path):
    folder = write_report("t", db=stores[0], results_dir=tmp_path).parent
    record = json.loads((folder / "report.json").read_text())
    for key in ("error", "cost", "targets"):
        del record["query"][key]
    (folder / "report.json").write_text(json.dumps(record))
    write_report("t", db=stores[0], results_dir=tmp_path)  # the same query: made again, not refused
    with pytest.raises(ValueError, match="--replace"):
        write_report("t", db=stores[0], results_dir=tmp_path, error="err_final")


def test_the_atol_used_cell_is_short_for_per_component_tolerances():
    from gear_harness.report_sections import _atol_text

    assert _atol_text("1e-08") == "1e-08" and _atol_text("[1e-06, 1e-06]") == "1e-06"
    assert _atol_text("[1e-20, 1e-10, 1e-12]") == "1e-20…1e-10 (3 comp.)"
    assert _atol_text(None) == ""  # a fixed-step row has no atol


def test_a_cost_of_zero_is_a_cost_and_a_cost_never_recorded_is_not_a_failure_to_reach():
    rk45 = curve("rk45", [3e-4, 6e-7], [1.0, 2.0], rtols=[1e-3, 1e-6]).assign(njev=[0, 0])
    euler = curve("euler", [9e-3, 9e-4], [1.0, 10.0], hs=[1e-2, 1e-3]).assign(njev=[None, None])
    table = cost_to_accuracy(pd.concat([rk45, euler], ignore_index=True), "err_traj", ["njev"], [1e-1, 1e-3])
    first = table[table["target"] == 1e-1].set_index("method")
    assert first.loc["rk45", "njev"] == 0 and first.loc["rk45", "how"] == "measured at rtol=0.001"
    assert math.isnan(first.loc["euler", "njev"]) and first.loc["euler", "unknown"] == ["njev"]
    assert first.loc["euler", "how"].startswith("n/a")


def test_targets_are_shown_as_given_and_a_repeated_cost_is_bad_input(stores, tmp_path, monkeypatch, capsys):
    text = write_report("t", db=stores[0], results_dir=tmp_path, targets=[2.5e-4, 1.5e-6]).read_text()
    assert "| 2.5e-4 |" in text and "| 1.5e-6 |" in text and "| 3e-04 |" not in text
    monkeypatch.chdir(tmp_path)
    assert main(["report", "--name", "dup", "--db", stores[0], "--cost", "nfev,nfev"]) == 2
    err = capsys.readouterr().err
    assert "nfev more than once" in err and not (tmp_path / "results" / "dup").exists()


def test_a_cell_whose_timing_runs_failed_says_so_in_its_status_and_why():
    from gear_harness.report_sections import UNTIMED_STATUS, not_timed, untimed_section

    rows = curve("cvode-bdf", [2e-2, 8e-5], [float("nan"), 0.02], rtols=[1e-4, 1e-6]).assign(
        timing_message=["a timing run ended with failed: CVODE flag -3", None], err_final=[2e-2, 8e-5])
    assert list(not_timed(rows)) == ["a timing run ended with failed: CVODE flag -3", ""]
    table = summary_table(rows)
    assert table.count(UNTIMED_STATUS) == 1 and "| ok " in table
    part = "\n".join(untimed_section(rows, "##"))
    assert "### Not timed" in part and "CVODE flag -3" in part and "rtol=0.0001" in part
    assert untimed_section(rows.assign(timing_message=None), "##") == []


# --- timing samples and the spread of a time ratio ----------------------------------------------


def test_timing_samples_are_the_stored_list_or_the_median_alone():
    from gear_harness.tables import timing_samples

    assert list(timing_samples(pd.Series({"wall_samples": "[0.1, 0.3, 0.2]", "wall_median": 0.2}))) == [0.1, 0.3, 0.2]
    assert list(timing_samples(pd.Series({"wall_samples": None, "wall_median": 0.2}))) == [0.2]  # a row made before
    assert timing_samples(pd.Series({"wall_samples": None, "wall_median": np.nan})).size == 0  # not timed
    with pytest.raises(ValueError, match="wall_samples=.*method 'rk4'"):
        timing_samples(pd.Series({"wall_samples": "[0.1,", "method": "rk4"}))


def test_a_ratio_carries_a_bootstrap_interval_only_when_its_rows_hold_samples():
    from gear_harness.tables import ratio_spread

    fast = pd.Series({"wall_samples": json.dumps([1.0, 1.1, 0.9, 1.05, 0.95]), "wall_median": 1.0})
    slow = pd.Series({"wall_samples": json.dumps([2.0, 2.4, 1.6, 2.2, 1.8]), "wall_median": 2.0})
    spread = ratio_spread(slow, fast)
    assert spread.value == pytest.approx(2.0)
    assert 1.6 / 1.1 <= spread.low < 2.0 < spread.high <= 2.4 / 0.9  # inside the extreme ratios of the samples
    assert ratio_spread(slow, fast) == spread  # a fixed seed: the same every time
    assert spread.text().startswith("2 [") and "–" in spread.text()
    single = ratio_spread(pd.Series({"wall_median": 2.0}), pd.Series({"wall_median": 1.0}))
    assert single.value == 2.0 and not single.measured and single.text() == "2"
    assert ratio_spread(None, fast).text() == "–"


def test_the_interval_widens_with_the_spread_of_the_samples():
    from gear_harness.tables import ratio_spread

    base = pd.Series({"wall_samples": json.dumps([1.0] * 5), "wall_median": 1.0})

    def width(scatter):
        walls = [2.0 * (1 + scatter * k) for k in (-2, -1, 0, 1, 2)]
        spread = ratio_spread(pd.Series({"wall_samples": json.dumps(walls), "wall_median": 2.0}), base)
        return spread.high - spread.low

    assert 0 < width(0.02) < width(0.1)

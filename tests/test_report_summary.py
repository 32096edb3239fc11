"""The summary of a comparison (harness/report_summary.py) on rows made for it: the winner, the tie, the ranking
order (geometric, not arithmetic, mean; problems missed rank last), the k-of-n count and the recommendation."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from gear_harness import report_summary as rs
from gear_harness.report_sections import ReportOptions
from gear_harness.tables import cost_to_accuracy

TARGET = ReportOptions(targets=(1e-6,))


def _row(problem, method, wall, err=1e-7, *, rtol=1e-6, h=math.nan, spread=0.01, samples=3, nfev=100,
         params="{}", status="ok"):
    """One stored row: its wall_median ``wall``, timed ``samples`` times within ±``spread`` of it (0 samples:
    a row made before samples were stored)."""
    times = [wall * (1 + spread * x) for x in np.linspace(-1, 1, samples)] if samples else None
    setting = f"h={h:g}" if math.isfinite(h) else f"rtol={rtol:g}"
    return {"problem": problem, "params": params, "method": method, "rtol": math.nan if math.isfinite(h) else rtol,
            "h": h, "setting": setting, "status": status, "err_final": err, "err_traj": math.nan,
            "wall_median": wall, "wall_samples": json.dumps(times) if times else None, "nfev": nfev}


def _frame(*rows):
    return pd.DataFrame(list(rows))


def test_the_fastest_wins_when_the_runner_up_is_slower_beyond_the_noise():
    board = rs.board_at_target(_frame(_row("p", "a", 1.0), _row("p", "b", 2.0), _row("p", "c", 3.0)), 1e-6, TARGET)
    (f,) = rs.fastest_per_problem(board)
    assert (f.method, f.runner_up, f.outcome, f.tied) == ("a", "b", rs.WIN, ())
    assert f.ratio.value == pytest.approx(2.0) and f.ratio.measured and f.ratio.low > 1


def test_a_ratio_inside_the_timing_noise_is_a_tie_and_one_without_samples_is_not_judged():
    noisy = _frame(_row("p", "a", 1.0, spread=0.5), _row("p", "b", 1.1, spread=0.5), _row("p", "c", 9.0))
    (f,) = rs.fastest_per_problem(rs.board_at_target(noisy, 1e-6, TARGET))
    assert f.outcome == rs.TIE and f.method == "a" and f.tied == ("b",)  # c is 9× slower: no tie
    assert f.ratio.low <= 1 <= f.ratio.high
    unsampled = _frame(_row("p", "a", 1.0, samples=0), _row("p", "b", 1.1, samples=0))
    (f,) = rs.fastest_per_problem(rs.board_at_target(unsampled, 1e-6, TARGET))
    assert f.outcome == rs.NOT_JUDGED and not f.ratio.measured and f.ratio.value == pytest.approx(1.1)
    lines = "\n".join(rs.summary_section(unsampled, TARGET))
    assert "`a` (tie not judged)" in lines and "cannot be judged" in lines


def test_a_count_has_no_noise_ties_only_when_equal():
    frame = _frame(_row("p", "a", 1.0, nfev=100), _row("p", "b", 1.0, nfev=101), _row("p", "c", 1.0, nfev=100))
    (f,) = rs.fastest_per_problem(rs.board_at_target(frame, 1e-6, ReportOptions(cost=("nfev",), targets=(1e-6,))))
    assert f.outcome == rs.TIE and f.tied == ("c",) and f.runner_up == "c"


def _ranking_rows():
    """x: ratios 1 and 4 (geometric mean 2, arithmetic 2.5); y: 2.2 and 2.2; w fastest on q but missing p."""
    return _frame(_row("p", "x", 1.0), _row("p", "y", 2.2),
                  _row("q", "x", 4.0), _row("q", "y", 2.2), _row("q", "w", 1.0))


def test_the_ranking_is_by_problems_reached_then_by_the_geometric_mean():
    result = rs.ranking(rs.board_at_target(_ranking_rows(), 1e-6, TARGET))
    order = [s.method for s in result.standings]
    assert order == ["x", "y", "w"]  # arithmetic mean would put y first; w (ratio 1) misses p: last
    x, y, w = result.standings
    assert x.ratio.value == pytest.approx(2.0) and y.ratio.value == pytest.approx(2.2)
    assert (x.reached, x.of, w.reached, w.of) == (2, 2, 1, 2) and w.ratio.value == pytest.approx(1.0)
    assert [s.rank for s in result.standings] == [1, 2, 3] and not any(s.shared for s in result.standings)
    assert (x.fastest_on, y.fastest_on, w.fastest_on) == (1, 0, 1)
    assert y.versus == "x" and y.against.value == pytest.approx(math.sqrt(2.2 * 2.2 / 4.0))


def test_the_recommendation_names_the_first_its_count_and_who_ranks_after_for_missing_problems():
    text = rs.recommendation(rs.ranking(rs.board_at_target(_ranking_rows(), 1e-6, TARGET)))
    assert text.startswith("At err_final ≤ 1e-6: use `x` — it reaches the target on both problems")
    assert "ratio to the fastest, 2" in text and "next: `y`" in text
    assert "`w` has a lower mean (1" in text and "only 1 of 2" in text


def test_methods_within_the_noise_share_a_rank_and_the_recommendation_says_so():
    frame = _frame(_row("p", "a", 1.0, spread=0.6), _row("p", "b", 1.05, spread=0.6), _row("p", "c", 5.0),
                   _row("q", "a", 2.0, spread=0.6), _row("q", "b", 1.9, spread=0.6), _row("q", "c", 9.0))
    result = rs.ranking(rs.board_at_target(frame, 1e-6, TARGET))
    ranks = {s.method: (s.rank, s.shared) for s in result.standings}
    assert ranks["a"] == (1, True) and ranks["b"] == (1, True) and ranks["c"] == (3, False)
    text = rs.recommendation(result)
    assert "is tied with it" in text
    table = "\n".join(rs.ranking_table([result]))
    assert "| 1= ×" in table and "| 3 ×" in table


def test_the_cost_at_a_target_is_the_cost_tables_and_its_draws_centre_on_it():
    """Interpolated between two settings as the cost tables do; the bootstrap draws of an interpolated cost
    are the geometric interpolation of its two rows' resampled medians."""
    rows = [_row("p", "a", w, e, rtol=r) for r, e, w in ((1e-4, 1e-4, 1.0), (1e-6, 1e-6 / 3, 2.0), (1e-8, 1e-9, 5.0))]
    rows += [_row("p", "b", w, e, rtol=r) for r, e, w in ((1e-4, 3e-5, 0.5), (1e-6, 3e-8, 4.0))]
    frame = _frame(*rows)
    board = rs.board_at_target(frame, 1e-5, ReportOptions(targets=(1e-5,)))
    table = cost_to_accuracy(frame, "err_final", ["wall_median", "nfev"], [1e-5]).set_index("method")
    for method in ("a", "b"):
        cost = board.cells["p"][method]
        assert cost.value == pytest.approx(table.loc[method, "wall_median"], rel=1e-12)
        assert cost.how == table.loc[method, "how"] and "between" in cost.how
        assert np.median(cost.draws) == pytest.approx(cost.value, rel=0.02)


def test_a_problem_takes_part_at_its_own_default_targets_only():
    frame = _frame(_row("p", "a", 1.0, 1e-7), _row("p", "a", 0.5, 1e-2, rtol=1e-2), _row("p", "b", 2.0, 1e-7),
                   _row("q", "a", 1.0, 1e-4), _row("q", "b", 2.0, 2e-4))  # q's errors do not span 1e-6
    assert rs.targets_of(frame, ReportOptions()) == (1e-3, 1e-4, 1e-6)  # 1e-4: q's middle decade
    board = rs.board_at_target(frame, 1e-6)
    assert board.problems == ("p",) and board.left_out == ()
    assert rs.board_at_target(frame, 1e-4).problems == ("q",)
    everywhere = rs.board_at_target(frame, 1e-6, TARGET)  # given targets: every problem takes part
    assert everywhere.problems == ("p",) and everywhere.left_out == ("q",)
    assert any(f.problem == "q" and f.outcome == rs.NONE for f in rs.fastest_per_problem(everywhere))


def test_by_rtol_compares_ok_timed_rows_and_leaves_fixed_step_methods_to_the_targets():
    frame = _frame(_row("p", "a", 1.0, 3e-6), _row("p", "b", 3.0, 1e-7), _row("q", "a", 1.0, status="failed"),
                   _row("q", "b", 2.0), _row("p", "rk4", 0.1, 1e-8, h=0.01), _row("q", "rk4", 0.1, 1e-8, h=0.01))
    assert rs.rtols_of(frame) == (1e-6,)
    board = rs.board_at_rtol(frame, 1e-6)
    assert board.methods == ("a", "b") and set(board.cells["q"]) == {"b"}
    assert board.cells["p"]["a"].error == pytest.approx(3e-6)
    result = rs.ranking(board)
    assert [(s.method, s.reached) for s in result.standings] == [("b", 2), ("a", 1)]
    lines = "\n".join(rs.summary_section(frame, TARGET))
    assert "At rtol 1e-6: use `b` — it has an ok, timed row on both problems" in lines
    assert "Fixed-step methods (`rk4`) have no rtol" in lines


def test_the_section_opens_with_the_answers_then_the_rule_and_is_empty_with_one_method():
    lines = rs.summary_section(_ranking_rows(), TARGET, level="###")
    rule = next(i for i, line in enumerate(lines) if line.startswith("**The rule.**"))
    assert lines[0] == "### Summary" and lines[2].startswith("- At err_final ≤ 1e-6: use `x`")
    assert lines[3].startswith("- At rtol 1e-6: use") and rule == 5
    assert not any(line.startswith("**The rule.**") for line in rs.summary_section(_ranking_rows(), TARGET, rule=False))
    assert "#### Fastest per problem at err_final ≤ 1e-6" in lines
    assert rs.summary_section(_frame(_row("p", "a", 1.0), _row("q", "a", 2.0)), TARGET) == []


def test_text_from_the_rows_is_escaped():
    bad = "m|<b>[x](javascript:alert(1))"
    text = "\n".join(rs.summary_section(_frame(_row("p|<i>", bad, 1.0), _row("p|<i>", "b", 2.0)), TARGET))
    assert "<b>" not in text and "<i>" not in text and "](javascript" not in text and "m\\|" in text


def test_several_parameter_sets_are_labelled_by_what_differs():
    frame = _frame(*(_row("gp", m, w, params=json.dumps({"backlash": b, "zeta": 0.05}))
                     for b in ("exact", "poly7") for m, w in (("a", 1.0), ("b", 2.0))))
    board = rs.board_at_target(frame, 1e-6, TARGET)
    assert board.problems == ("gp (backlash=exact)", "gp (backlash=poly7)")


def test_a_bad_target_is_refused_naming_it():
    with pytest.raises(ValueError, match="target=0"):
        rs.board_at_target(_ranking_rows(), 0)
    with pytest.raises(ValueError, match="rtol=nan"):
        rs.board_at_rtol(_ranking_rows(), math.nan)


def test_a_written_report_opens_with_its_summary(tmp_path):
    """write_report puts the summary before the glossary and the per-problem sections (two methods compared)."""
    import gear_harness

    db = tmp_path / "two.sqlite"
    gear_harness.run(["pendulum"], ["rk4", "euler"], h=[0.01, 0.005], db=str(db), repeats=1, progress=False)
    text = gear_harness.write_report("two", db=str(db), results_dir=tmp_path / "out").read_text()
    summary, columns, problem = text.index("## Summary"), text.index("## Columns"), text.index("## pendulum")
    assert summary < columns < problem
    assert "use `rk4` — it reaches the target on the one problem compared (pendulum), the only method that does" \
        in text[summary:columns]

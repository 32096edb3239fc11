"""The study machinery (harness/studies/reproduce.py) and the paper's report (harness/studies/paper.py).

The whole study takes minutes (`make reproduce`); here a small study of the same shape runs end to end on
a short pendulum span. The verdict rules themselves are tested in tests/test_verdicts.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import pandas as pd
import pytest

from gear_harness.cli import main
from gear_harness.methods.fixed_step import Euler
from gear_harness.studies import comparison, paper, reproduce, table1, verdicts
from gear_harness.testing import registered

# ---------------------------------------------------------------------------------------------
# the paper's own numbers
# ---------------------------------------------------------------------------------------------


def test_the_printed_gear_angle_implies_ten_times_the_printed_error():
    """Table 1's GEAR row: its angle, the exact one cut to 10 decimals, is 1.03e-7 % off, not 1e-8 %."""
    assert table1.angle_error_pct(0.0958681928) == pytest.approx(1.034e-7, rel=2e-3)
    assert table1.PAPER_TABLE_1[-1][4] == 1e-8
    # the first three rows agree with their printed angles
    for _, _, _, angle, pct in table1.PAPER_TABLE_1[:3]:
        assert table1.angle_error_pct(angle) == pytest.approx(pct, rel=0.05)


def test_every_k_of_eq_18_is_registered_with_its_order():
    from gear_harness.registry import get_method

    for k, name in paper.GEAR_K.items():
        method = get_method(name)
        assert method.capabilities.order == k and method.k == k


def test_every_stage_runs_only_built_in_methods():
    plugin = Euler()
    plugin.name = "my-plugin-euler"
    with registered(plugin):
        for stage in paper.STAGES:
            names = stage.method_names()
            assert "my-plugin-euler" not in names
            assert names == sorted(names) or stage.methods is not None
    pendulum = paper.WANG_WEN_2006.stage("pendulum").method_names()
    assert {*comparison.TABLE_1_METHODS.values(), *paper.GEAR_K.values(), "gear", "cvode-bdf"} <= set(pendulum)
    gear_pair = paper.WANG_WEN_2006.stage("gear-pair").method_names()
    assert "gear-k" in gear_pair and "gear-k2" not in gear_pair


def test_unknown_study_is_bad_input(capsys):
    assert main(["reproduce", "wang-wen-2007"]) == 2
    err = capsys.readouterr().err
    assert "wang-wen-2007" in err and "wang-wen-2006" in err


# ---------------------------------------------------------------------------------------------
# a small study, end to end
# ---------------------------------------------------------------------------------------------

SHORT = "pendulum:t_end=1.0"


def _small_study():
    stages = (
        reproduce.Stage("pendulum", (SHORT,), rtols=(1e-5, 1e-8), steps=(0.01, 0.001),
                        methods=("gear-k", "gear-k1", "gear-k2", "rk4", "instantaneous-linear", "state-space",
                                 "taylor", "taylor-2", "state-space-etd2", "euler", "gear", "scipy-rk45"),
                        why="a short pendulum", repeats=1, time_budget=0.05),
        reproduce.Stage("rober", ("rober",), rtols=(1e-4,), steps=(1e9,), methods=("gear", "euler", "scipy-radau"),
                        why="stiff", repeats=1, time_budget=0.05, max_steps=2000, time_limit=5.0),
    )
    return dataclasses.replace(paper.WANG_WEN_2006, name="small-study", stages=stages)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small study run once through the command line into a fresh store and results folder."""
    import gear_harness.studies.catalog as module

    tmp = tmp_path_factory.mktemp("study")
    study = _small_study()
    db = tmp / "study.sqlite"
    mp = pytest.MonkeyPatch()
    mp.chdir(tmp)
    mp.setattr(module, "studies", lambda: {study.name: study})
    mp.setattr(paper, "_figure3_part", lambda staged: paper._Part(["## Figure 3", ""]))
    mp.setattr(paper, "_trace_part", lambda staged: paper._Part(["## traces", ""]))
    try:
        assert main(["reproduce", study.name, "--db", str(db)]) == 0
        text = (tmp / "results" / study.name / "report.md").read_text()
        record = json.loads((tmp / "results" / study.name / "report.json").read_text())
        again = main(["reproduce", study.name, "--db", str(db)])
        yield {"tmp": tmp, "db": db, "text": text, "record": record, "again": again, "study": study}
    finally:
        mp.undo()


def test_the_report_has_table_1_every_k_and_the_verdicts(small):
    text = small["text"]
    for paper_name in comparison.TABLE_1_METHODS:
        assert f"| {paper_name} |" in text
    assert "### Every k of eq. 18" in text and "| 1 | `gear-k1` |" in text
    assert "## Verdict on each claim" in text
    assert "0.0958681928" in text and "1.03e-07" in text
    claims = [v["claim"] for v in small["record"]["verdicts"]]
    assert any("more precise" in c for c in claims) and any("stiff" in c for c in claims)
    for v in small["record"]["verdicts"]:
        assert v["verdict"] in (verdicts.HOLDS, verdicts.FAILS, verdicts.PARTLY, verdicts.UNTESTABLE, verdicts.UNSTABLE)
        assert v["robustness"]
    assert "wp-pendulum-peak.png" in small["record"]["files"]
    assert (small["tmp"] / "results" / "small-study" / "wp-pendulum-peak.png").stat().st_size > 1000


def test_the_findings_come_first_and_the_details_after_them(small):
    """Verdicts, Table 1, Figure 3 and each stage's summary, then what was run, the stages' tables and every row."""
    text = small["text"]
    headings = ("## Findings", "## Verdict on each claim", "## Table 1, reproduced", "## Figure 3",
                "## Summary of each stage", "### Summary: pendulum", "## What was run", "## Columns",
                "## Which method reaches a given precision", "## Stiff problems", "## All rows", "## Provenance")
    at = [text.index(h) for h in headings]
    assert at == sorted(at), [h for h, i in sorted(zip(headings, at), key=lambda item: item[1])]
    summary = text[text.index("## Summary of each stage"):text.index("## What was run")]
    assert "**The rule.**" in summary and summary.count("**The rule.**") == 1 and "- At rtol 1e-5: use `" in summary


def test_table_1_shows_both_readings_a_verdict_at_each_and_the_floor(small):
    """Each reading of the paper's Taylor and State space rows is a row of its own; the ratios to gear-k carry
    their bootstrap interval (the stages time each cell in interleaved rounds, so every row holds samples)."""
    text = small["text"]
    table = text[text.index("## Table 1, reproduced"):text.index("### Every k of eq. 18")]
    for reading in verdicts.READINGS:
        for paper_name, method in reading.methods.items():
            assert any(line.startswith(f"| {paper_name} |") and f"`{method}`" in line for line in table.splitlines())
        assert f"{reading.name} (" in table
    assert "**More precise at each reading**" in table and "**The floor of the peak-angle measurement.**" in table
    taylor = next(line for line in table.splitlines() if line.startswith("| Taylor method | order 4 |"))
    ratio = taylor.split(" | ")[7]
    assert re.fullmatch(r"[0-9.e+-]+ \[[0-9.e+-]+–[0-9.e+-]+\]", ratio), ratio
    assert "precision rank" in table


def test_failed_stiff_rows_are_shown_with_their_status(small):
    """euler on rober at h = 1e9 cannot solve it: its row is in the report with its status, not dropped."""
    text = small["text"]
    stiff = text[text.index("## Stiff problems"):]
    assert "`euler`" in stiff
    line = next(line for line in stiff.splitlines() if line.startswith("| `euler` |"))
    assert "| ok |" not in line


def test_a_second_reproduce_runs_nothing_and_writes_the_same_verdicts(small, capsys):
    assert small["again"] == 0
    record = json.loads((small["tmp"] / "results" / "small-study" / "report.json").read_text())
    assert record["verdicts"] == small["record"]["verdicts"]


def test_the_report_needs_the_rows(tmp_path):
    from gear_harness.store import Store, StoreError

    study = _small_study()
    with pytest.raises(StoreError, match="no results database"):
        reproduce.write_study_report(study, db=tmp_path / "missing.sqlite", results_dir=tmp_path)
    with Store(tmp_path / "empty.sqlite"):
        pass
    with pytest.raises(ValueError, match="no current rows"):
        reproduce.write_study_report(study, db=tmp_path / "empty.sqlite", results_dir=tmp_path)


# ---------------------------------------------------------------------------------------------
# Table 1, on rows made for it
# ---------------------------------------------------------------------------------------------


def _rows(*rows):
    base = {"status": "ok", "problem": "pendulum", "params": "{}", "rtol": math.nan, "h": math.nan}
    frame = pd.DataFrame([{**base, **r} for r in rows])
    frame["setting"] = [f"h={h:g}" if math.isfinite(h) else f"rtol={r:g}" for h, r in zip(frame["h"], frame["rtol"])]
    return frame


def test_comparable_row_is_the_loosest_tolerance_that_reaches_the_target():
    rows = _rows(*({"method": "cvode-bdf", "rtol": r, "peak_angle_pct_err": e}
                   for r, e in ((1e-4, 1e-3), (1e-8, 5e-9), (1e-10, 1e-10))))
    row, reached = table1.comparable_row(rows)
    assert reached and row["rtol"] == 1e-8
    row, reached = table1.comparable_row(rows, target=1e-12)
    assert not reached and row["rtol"] == 1e-10


def test_the_pendulum_text_is_computed_from_the_rows_parameters():
    """Period and exact angle from the rows' g, l, θ'(0), and the paper's note from its printed table."""
    from gear_harness.registry import get_problem

    frame = pd.DataFrame([{"params": json.dumps({"g": 9.8, "length": 1.0, "rate": 0.3, "t_end": 10.0})}])
    c = comparison.pendulum_constants(frame)
    assert c["period"] == pytest.approx(2.008243, abs=2e-6)
    assert c["exact"] == pytest.approx(get_problem("pendulum").qoi[0].exact, rel=1e-15)
    assert c["exact"] == pytest.approx(table1.PAPER_EXACT_ANGLE, abs=1e-14)
    longer = comparison.pendulum_constants(pd.DataFrame([{"params": json.dumps(
        {"g": 9.8, "length": 2.0, "rate": 0.3, "t_end": 10.0})}]))
    assert longer["period"] > c["period"] * 1.4
    note = table1.paper_table_note()
    assert "GEAR method (10.3 times its printed error)" in note and note.count("times its printed error") == 1

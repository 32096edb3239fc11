"""The solver comparison over a ladder of settings (harness/studies/ladder.py): the rule, the walk and its pick,
the interleaved timing, the recommendation with its ties, and one small real run."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from gear_harness.studies import dynamics, ladder
from gear_harness.studies.ladder import LadderMethod
from gear_harness.studies.sweep import SweepPoint, sweep_values


def _branch(values, amplitudes, regime="no impact"):
    return [SweepPoint(index=i, value=v, status="ok", amplitude=a, regime=regime, period=1, poincare_x=(1.2, 1.2),
                       poincare_v=(0.0, 0.0), wall_s=0.1, nfev=10, start_state=(1.0, 0.0), continued=i > 0)
            for i, (v, a) in enumerate(zip(values, amplitudes))]


#: a softening resonance (as in tests/test_dynamics.py): the up-sweep stays high until 0.8, the down-sweep jumps
#: up only at 0.6
VALUES = [0.5, 0.6, 0.7, 0.8, 0.9]
UP = _branch(VALUES, [0.1, 0.3, 0.6, 1.0, 0.1])
DOWN = list(reversed(_branch(list(reversed(VALUES)), [0.1, 0.12, 0.15, 0.3, 0.1])))
REFERENCE = (UP, DOWN)
#: a method's pair 3 % off in amplitude (fails the rule's 1 %), and one that misses the hysteresis
OFF = ([dataclasses.replace(p, amplitude=p.amplitude * 1.03) for p in UP], DOWN)
FLAT = (DOWN, DOWN)
WINDOW = ladder.comparison_window()


def fake_points_of(answers, asked):
    """A PointsOf that gives ``answers[(method, setting)]`` (default: the reference itself) and records what
    it was asked."""
    def points_of(specs):
        out = []
        for spec in specs:
            setting = spec.h if spec.h is not None else spec.rtol
            asked.append((spec.method, spec.restart_at_switches, setting))
            out.append(answers.get((spec.method, setting), REFERENCE))
        return out

    return points_of


def test_the_rule_names_each_reason_and_passes_the_reference_itself():
    assert ladder.rule_failures(ladder.compare_with_reference(REFERENCE, REFERENCE)) == []
    assert ladder.rule_failures(ladder.compare_with_reference(REFERENCE, OFF)) == ["amplitude off by 0.03"]
    flat = ladder.rule_failures(ladder.compare_with_reference(REFERENCE, FLAT))
    assert "2 jumps not found" in flat and any(r.startswith("amplitude off") for r in flat)
    wrong = ([dataclasses.replace(p, regime="single-sided impact") if p.value == 0.7 else p for p in UP], DOWN)
    assert ladder.rule_failures(ladder.compare_with_reference(REFERENCE, wrong)) == ["1 misclassified"]
    failed = ([dataclasses.replace(UP[0], status="failed")] + UP[1:], DOWN)
    assert "1 not solved" in ladder.rule_failures(ladder.compare_with_reference(REFERENCE, failed))
    assert "1 %" in ladder.rule_text() or "1%" in ladder.rule_text()


def test_a_method_whose_loosest_setting_fails_gets_its_next_and_no_tighter_one_is_run():
    methods = [LadderMethod("gear"), LadderMethod("rk4", fixed_step=True)]
    asked = []
    answers = {("gear", 1e-3): OFF, ("gear", 1e-4): FLAT, ("rk4", 0.1): FLAT}
    gear, rk4 = ladder.walk_ladders(methods, REFERENCE, fake_points_of(answers, asked), WINDOW)
    assert gear.pick.setting == 1e-5 and [r.setting for r in gear.rungs] == [1e-3, 1e-4, 1e-5]
    assert rk4.pick.setting == 0.05 and [r.passed for r in rk4.rungs] == [False, True]
    # rung by rung, both methods at once, and nothing past a method's pick
    assert asked == [("gear", False, 1e-3), ("rk4", False, 0.1), ("gear", False, 1e-4), ("rk4", False, 0.05),
                     ("gear", False, 1e-5)]
    table = "\n".join(ladder.ladder_table([gear, rk4]))
    assert "| gear | rtol 1e-3: amplitude off by 0.03; rtol 1e-4: " in table and "| **rtol 1e-5** |" in table
    assert "| rk4 | h 0.1: " in table and "| **h 0.05** |" in table


def test_a_method_passing_nowhere_is_said_so_and_not_recommended():
    methods = [LadderMethod("state-space", fixed_step=True), LadderMethod("cvode-bdf")]
    answers = {("state-space", h): OFF for h in ladder.FIXED_STEPS}
    never, cvode = ladder.walk_ladders(methods, REFERENCE, fake_points_of(answers, []), WINDOW)
    assert never.pick is None and len(never.rungs) == len(ladder.FIXED_STEPS) and never.unfinished is None
    assert "| state-space |" in "\n".join(ladder.ladder_table([never])) and "passes nowhere" in \
        "\n".join(ladder.ladder_table([never]))
    timing = ladder.time_picks([("cvode-bdf", cvode.pick.spec)], [("up", 0, 0.5, None)], rounds=3,
                               solve=lambda spec, point: (1.0, "ok"))
    text = "\n".join(ladder.recommendation([never, cvode], timing))
    assert "**cvode-bdf at rtol 1e-3**" in text
    assert "Passing nowhere on its ladder (not recommended): state-space." in text
    assert "ties" not in text
    nobody = "\n".join(ladder.recommendation([never], None))
    assert nobody.startswith("No method passes the rule at any setting")


def test_an_unfinished_rung_stops_the_walk_and_the_stored_form_refuses_it():
    asked = []
    (gear,) = ladder.walk_ladders([LadderMethod("gear")], REFERENCE,
                                  fake_points_of({("gear", 1e-3): OFF, ("gear", 1e-4): None}, asked), WINDOW)
    assert gear.pick is None and gear.unfinished == 1e-4 and len(asked) == 2


def _timed(walls):
    """time_picks with a fake solve whose seconds are ``walls[label]`` round after round, and its call order."""
    calls = []
    seconds = {label: iter(values) for label, values in walls.items()}
    specs = {label: LadderMethod("cvode-bdf").spec(rtol, WINDOW)
             for label, rtol in zip(walls, ladder.ADAPTIVE_RTOLS)}
    by_key = {spec.key: label for label, spec in specs.items()}

    def solve(spec, point):
        label = by_key[spec.key]
        calls.append(label)
        return (0.0 if len(calls) <= len(walls) else next(seconds[label])), "ok"  # the warm-ups: 0

    timing = ladder.time_picks(list(specs.items()), [("up", 0, 0.5, None)], rounds=len(next(iter(walls.values()))),
                               solve=solve)
    return timing, calls


def test_the_timing_interleaves_every_pick_in_each_round_after_one_warm_up_each():
    timing, calls = _timed({"a": [1.0, 1.1, 1.2], "b": [2.0, 2.1, 2.2]})
    assert calls == ["a", "b"] + ["a", "b"] * 3
    assert timing["samples"] == {"a": [1.0, 1.1, 1.2], "b": [2.0, 2.1, 2.2]} and timing["thread_limit"] == 1
    assert json.loads(json.dumps(timing)) == timing  # stored as JSON


def test_a_tie_is_said_and_a_clear_winner_is_not_a_tie():
    assert ladder.is_tie([1.0, 1.0, 1.0], [1.03, 1.04, 1.02])  # within TIE_FLOOR
    assert ladder.is_tie([1.0, 1.3, 1.0], [1.2, 1.25, 1.2])  # round 2: no slower than the best
    assert not ladder.is_tie([1.0, 1.1, 1.0], [1.5, 1.6, 1.4])
    methods = [LadderMethod("cvode-bdf"), LadderMethod("gear"), LadderMethod("rk4", fixed_step=True)]
    outcomes = ladder.walk_ladders(methods, REFERENCE, fake_points_of({}, []), WINDOW)
    walls = {"cvode-bdf": [1.0, 1.3, 1.0], "gear": [1.2, 1.25, 1.2], "rk4": [3.0, 3.0, 3.0]}
    timing = {"schema": ladder.TIMING_SCHEMA, "host": "h", "when": "now", "rounds": 3, "thread_limit": 1,
              "points": [["up", 0, 0.5, None]], "specs": {o.method.label: o.pick.spec.key for o in outcomes},
              "samples": walls}
    text = "\n".join(ladder.recommendation(outcomes, timing))
    assert "**cvode-bdf at rtol 1e-3**" in text and "it **ties** with gear at rtol 1e-3 (1.20×)" in text
    assert "rk4 at h 0.1 (" not in text  # 3× slower in every round: no tie
    assert "| 3 | rk4, h 0.1 | 3 (3 … 3) | 3.00 |  |" in text
    # timed for other picks (a walk that changed since): not used
    stale = {**timing, "specs": {**timing["specs"], "gear": "another spec"}}
    assert "not timed" not in "\n".join(ladder.recommendation(outcomes, timing))
    assert "timed for other picks" in "\n".join(ladder.recommendation(outcomes, stale))


def test_every_rung_sweeps_the_reference_values_and_restarted_forms_have_their_plain_one():
    values = sweep_values(ladder.reference_specs()[0])
    for m in ladder.LADDER_METHODS:
        for setting in m.settings:
            assert sweep_values(m.spec(setting, WINDOW)) == values, (m.label, setting)
    labels = [m.label for m in ladder.LADDER_METHODS]
    assert len(set(labels)) == len(labels)
    assert all(label.removesuffix(ladder.RESTARTED) in labels for label in labels if ladder.RESTARTED in label)
    with pytest.raises(ValueError, match="not on its ladder"):
        LadderMethod("rk4", fixed_step=True).spec(0.03, WINDOW)


def test_the_restart_table_pairs_each_method_with_its_restarted_form():
    def result(amplitude, wall, nfev, misclassified=0):
        return {"amplitude": {"up": amplitude, "down": amplitude / 2}, "wall": wall, "nfev": nfev,
                "misclassified": misclassified}

    results = {"gear": result(0.02, 10.0, 1000, 3), "gear" + ladder.RESTARTED: result(0.001, 15.0, 1500),
               "rk4": result(0.1, 1.0, 10)}
    rows = [line for line in ladder.restart_part(results) if line.startswith("| gear")]
    assert rows == ["| gear | 0.02 → 0.001 | 3 → 0 | 10.0 → 15.0 (1.5×) | 1000 → 1500 (1.5×) |"]
    assert ladder.restart_part({"rk4": result(0.1, 1.0, 10)}) == []


def test_a_small_real_ladder_runs_resumes_times_and_reports(tmp_path):
    db = tmp_path / "sweeps.sqlite"
    window = dataclasses.replace(WINDOW, start=0.6, stop=0.7, step=0.05, settle_periods=10, measured_periods=8)
    methods = [LadderMethod("scipy-dop853"), LadderMethod("rk4", fixed_step=True)]
    outcomes = ladder.run_ladder(db, methods=methods, window=window, omegas=(0.65,), rounds=2)
    assert all(o.unfinished is None for o in outcomes) and all(o.rungs for o in outcomes)
    timing = json.loads(ladder.timing_path(db).read_text())
    picked = [o.method.label for o in outcomes if o.pick is not None]
    assert sorted(timing["samples"]) == sorted(picked)
    assert all(len(s) == 2 and all(math.isfinite(x) and x > 0 for x in s) for s in timing["samples"].values())
    reference, stored, again = ladder.stored_ladder(db, methods, window)
    assert [o.rungs for o in stored] == [o.rungs for o in outcomes] and again == timing
    text = "\n".join(ladder.comparison_part(reference, stored, again, window))
    assert "**The rule**" in text and "loosest passing setting" in text
    assert "**For a gear engineer**" in text or "passes nowhere" in text
    # the report refuses a store without the comparison
    with pytest.raises(ValueError, match="gear-harness dynamics"):
        ladder.stored_ladder(tmp_path / "empty.sqlite", methods, window)


def test_the_report_module_keeps_no_comparison_of_its_own():
    assert not hasattr(dynamics, "COMPARED") and not hasattr(dynamics, "compare_with_reference")


def test_the_timing_reports_each_round_after_every_pick_has_run_in_it():
    seen = []
    calls = []

    def solve(spec, point):
        calls.append(spec.key)
        return 1.0, "ok"

    spec = LadderMethod("cvode-bdf").spec(1e-4, WINDOW)
    ladder.time_picks([("a", spec), ("b", spec.reversed())], [("up", 0, 0.5, None)], rounds=3, solve=solve,
                      on_round=lambda done, rounds: seen.append((done, rounds, len(calls))))
    # before the warm-ups; then after each round, once both picks have solved in it (2 warm-ups + 2 a round)
    assert seen == [(0, 3, 0), (1, 3, 4), (2, 3, 6), (3, 3, 8)]

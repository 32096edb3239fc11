"""The verdict rules of harness/studies/verdicts.py (and harness/studies/comparison.py) on rows made for them: the
tie band, work beside time, like with like, the robustness on resampled timings, and the floor of the peak-angle
measurement.

Each rule is fed a few synthetic rows (the columns it reads); the times are moved inside the tie band (the verdict
must not change) and out of it (it must), and rows whose timing samples straddle the band must come out unstable.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy.interpolate import CubicHermiteSpline

from gear_harness.studies import comparison
from gear_harness.studies import verdicts as v

PENDULUM = json.dumps({"g": 9.8, "length": 1.0, "rate": 0.3, "t_end": 10.0})


def rows(*specs: dict) -> pd.DataFrame:
    """Rows with the store's columns the rules read; each spec overrides the defaults."""
    base = {"status": "ok", "problem": "pendulum", "params": PENDULUM, "rtol": math.nan, "h": math.nan,
            "nfev": 1000.0, "njev": math.nan, "nlu": math.nan, "nsteps": 100.0, "wall_median": 1.0,
            "err_final": 1e-6, "wall_samples": None}
    frame = pd.DataFrame([{**base, **s} for s in specs])
    frame["setting"] = [f"h={h:g}" if math.isfinite(h) else f"rtol={r:g}" for h, r in zip(frame["h"], frame["rtol"])]
    return frame


def samples(*walls: float) -> str:
    return json.dumps(list(walls))


# ---------------------------------------------------------------------------------------------
# the tie band and work beside time
# ---------------------------------------------------------------------------------------------


def test_tie_ranks_share_a_rank_within_the_band_of_the_group_leader():
    assert comparison.tie_ranks([1.0, 1.5, 3.0, 10.0]) == [1, 1, 3, 4]
    assert comparison.tie_ranks([3.0, 1.0, 1.9]) == [3, 1, 1]  # 3.0 > 2 × 1.0: a new group, ranked after the two
    assert comparison.tie_ranks([1.0, math.nan]) == [1, 2]


def test_a_time_lead_counts_only_beyond_the_band_and_when_the_rhs_calls_bear_it_out():
    a = {"wall_median": 1.0, "nfev": 1000}
    assert v.contest(a, {"wall_median": 1.9, "nfev": 1000}).outcome == comparison.TIE
    assert v.contest(a, {"wall_median": 2.1, "nfev": 1000}).outcome == v.WIN
    assert v.contest({"wall_median": 2.1, "nfev": 1000}, a).outcome == v.LOSS
    # faster, but with more than twice the rhs calls: the lead is not borne out by the work
    assert v.contest({"wall_median": 1.0, "nfev": 5000}, {"wall_median": 2.1, "nfev": 1000}).outcome == comparison.TIE
    assert v.contest(a, {"wall_median": math.nan, "nfev": 10}).outcome == comparison.TIE  # not timed
    assert v.contest({"wall_median": 1.0, "nfev": None}, {"wall_median": 2.1, "nfev": 1}).outcome == v.WIN


def table(rival_wall: float, gear_nfev: float = 10000.0) -> pd.DataFrame:
    """Table 1 at h = 0.001: gear-k (1 s, reaching every peak-angle target) and the paper's other rows at
    ``rival_wall`` s (reaching only 1e-4 %)."""
    gear = {"method": "gear-k", "h": 0.001, "peak_angle_pct_err": 1e-11, "wall_median": 1.0, "nfev": gear_nfev}
    others = ({"method": m, "h": 0.001, "peak_angle_pct_err": 1e-6, "wall_median": rival_wall, "nfev": 20000.0}
              for m in ("instantaneous-linear", "taylor", "state-space", "taylor-2", "state-space-etd2"))
    return rows(gear, *others)


@pytest.mark.parametrize("inside", [1.12, 1.33, 1.9])
def test_efficiency_does_not_hold_on_a_lead_inside_the_band(inside):
    """The committed rows: gear-k 1.12× and 1.33× ahead of the paper's rows (the old rule said "partly")."""
    verdict = v.verdict_efficiency(table(inside))
    assert verdict.verdict == v.FAILS
    assert "tie (time within 2×" in verdict.evidence


def test_efficiency_changes_when_the_lead_leaves_the_band():
    assert v.verdict_efficiency(table(2.5)).verdict == v.HOLDS
    # the same lead with gear-k needing more than twice the rhs calls of each rival: not more efficient
    assert v.verdict_efficiency(table(2.5, gear_nfev=50000.0)).verdict == v.FAILS


def test_efficiency_cannot_be_tested_without_every_paper_row_timed():
    """A missing rival or an untimed row is no win for gear-k and no loss either."""
    without = table(2.5)
    without = without[without["method"] != "taylor-2"]
    verdict = v.verdict_efficiency(without)
    assert verdict.verdict == v.UNTESTABLE and "no ok row: taylor-2" in verdict.evidence
    untimed = table(2.5)
    untimed.loc[untimed["method"] == "gear-k", "wall_median"] = math.nan
    verdict = v.verdict_efficiency(untimed)
    assert verdict.verdict == v.UNTESTABLE and "not timed: gear-k" in verdict.evidence


def test_efficiency_is_partly_when_gear_wins_the_table_but_another_method_reaches_a_target_faster():
    faster = {"method": "scipy-lsoda", "rtol": 1e-8, "peak_angle_pct_err": 1e-5, "wall_median": 0.1, "nfev": 500.0}
    frame = pd.concat([table(2.5), rows(faster)], ignore_index=True)
    verdict = v.verdict_efficiency(frame)
    assert verdict.verdict == v.PARTLY and "`scipy-lsoda`" in verdict.evidence
    labels = [r.label for r in verdict.ratios]
    assert "state-space / gear-k at h = 0.001" in labels and "0.0001 %: the fastest other method / Gear's fastest" \
        in labels


# ---------------------------------------------------------------------------------------------
# robustness on resampled timings
# ---------------------------------------------------------------------------------------------


def large(rk45_walls: list[float]) -> pd.DataFrame:
    """The large problem: gear at 1 s (five samples alike) and scipy-rk45, another family, at ``rk45_walls``."""
    return rows({"method": "gear", "rtol": 1e-6, "wall_median": 1.0, "wall_samples": samples(*[1.0] * 5),
                 "problem": "brusselator-2d", "params": json.dumps({"N": 32})},
                {"method": "scipy-rk45", "rtol": 1e-6, "wall_median": float(np.median(rk45_walls)),
                 "wall_samples": samples(*rk45_walls), "problem": "brusselator-2d", "params": json.dumps({"N": 32}),
                 "nfev": 20000.0})


def test_a_verdict_whose_resamples_straddle_the_band_is_unstable_with_both_outcomes():
    verdict = v.robust(v.verdict_large, large([1.5, 1.7, 1.9, 2.0, 2.1, 2.3, 2.6]))
    assert verdict.verdict == v.UNSTABLE
    words = dict(verdict.outcomes)
    assert set(words) == {v.HOLDS, v.PARTLY} and min(words.values()) > v.UNSTABLE_SHARE
    assert sum(words.values()) == pytest.approx(1.0)
    assert verdict.word.startswith("unstable (") and "holds" in verdict.word and "partly" in verdict.word
    (ratio,) = verdict.ratios
    assert ratio.spread.low < 2.0 < ratio.spread.high  # the interval straddles the band


def test_a_verdict_whose_resamples_stay_on_one_side_is_stable():
    inside = v.robust(v.verdict_large, large([1.3, 1.4, 1.5, 1.6, 1.7]))
    assert inside.verdict == v.PARTLY and inside.robustness.startswith("stable: partly in 100.0%")
    outside = v.robust(v.verdict_large, large([2.6, 2.8, 3.0, 3.2, 3.4]))
    assert outside.verdict == v.HOLDS and outside.robustness.startswith("stable")
    (ratio,) = outside.ratios
    assert 2.6 <= ratio.spread.low <= 3.0 <= ratio.spread.high <= 3.4


def test_rows_without_timing_samples_cannot_be_resampled():
    frame = large([3.0]).assign(wall_samples=None)
    verdict = v.robust(v.verdict_large, frame)
    assert verdict.verdict == v.HOLDS and verdict.robustness.startswith("robustness not measured")
    assert not verdict.ratios[0].spread.measured


def test_the_resamples_are_the_same_every_time():
    frame = large([1.5, 1.7, 1.9, 2.0, 2.1, 2.3, 2.6])
    assert v.robust(v.verdict_large, frame) == v.robust(v.verdict_large, frame)


def test_a_rule_that_compares_no_times_says_so_and_its_record_is_json():
    verdict = v.verdict_order({k: float(k) for k in v.GEAR_K})
    assert verdict.robustness == v.NOT_TIMED
    record = v.robust(v.verdict_large, large([1.5, 1.7, 1.9, 2.0, 2.1, 2.3, 2.6])).record()
    assert json.loads(json.dumps(record, allow_nan=False))["verdict"] == v.UNSTABLE


def test_order_holds_within_the_slack_of_every_k_and_poly7_follows_the_distance():
    measured = {1: 1.02, 2: 2.1, 3: 2.95, 4: 3.85, 5: 5.1, 6: 5.8}
    assert v.verdict_order(measured).verdict == v.HOLDS
    half = v.verdict_order({**measured, 2: 2.6})
    assert half.verdict == v.PARTLY and "k = 2" in half.evidence
    missing = v.verdict_order({k: o for k, o in measured.items() if k != 5})
    assert missing.verdict == v.PARTLY and "k = 5" in missing.evidence
    assert v.verdict_order({}).verdict == v.UNTESTABLE
    # one k measured and right, the others not measured: partly, not "does not hold"
    assert v.verdict_order({4: 4.0}).verdict == v.PARTLY
    assert v.verdict_order({k: 0.5 for k in measured}).verdict == v.FAILS
    assert [v.verdict_poly7(d, "x").verdict for d in (0.01, 0.1, 0.5, None)] == [v.HOLDS, v.PARTLY, v.FAILS,
                                                                                 v.UNTESTABLE]


# ---------------------------------------------------------------------------------------------
# stiff: like with like
# ---------------------------------------------------------------------------------------------


def stiff(*extra: dict) -> dict[str, pd.DataFrame]:
    """Robertson: gear-k solves it at h = 1e7 where rk4 diverges, gear at rtol 1e-4 where scipy-rk45 fails."""
    base = ({"method": "gear-k", "h": 1e7, "err_final": 1e-3, "nfev": 2e4},
            {"method": "rk4", "h": 1e7, "status": "diverged", "err_final": math.nan},
            {"method": "gear", "rtol": 1e-4, "err_final": 1e-4, "nfev": 700.0},
            {"method": "scipy-rk45", "rtol": 1e-4, "status": "failed", "err_final": math.nan})
    return {"rober": rows(*({**r, "problem": "rober", "params": "{}"} for r in (*base, *extra)))}


def test_stiff_holds_when_gear_solves_each_setting_and_no_method_of_its_kind_does():
    assert v.verdict_stiff(stiff()).verdict == v.HOLDS
    # an implicit adaptive code solving it too is a property of implicit methods, not a rival of the explicit kind
    radau = {"method": "scipy-radau", "rtol": 1e-4, "err_final": 1e-5}
    verdict = v.verdict_stiff(stiff(radau))
    assert verdict.verdict == v.HOLDS and "Other implicit adaptive codes solve them too: `scipy-radau`" in \
        verdict.evidence


def test_a_fixed_step_rival_that_solves_at_the_same_h_flips_the_stiff_claim():
    """instantaneous-linear solving rober at h = 1e7 with many more rhs calls: the old rule (≥ 10× the rhs calls
    of the adaptive gear) dismissed it; like with like it is a fixed-step method that solves it at gear-k's h."""
    linear = {"method": "instantaneous-linear", "h": 1e7, "err_final": 6e-3, "nfev": 2e4}
    verdict = v.verdict_stiff(stiff(linear))
    assert verdict.verdict == v.PARTLY
    assert "rober h=1e+07: `gear-k` solves it; of 2 others solved by `instantaneous-linear`" in verdict.evidence
    # at an h where gear-k did not run, it is compared with nothing
    assert v.verdict_stiff(stiff({**linear, "h": 1e6})).verdict == v.HOLDS


def test_stiff_does_not_hold_when_gear_solves_no_setting():
    failing = stiff()["rober"].assign(err_final=[1.0, math.nan, 1.0, math.nan])
    assert v.verdict_stiff({"rober": failing}).verdict == v.FAILS
    assert v.verdict_stiff({}).verdict == v.UNTESTABLE


def test_an_adaptive_explicit_rival_that_solves_at_the_same_rtol_flips_it():
    rk45 = stiff()["rober"].assign(status=["ok", "diverged", "ok", "ok"], err_final=[1e-3, math.nan, 1e-4, 1e-3])
    verdict = v.verdict_stiff({"rober": rk45})
    assert verdict.verdict == v.PARTLY and "solved by `scipy-rk45`" in verdict.evidence


# ---------------------------------------------------------------------------------------------
# large: other families
# ---------------------------------------------------------------------------------------------


def test_large_without_a_method_of_another_family_cannot_be_tested():
    """Only BDF codes (the old stage): whether gear keeps up with CVODE says nothing of BDF suiting large systems."""
    bdf = rows({"method": "gear", "rtol": 1e-6, "wall_median": 1.0, "params": json.dumps({"N": 32})},
               {"method": "cvode-bdf-spgmr", "rtol": 1e-6, "wall_median": 0.6, "params": json.dumps({"N": 32})},
               {"method": "scipy-lsoda", "rtol": 1e-6, "status": "timeout", "err_final": math.nan,
                "params": json.dumps({"N": 32})})
    verdict = v.verdict_large(bdf)
    assert verdict.verdict == v.UNTESTABLE and "`scipy-lsoda` (Adams/BDF switching) timeout" in verdict.evidence
    assert "n = 2048" in verdict.evidence


@pytest.mark.parametrize("rk45, nfev, expected", [(3.0, 20000.0, v.HOLDS), (1.5, 20000.0, v.PARTLY),
                                                   (0.4, 1500.0, v.FAILS), (0.4, 20000.0, v.PARTLY)])
def test_large_follows_gear_against_the_other_families(rk45, nfev, expected):
    """The last: faster than gear, but with 20× its rhs calls, a lead the work does not bear out (a tie)."""
    assert v.verdict_large(large([rk45]).assign(nfev=[1000.0, nfev])).verdict == expected


def test_large_fails_when_gear_does_not_solve_it():
    assert v.verdict_large(large([3.0]).assign(status=["failed", "ok"])).verdict == v.FAILS


# ---------------------------------------------------------------------------------------------
# work to reach an accuracy
# ---------------------------------------------------------------------------------------------


def implicit(gear_scale: float) -> dict[str, pd.DataFrame]:
    """Four implicit methods on one stiff problem at two tolerances; gear's counts times ``gear_scale``; gear takes
    the fewest rhs calls per step whatever the scale (many cheap steps)."""
    specs = []
    for method, nfev, njev, nlu, nsteps in (("scipy-bdf", 2000, 40, 200, 500), ("scipy-radau", 4000, 80, 400, 300),
                                            ("cvode-bdf", 2200, 44, 220, 600)):
        specs += [{"method": method, "rtol": r, "err_final": e, "nfev": nfev * f, "njev": njev * f, "nlu": nlu * f,
                   "nsteps": nsteps * f} for r, e, f in ((1e-4, 1e-4, 1), (1e-7, 1e-7, 3))]
    specs += [{"method": "gear", "rtol": r, "err_final": e, "nfev": 1000 * gear_scale * f, "njev": 20 * gear_scale * f,
               "nlu": 100 * gear_scale * f, "nsteps": 100000 * f} for r, e, f in ((1e-4, 1e-4, 1), (1e-7, 1e-7, 3))]
    return {"rober": rows(*({**s, "problem": "rober", "params": "{}"} for s in specs))}


def test_work_holds_only_when_gear_needs_less_than_half_of_most_others_on_every_count():
    assert v.verdict_work_per_step(implicit(0.5)).verdict == v.HOLDS
    # within the band of the others: a tie, not "fewer", although its rhs calls per step are the lowest
    assert v.verdict_work_per_step(implicit(1.5)).verdict == v.FAILS
    verdict = v.verdict_work_per_step(implicit(0.5))
    assert "rober to 1e-06, nfev: gear " in verdict.evidence and "under 1/2 of 3 of the 3 others" in verdict.evidence
    assert verdict.robustness == v.NOT_TIMED


# ---------------------------------------------------------------------------------------------
# precision and the floor of the peak-angle measurement
# ---------------------------------------------------------------------------------------------


def pendulum_at_table_step(errors: dict[str, float]) -> pd.DataFrame:
    return rows(*({"method": m, "h": v.TABLE_STEP, "peak_angle_pct_err": e} for m, e in errors.items()))


def test_the_floor_is_the_interpolants_error_at_the_peak():
    """peak_floor at h = 0.001 against the cubic Hermite interpolant of the exact solution: its error at the first
    peak is what the formula says (the round-off term is smaller there)."""
    from gear_harness.registry import get_problem

    problem = get_problem("pendulum")
    c = v.pendulum_constants(pendulum_at_table_step({"rk4": 1e-9}))
    h, peak = v.TABLE_STEP, c["period"] / 4.0
    t0 = math.floor(peak / h) * h
    ts = np.array([t0, t0 + h])
    ys = problem.reference.solution(ts)
    spline = CubicHermiteSpline(ts, ys, np.array([problem.rhs(t, y) for t, y in zip(ts, ys)]), axis=0)
    measured = abs(float(spline(peak)[0]) - c["exact"]) / c["exact"] * 100.0
    floor = v.peak_floor(pd.Series({"h": h}), c)
    assert floor == pytest.approx(measured, rel=0.05)
    assert 1e-12 < floor < 2e-12  # ≈ 1.2e-15 rad
    assert v.peak_floor(pd.Series({"h": h}), {**c, "exact": math.nan}) == 0.0


def test_errors_below_the_floor_are_tied_in_table_1():
    from gear_harness.studies import table1

    four = {"taylor": 2.9e-13, "adams": 3.6e-13, "state-space": 1.4e-12, "rk4": 2.0e-12}
    ranks = table1.precision_ranks(pendulum_at_table_step({**four, "gear-k": 2.9e-11, "euler": 0.25}))
    assert {ranks[m] for m in four} == {"1="}
    assert ranks["gear-k"] == "5" and ranks["euler"] == "6"
    # their order among themselves is the measurement's: swapping their errors changes no rank
    swapped = dict(zip(four, reversed(list(four.values()))))
    assert table1.precision_ranks(pendulum_at_table_step({**swapped, "gear-k": 2.9e-11, "euler": 0.25})) == ranks


def test_an_error_below_the_floor_does_not_beat_gear_within_the_band_of_it():
    """gear-k at 2e-12 % (within 2× of the 1.3e-12 % floor) and taylor at 3e-13 %: the old rule (plain 2×) called
    taylor more precise; below the floor they are tied."""
    four = {"gear-k": 2e-12, "taylor": 3e-13, "state-space": 1e-7, "instantaneous-linear": 1e-6}
    assert v.verdict_precision(pendulum_at_table_step(four)).verdict == v.HOLDS
    further = {**four, "gear-k": 1e-11}
    verdict = v.verdict_precision(pendulum_at_table_step(further))
    assert verdict.verdict == v.FAILS and "`taylor` 3e-13 % (below the floor)" in verdict.evidence


def test_precision_is_judged_at_each_reading():
    errors = {"gear-k": 2.9e-11, "instantaneous-linear": 3.8e-7, "taylor": 2.9e-13, "state-space": 1.4e-12,
              "taylor-2": 2.3e-7, "state-space-etd2": 4.7e-7, "rk4": 2e-12}
    order_4, order_2 = (v.verdict_precision(pendulum_at_table_step(errors), r) for r in v.READINGS)
    assert order_4.verdict == v.FAILS
    assert order_2.verdict == v.PARTLY  # only methods outside the order-2 reading's rows (taylor, rk4, …) beat it
    assert "order 2" in order_2.claim and "taylor-2" in order_2.claim
    without = {m: e for m, e in errors.items() if m != "taylor-2"}
    missing = v.verdict_precision(pendulum_at_table_step(without), v.READINGS[1])
    assert missing.verdict == v.UNTESTABLE and "taylor-2" in missing.evidence


def test_adaptivity_follows_how_many_traces_adapt():
    from types import SimpleNamespace

    def trace(adapts: bool):
        h = [1e-3, 1e-1, 1.0] if adapts else [0.1, 0.1, 0.1]
        return SimpleNamespace(problem="p", status="ok", h=h, orders=(1, 2) if adapts else (1,), order_changes=1,
                               nsteps=3)

    assert v.verdict_adaptivity([trace(True), trace(True)]).verdict == v.HOLDS
    assert v.verdict_adaptivity([trace(True), trace(False)]).verdict == v.PARTLY
    assert v.verdict_adaptivity([trace(False), trace(False)]).verdict == v.FAILS


@pytest.mark.parametrize(("flips", "unstable"), [(10, False), (11, True)])
def test_a_verdict_replaced_in_exactly_the_unstable_share_of_resamples_stays(flips, unstable):
    """"Unstable" is replaced in *more than* UNSTABLE_SHARE of the draws: 10 of 200 (5 %) is stable, 11 is not
    (1 − 190/200 is 0.050000000000000044 in floating point, which once made 10 of 200 unstable)."""
    calls = []

    def rule(frame):
        calls.append(None)
        replaced = 1 < len(calls) <= 1 + flips  # the first call is on the medians, then one per draw
        return v.Verdict("c", "w", "e", v.FAILS if replaced else v.HOLDS, "r")

    verdict = v.robust(rule, large([1.5, 1.7, 1.9]), draws=200)
    assert len(calls) == 201
    assert (verdict.verdict == v.UNSTABLE) is unstable

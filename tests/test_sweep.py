"""Frequency-response sweeps (gear_harness.studies.sweep): classification kernels on synthetic signals, continuation,
a short real sweep that resumes from its store, bad input, and jump detection on synthetic branches."""

from __future__ import annotations

import dataclasses
import math
import sqlite3

import numpy as np
import pytest

from gear_harness.sqlite_file import StoreError
from gear_harness.studies import sweep
from gear_harness.studies.sweep import (
    DOUBLE_SIDED,
    NO_IMPACT,
    SINGLE_SIDED,
    SweepPoint,
    SweepSpec,
    SweepStore,
    classify_response,
    contact_regime,
    detect_jumps,
    response_period,
    run_sweep,
)

N = 64  # points per forcing period of the synthetic signals
PERIODS = 16


def window(signal, periods=PERIODS, n=N):
    """x and x' of ``signal(θ)`` (θ = Ω τ, one forcing period = 2π) on the classifier's grid."""
    theta = 2 * math.pi * np.arange(periods * n + 1) / n
    x = signal(theta)
    return x, np.gradient(x, theta)


# -- the classification kernels --------------------------------------------------------------------


def test_a_sine_has_its_amplitude_rms_and_mean():
    x, v = window(lambda th: 1.5 + 0.3 * np.sin(th))
    s = classify_response(x, v, N)
    assert s.amplitude == pytest.approx(0.3, rel=1e-3)
    assert s.rms == pytest.approx(0.3 / math.sqrt(2), rel=1e-6)
    assert s.mean == pytest.approx(1.5, abs=1e-12)
    assert (s.min, s.max) == pytest.approx((1.2, 1.8), rel=1e-3)
    assert s.regime == NO_IMPACT and s.period == 1
    assert len(s.poincare_x) == PERIODS + 1


@pytest.mark.parametrize(("offset", "regime"), [(1.31, NO_IMPACT), (1.2, SINGLE_SIDED), (0.0, SINGLE_SIDED),
                                                (-0.8, DOUBLE_SIDED)])
def test_contact_regime(offset, regime):
    x, _ = window(lambda th: offset + 0.3 * np.sin(th))
    assert contact_regime(x) == regime


def test_a_response_of_two_forcing_periods_has_period_2():
    x, v = window(lambda th: 1.5 + 0.3 * np.sin(th) + 0.1 * np.sin(th / 2))
    assert classify_response(x, v, N).period == 2


def test_a_period_3_response_is_found_as_3():
    x, v = window(lambda th: 1.5 + 0.3 * np.sin(th) + 0.1 * np.cos(th / 3), periods=18)
    assert classify_response(x, v, N).period == 3


def test_a_quasi_periodic_response_is_not_periodic():
    x, v = window(lambda th: 1.5 + 0.3 * np.sin(th) + 0.1 * np.sin(math.sqrt(2) * th))
    summary = classify_response(x, v, N)
    assert summary.period is None
    point = SweepPoint(index=0, value=1.0, status="ok", period=summary.period)
    assert point.period_label == "not periodic"


def test_the_period_tolerance_is_relative_to_the_peak_to_peak():
    px = 1.0 + 1e-4 * (-1.0) ** np.arange(20)  # alternates by 2e-4 of a peak-to-peak of 1
    pv = np.zeros(20)
    assert response_period(px, pv, tol=1e-3, x_scale=1.0, v_scale=1.0) == 1
    assert response_period(px, pv, tol=1e-5, x_scale=1.0, v_scale=1.0) == 2


# -- the spec --------------------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "named"), [
    ({"start": 0.6, "stop": 0.7, "step": 0.0}, "step=0.0"),
    ({"start": 0.7, "stop": 0.6, "step": 0.05}, "start=0.7"),
    ({"start": 0.6, "stop": 0.7, "step": 0.05, "direction": "down"}, "start=0.6"),
    ({"start": 0.6, "stop": 0.7, "step": 0.05, "direction": "sideways"}, "sideways"),
    ({"start": 0.6, "stop": 0.7, "step": 0.05, "fixed": {"x0": 1.0}}, "x0"),
])
def test_bad_specs_name_the_bad_value(kwargs, named):
    with pytest.raises(ValueError, match=named):
        SweepSpec(**kwargs)


def test_an_unknown_parameter_is_named_with_the_allowed_ones():
    with pytest.raises(ValueError, match="'Omegaa'.*allowed: .*Omega"):
        run_sweep(SweepSpec(0.6, 0.7, 0.05, parameter="Omegaa"))
    with pytest.raises(ValueError, match="zetta"):
        run_sweep(SweepSpec(0.6, 0.7, 0.05, fixed={"zetta": 0.1}))


def test_values_and_the_reversed_sweep_share_their_numbers():
    up = SweepSpec(0.4, 0.5, 0.02)
    assert up.values() == (0.4, 0.42, 0.44, 0.46, 0.48, 0.5)
    down = up.reversed()
    assert down.direction == "down" and down.values() == up.values()[::-1]
    assert up.key != down.key and up.key == SweepSpec(0.4, 0.5, 0.02).key


# -- real sweeps -----------------------------------------------------------------------------------

SHORT = {"settle_periods": 10, "measured_periods": 4, "method": "scipy-dop853", "rtol": 1e-6}


@pytest.mark.parametrize("backlash", ["exact", "poly7"])
def test_a_short_sweep_is_resumable_point_by_point(tmp_path, backlash):
    spec = SweepSpec(0.6, 0.7, 0.05, fixed={"backlash": backlash}, **SHORT)
    db = tmp_path / "sweeps.sqlite"
    whole = run_sweep(spec)
    assert [p.value for p in whole] == [0.6, 0.65, 0.7]
    assert all(p.ok for p in whole), [p.message for p in whole]
    assert all(p.regime is not None and p.amplitude > 0 and p.nfev > 0 for p in whole)
    # the last Poincaré sample is the end state: the span is whole forcing periods
    assert all(len(p.poincare_x) == 5 and p.poincare_x[-1] == p.end_state[0] for p in whole)

    class Stop(Exception):
        pass

    def stop_after_two(point):
        if point.index == 1:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(spec, db=db, on_point=stop_after_two)
    with SweepStore(db) as store:
        assert [p.index for p in store.points(spec)] == [0, 1]
        assert store.specs() == [spec]
    solved = []
    resumed = run_sweep(spec, db=db, on_point=solved.append)
    assert [p.index for p in solved] == [2]  # one solve, not three
    assert [dataclasses.replace(p, wall_s=0.0) for p in resumed] == [dataclasses.replace(p, wall_s=0.0) for p in whole]


def test_each_point_continues_from_the_previous_end_state():
    spec = SweepSpec(0.6, 0.7, 0.05, **SHORT)
    points = run_sweep(spec)
    assert not points[0].continued and points[0].start_state == (0.0, 0.0)
    for before, after in zip(points, points[1:], strict=False):
        assert after.continued and after.start_state == before.end_state


def test_an_end_state_out_of_range_is_a_failed_point_and_the_next_restarts(monkeypatch):
    spec = SweepSpec(0.6, 0.7, 0.05, **SHORT)
    real = sweep.solve_point

    def escaping(spec, index, value, start):
        point = real(spec, index, value, start)
        return dataclasses.replace(point, end_state=(5.0, 0.0)) if index == 0 else point

    monkeypatch.setattr(sweep, "solve_point", escaping)
    points = run_sweep(spec)
    assert points[1].status == sweep.INVALID and "x0" in points[1].message and "5.0" in points[1].message
    assert math.isnan(points[1].amplitude)
    assert points[2].ok and not points[2].continued and points[2].start_state == (0.0, 0.0)


def test_a_span_beyond_the_factory_limit_is_an_invalid_point():
    spec = SweepSpec(0.06, 0.06, 0.01, settle_periods=150, measured_periods=64, method="scipy-dop853")
    (point,) = run_sweep(spec)
    assert point.status == sweep.INVALID and "settle_periods=150" in point.message and "cycles" in point.message


def test_points_round_trip_through_json():
    point = SweepPoint(index=3, value=0.8, status="ok", amplitude=0.1, poincare_x=(1.0, 2.0),
                       poincare_v=(0.0, 0.5), start_state=(0.0, 0.0), end_state=(1.0, 0.5), period=2)
    assert SweepPoint.from_json(point.to_json()) == point
    failed = SweepPoint(index=0, value=0.8, status="invalid", message="no")
    again = SweepPoint.from_json(failed.to_json())
    assert math.isnan(again.amplitude) and again.status == "invalid"


def test_the_store_refuses_a_foreign_database(tmp_path):
    path = tmp_path / "other.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("CREATE TABLE results (key TEXT)")
    for readonly in (False, True):
        with pytest.raises(StoreError, match="not written by gear-harness") as caught:
            SweepStore(path, readonly=readonly)
        assert caught.value.exit_code == 2 and str(path) in str(caught.value)


# -- jumps -----------------------------------------------------------------------------------------


def branch(values, amplitude):
    return [SweepPoint(index=i, value=v, status="ok", amplitude=amplitude(v)) for i, v in enumerate(values)]


def test_jump_detection_finds_the_known_hysteresis_interval():
    # a softening resonance, as the exact model shows it at constant stiffness: the up-sweep stays on the
    # small no-impact branch up to 0.88 and jumps up at 0.88 → 0.90; the down-sweep stays on the large
    # impacting branch down to 0.84 and jumps down at 0.84 → 0.82
    values = [round(0.6 + 0.02 * k, 12) for k in range(31)]
    large = lambda w: 0.2 - 0.3 * (w - 0.84)  # noqa: E731
    small = lambda w: 0.05 * w  # noqa: E731
    up = branch(values, lambda w: small(w) if w <= 0.88 else large(w))
    down = branch(values[::-1], lambda w: small(w) if w <= 0.82 else large(w))
    (jump,) = detect_jumps(up, down, rel_tol=0.05)
    assert (jump.low, jump.high) == (0.84, 0.88)
    assert (jump.up_change.before, jump.up_change.after) == (0.88, 0.9) and jump.up_change.rises
    assert (jump.down_change.before, jump.down_change.after) == (0.84, 0.82) and not jump.down_change.rises


def test_a_failed_point_breaks_no_interval_and_makes_no_jump():
    values = [0.6, 0.7, 0.8, 0.9]
    up = branch(values, lambda w: w)
    down = branch(values[::-1], lambda w: w)
    down[1] = dataclasses.replace(down[1], status="failed", amplitude=math.nan)
    assert detect_jumps(up, down) == []


def test_identical_branches_have_no_jump():
    values = [0.6, 0.7, 0.8]
    up = branch(values, lambda w: w)
    assert detect_jumps(up, branch(values[::-1], lambda w: w)) == []


def test_restarting_at_the_switches_agrees_with_stepping_across_them_at_tight_tolerance():
    """On the exact dead zone, DOP853 restarted at every x = ±1 crossing and the same method stepping across
    the kinks at rtol 1e-10 give the same steady amplitude (the restart only removes the kinks' cost)."""
    from gear_harness.studies.sweep import solve_point

    common = dict(fixed={"backlash": "exact", "harmonics": 0, "Fah": 0.2}, settle_periods=20, measured_periods=4,
                  method="scipy-dop853", rtol=1e-10)
    across = solve_point(SweepSpec(0.7, 0.7, 0.1, **common), 0, 0.7, None)
    restarted = solve_point(SweepSpec(0.7, 0.7, 0.1, restart_at_switches=True, **common), 0, 0.7, None)
    assert across.status == restarted.status == "ok"
    assert restarted.regime == "single-sided impact"  # it does cross the kink: the restart is exercised
    assert restarted.amplitude == pytest.approx(across.amplitude, rel=1e-6)
    assert restarted.nfev != across.nfev


def test_restart_at_switches_needs_a_method_that_stops_at_events_and_stays_out_of_the_key_when_off():
    from gear_harness.studies.sweep import solve_point

    common = dict(fixed={"backlash": "exact", "harmonics": 0, "Fah": 0.2}, settle_periods=4, measured_periods=2)
    spec = SweepSpec(0.7, 0.7, 0.1, method="rk4", h=0.05, restart_at_switches=True, **common)
    point = solve_point(spec, 0, 0.7, None)
    assert point.status == "invalid" and "terminal_events" in point.message and "cvode-bdf" in point.message
    assert "restart_at_switches" not in SweepSpec(0.6, 0.7, 0.05).key
    assert "restart_at_switches" in spec.key
    # gear and cvode-bdf can: their restarted forms solve the point, with another fingerprint than the plain one
    for method in ("gear", "cvode-bdf"):
        plain = solve_point(SweepSpec(0.7, 0.7, 0.1, method=method, **common), 0, 0.7, None)
        restarted = solve_point(SweepSpec(0.7, 0.7, 0.1, method=method, restart_at_switches=True, **common), 0, 0.7,
                                None)
        assert plain.ok and restarted.ok and restarted.regime == "single-sided impact"
        assert restarted.fingerprint != plain.fingerprint and restarted.nfev != plain.nfev
        assert restarted.amplitude == pytest.approx(plain.amplitude, rel=1e-2)


# -- what a rerun keeps: current points only -----------------------------------------------------------


def _tamper(db, spec, index, **changes):
    """Rewrite stored point ``index`` of ``spec`` with ``changes`` (as a changed definition would leave it)."""
    with SweepStore(db) as store:
        point = next(p for p in store.points(spec) if p.index == index)
        store.put(spec, dataclasses.replace(point, **changes))


def test_a_point_stored_with_other_definitions_is_solved_again_and_so_is_every_point_continued_from_it(tmp_path):
    spec = SweepSpec(0.6, 0.7, 0.05, **SHORT)
    db = tmp_path / "sweeps.sqlite"
    first = run_sweep(spec, db=db)
    assert all(p.fingerprint == sweep.current_fingerprint(spec, p) != "" for p in first)
    _tamper(db, spec, 1, fingerprint="0" * 16 + ":" + "0" * 16, amplitude=99.0)
    solved = []
    again = run_sweep(spec, db=db, on_point=solved.append)
    assert [p.index for p in solved] == [1, 2]  # the stale point, and the one that continued from it
    assert again[1].amplitude == first[1].amplitude != 99.0
    # without continuation only the stale point itself is solved again
    free = dataclasses.replace(spec, continuation=False)
    run_sweep(free, db=db)
    _tamper(db, free, 0, fingerprint="")
    solved.clear()
    run_sweep(free, db=db, on_point=solved.append)
    assert [p.index for p in solved] == [0]


def test_a_changed_method_makes_its_stored_points_stale(tmp_path, monkeypatch):
    spec = SweepSpec(0.6, 0.65, 0.05, **SHORT)
    (point, _) = run_sweep(spec, db=tmp_path / "s.sqlite")
    method = sweep.get_method(spec.method)
    monkeypatch.setattr(type(method), "fingerprint", property(lambda self: "changed"))
    assert sweep.current_fingerprint(spec, point) != point.fingerprint
    assert sweep.current_points(spec, [point]) == {}


def test_one_sweep_has_one_key_however_its_values_are_written(tmp_path):
    as_text = SweepSpec(0.6, 0.65, 0.05, fixed={"harmonics": "0", "Fah": "0.05"}, **SHORT)
    as_numbers = SweepSpec(0.6, 0.65, 0.05, fixed={"harmonics": 0, "Fah": 0.05}, **SHORT)
    assert sweep.canonical(as_text).key == sweep.canonical(as_numbers).key == as_numbers.key
    run_sweep(as_text, db=tmp_path / "s.sqlite")
    solved = []
    run_sweep(as_numbers, db=tmp_path / "s.sqlite", on_point=solved.append)
    assert solved == []
    with pytest.raises(ValueError, match="harmonics"):
        sweep.canonical(SweepSpec(0.6, 0.65, 0.05, fixed={"harmonics": "many"}))


def test_a_continued_point_whose_start_is_not_its_predecessors_end_is_solved_again(tmp_path):
    """The chain is checked: point 1 was continued from point 0's end state; once point 0 is stored as not
    solved (so the next point should have started from the problem's own state), point 1 no longer fits."""
    spec = SweepSpec(0.6, 0.7, 0.05, **SHORT)
    db = tmp_path / "sweeps.sqlite"
    run_sweep(spec, db=db)
    _tamper(db, spec, 0, status="failed", end_state=None)
    with SweepStore(db) as store:
        kept = sweep.current_points(spec, store.points(spec))
    assert sorted(kept) == [0]  # point 0 is current (a failed solve is kept), point 1's start breaks the chain
    solved = []
    points = run_sweep(spec, db=db, on_point=solved.append)
    assert [p.index for p in solved] == [1, 2]
    assert not points[1].continued and points[1].start_state == (0.0, 0.0)

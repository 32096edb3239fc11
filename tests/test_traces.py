"""Step-size and order traces of the handwritten Gear: what it records, its summary numbers, the figure."""

import dataclasses

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from gear_harness.core import Request
from gear_harness.registry import get_method, get_problem
from gear_harness.studies.traces import DEFAULT_RTOL, StepTrace, step_trace, step_trace_figure, step_traces


@pytest.fixture(scope="module")
def traces():
    gear_pair, rober = step_traces(("gear-pair", "rober"))
    return {"gear-pair": gear_pair, "rober": rober}


@pytest.fixture(params=["gear-pair", "rober"])
def trace(request, traces):
    return traces[request.param]


def test_the_steps_tile_the_span(trace):
    assert trace.status == "ok", trace.message
    assert np.all(np.diff(trace.t) > 0) and np.all(trace.h > 0)
    assert trace.t[-1] == trace.t_span[1]
    assert np.sum(trace.h) == pytest.approx(trace.t_span[1] - trace.t_span[0], rel=1e-12)
    assert trace.t.shape == trace.h.shape == trace.q.shape == (trace.nsteps,)


def test_the_order_is_one_to_five(trace):
    assert set(np.unique(trace.q)) <= {1, 2, 3, 4, 5}
    assert trace.q[0] == 1  # BDF starts at order 1
    assert trace.orders == tuple(sorted(set(trace.q.tolist())))
    assert sum(trace.order_fractions.values()) == pytest.approx(1.0)
    assert trace.order_changes == sum(a != b for a, b in zip(trace.q[:-1], trace.q[1:]))


def test_gear_changes_order_and_step_on_rober(traces):
    rober = traces["rober"]
    assert rober.order_changes >= 1
    assert len(rober.orders) >= 3
    assert rober.h_max / rober.h_min > 100
    assert rober.log_time and not traces["gear-pair"].log_time


def test_the_trace_has_the_registered_methods_step_count(trace):
    problem = get_problem(trace.problem)
    rtol = DEFAULT_RTOL
    solution = get_method("gear").solve(problem, Request(rtol=rtol, atol=problem.atol_for(rtol)))
    assert trace.nsteps == solution.counters.nsteps
    assert trace.nreject == solution.counters.nreject


def test_a_tighter_tolerance_takes_more_steps():
    loose, tight = (step_trace("vdpol", rtol=rtol) for rtol in (1e-3, 1e-7))
    assert tight.nsteps > 2 * loose.nsteps
    assert tight.h_max < loose.h_max


def test_the_summary_has_the_numbers(traces):
    summary = traces["rober"].summary()
    assert summary["nsteps"] == traces["rober"].nsteps
    assert summary["h_ratio"] == pytest.approx(summary["h_max"] / summary["h_min"])
    assert set(summary["order_fractions"]) == set(summary["orders"])


def test_a_method_without_an_ode_solver_is_refused():
    with pytest.raises(TypeError, match="OdeSolver"):
        step_trace("rober", method="rk4")


def test_a_failed_solve_keeps_its_steps():
    short = step_trace("rober", max_steps=10)
    assert short.status == "failed" and "max_steps=10" in short.message
    assert short.nsteps == 10


def test_the_figure_is_a_png(traces, tmp_path):
    target = step_trace_figure(list(traces.values()), tmp_path / "traces.png")
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_figure_refuses_empty_input(traces, tmp_path):
    with pytest.raises(ValueError, match="at least one StepTrace"):
        step_trace_figure([], tmp_path / "empty.png")
    empty = dataclasses.replace(traces["rober"], t=np.empty(0), h=np.empty(0), q=np.empty(0, dtype=int), nsteps=0)
    with pytest.raises(ValueError, match="no accepted steps"):
        step_trace_figure([empty], tmp_path / "empty.png")
    with pytest.raises(TypeError, match="StepTrace"):
        step_trace_figure(["rober"], tmp_path / "wrong.png")
    assert not (tmp_path / "empty.png").exists()
    assert isinstance(traces["rober"], StepTrace)

"""The problems' symbolic forms (``Problem.symbolic``) against their NumPy right-hand sides at random points:
evaluated with NumPy, with ``math`` alone (the form uses nothing but ``ops``), and compiled by heyoka
(``heyoka.cfunc``; skipped without heyoka, except in CI)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import IN_CI

from gear_harness.registry import get_problem

#: every problem with a symbolic form, with parameters that exercise it (complex blocks, several harmonics)
SYMBOLIC = [
    ("pendulum", {}),
    ("pendulum", {"g": 3.0, "length": 2.0, "rate": 1.5}),
    ("gear-pair", {}),
    ("gear-pair", {"harmonics": 1, "FaT": 0.2, "OmegaT": 0.3}),
    ("dahlquist", {}),
    ("dahlquist", {"lam": "-1;-10+100j;-1e4;0+3j"}),
    ("vdpol", {}),
    ("rober", {}),
]
IDS = [f"{name}{':' if params else ''}{','.join(f'{k}={v}' for k, v in params.items())}" for name, params in SYMBOLIC]
#: how closely a form must reproduce the rhs: relative to the largest component at the point
RTOL = 1e-14
POINTS = 25

#: the operations of the contract and nothing else, on floats
MATH_OPS = SimpleNamespace(sin=math.sin, cos=math.cos, exp=math.exp)


def random_points(problem, seed=3):
    """``POINTS`` times in the span and states around y0 (each component on the scale of y0, at least 1)."""
    rng = np.random.default_rng(seed)
    scale = np.maximum(np.abs(problem.y0), 1.0)
    for _ in range(POINTS):
        yield float(rng.uniform(*problem.t_span)), problem.y0 + 0.8 * scale * rng.uniform(-1.0, 1.0, problem.n)


def assert_close(expected, got, where):
    expected, got = np.asarray(expected, dtype=float), np.asarray(got, dtype=float)
    assert got.shape == expected.shape, f"{where}: shape {got.shape}, expected {expected.shape}"
    off = np.max(np.abs(got - expected)) / max(np.max(np.abs(expected)), 1e-300)
    assert off <= RTOL, f"{where}: the symbolic form is off the rhs by {off:.3g} (relative)"


@pytest.fixture(params=SYMBOLIC, ids=IDS)
def problem(request):
    name, params = request.param
    problem = get_problem(name, **params)
    assert problem.symbolic is not None, f"{name} gives no symbolic form"
    return problem


def test_the_numpy_evaluation_reproduces_the_rhs(problem):
    for t, y in random_points(problem):
        assert_close(problem.rhs(t, y.copy()), problem.symbolic(np, t, list(y)), f"{problem.name} at t={t:g}")


def test_the_form_needs_only_the_operations_of_the_contract(problem):
    for t, y in random_points(problem, seed=4):
        values = problem.symbolic(MATH_OPS, t, [float(v) for v in y])
        assert len(values) == problem.n
        assert_close(problem.rhs(t, y.copy()), values, f"{problem.name} with math only at t={t:g}")


def heyoka_or_skip():
    from gear_harness.methods import heyoka_taylor

    reason = heyoka_taylor.heyoka.availability()
    if reason:
        if IN_CI:
            pytest.fail(f"heyoka is unavailable in CI: {reason}")
        pytest.skip(f"heyoka unavailable here: {reason}")
    return heyoka_taylor.hy


def test_heyokas_compiled_form_reproduces_the_rhs(problem):
    hy = heyoka_or_skip()
    names = [f"y{i}" for i in range(problem.n)]
    made = hy.make_vars(*names)
    variables = list(made) if problem.n > 1 else [made]
    expressions = [e if isinstance(e, hy.expression) else hy.expression(float(e))
                   for e in problem.symbolic(hy, hy.time, variables)]
    compiled = hy.cfunc(expressions, variables)
    for t, y in random_points(problem, seed=5):
        assert_close(problem.rhs(t, y.copy()), compiled(y, time=t), f"{problem.name} compiled by heyoka at t={t:g}")


def test_the_exact_dead_zone_has_no_symbolic_form():
    assert get_problem("gear-pair", backlash="exact").symbolic is None
    assert get_problem("gear-pair", backlash="exact", locate_switches=False).symbolic is None


def test_a_symbolic_form_changes_nothing_else():
    """The new field is not part of the fingerprint (stored results stay current) and is kept by the
    harness's counting copy of a problem."""
    import dataclasses

    from gear_harness.instrument import CallCounter, instrument

    problem = get_problem("pendulum")
    without = dataclasses.replace(problem, symbolic=None)
    assert without.fingerprint == problem.fingerprint
    assert instrument(problem, CallCounter()).symbolic is problem.symbolic

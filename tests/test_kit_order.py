"""The conformance kit checks the stated order and the shape of an adaptive step's error estimate (issue 22).

The order check (:func:`gear_harness.testing.check_order`) runs inside ``check_method`` on every registered
method (``tests/test_contract.py``); here it must reject what is mislabelled, in both directions, with the
stated and the observed order in the message, and accept what is not.
"""

import math

import numpy as np
import pytest
from test_adaptive import BogackiShampine, DormandPrince

from gear_harness.core import Capabilities, Request
from gear_harness.methods.adaptive import AdaptiveMethod
from gear_harness.methods.fixed_step import RK4, Euler
from gear_harness.testing import ORDER_SLACK, check_error_estimate, check_method, check_order, rotation


class EulerLabelledFive(Euler):
    name = "euler-labelled-5"
    capabilities = Capabilities(fixed_step=True, order=5, events=True)


class RK4LabelledTwo(RK4):
    name = "rk4-labelled-2"
    capabilities = Capabilities(fixed_step=True, order=2, events=True)


class BogackiShampineLabelledFive(BogackiShampine):
    """The 3(2) pair stated as order 5 (the controller still uses its error_order 2)."""

    name, order = "bs32-labelled-5", 5
    capabilities = Capabilities(adaptive=True, order=5, events=True, terminal_events=True)


class ScalarEstimate(BogackiShampine):
    """The pair returning the norm of its error estimate instead of the vector."""

    name = "bs32-scalar-estimate"

    def attempt(self, problem, t, y, f, h):
        y_new, f_new, err = super().attempt(problem, t, y, f, h)
        return y_new, f_new, float(np.sqrt(np.mean(err**2)))


def test_an_euler_step_labelled_order_5_is_rejected_naming_both_orders():
    method = EulerLabelledFive()
    with pytest.raises(AssertionError, match=r"states order 5 but converges with order 1\.0\d") as caught:
        check_method(method)
    assert "euler-labelled-5" in str(caught.value) and "±0.5" in str(caught.value)


def test_a_method_of_higher_order_than_stated_is_rejected_too():
    with pytest.raises(AssertionError, match=r"states order 2 but converges with order 4\.0\d"):
        check_order(RK4LabelledTwo())


def test_an_adaptive_pair_labelled_above_its_order_is_rejected():
    with pytest.raises(AssertionError, match=r"states order 5 but converges with order [23]\.\d\d.*mean step"):
        check_order(BogackiShampineLabelledFive())


@pytest.mark.parametrize("method, expected", [(Euler(), 1), (RK4(), 4), (BogackiShampine(), 3), (DormandPrince(), 5)])
def test_correctly_stated_orders_are_observed(method, expected):
    result = check_order(method)
    assert result.stated == expected and abs(result.order - expected) < 0.25, result
    assert result.measure == ("h" if method.capabilities.fixed_step else "mean step")
    (x0, e0), (x1, e1) = result.points
    assert x1 < x0 and e1 < e0


def test_a_method_without_a_fixed_order_is_not_order_checked():
    class Variable(Euler):
        name = "variable"
        capabilities = Capabilities(fixed_step=True, max_order=5, events=True)

    result = check_order(Variable())
    assert math.isnan(result.order) and "max_order=5" in result.reason


def test_the_slack_is_half_an_order():
    assert ORDER_SLACK == 0.5


def test_a_scalar_error_estimate_is_rejected_with_a_clear_message():
    with pytest.raises(AssertionError, match=r"error estimate of shape \(\) \(float\).*state's shape \(2,\)"):
        check_method(ScalarEstimate())
    check_error_estimate(BogackiShampine())  # the vector passes


def test_an_error_estimate_of_another_shape_is_rejected():
    class Column(BogackiShampine):
        name = "bs32-column"

        def attempt(self, problem, t, y, f, h):
            y_new, f_new, err = super().attempt(problem, t, y, f, h)
            return y_new, f_new, err[:, None]

    with pytest.raises(AssertionError, match=r"shape \(2, 1\)"):
        check_error_estimate(Column())


def test_the_rotation_is_nonlinear_with_the_oscillators_solution():
    """Exponential integrators are exact on the linear oscillator; the rotation is not linear, so their order
    shows: its Jacobian changes along the solution, and its exact solution is (cos t, −sin t)."""
    problem = rotation()
    t = np.linspace(0.0, 2.0, 5)
    exact = problem.reference.values(t)
    slopes = np.array([problem.rhs(s, y) for s, y in zip(t, exact)])
    np.testing.assert_allclose(slopes, np.column_stack([-np.sin(t), -np.cos(t)]), atol=1e-15)
    assert not np.allclose(problem.jac(0.0, exact[0]), problem.jac(1.0, exact[2]))


def test_an_adaptive_method_that_reports_no_steps_is_measured_by_nfev():
    class NoSteps(DormandPrince):
        name = "dp54-no-steps"

        def solve(self, problem, request):
            import dataclasses

            solution = super().solve(problem, request)
            return dataclasses.replace(solution, counters=dataclasses.replace(solution.counters, nsteps=None))

    result = check_order(NoSteps())
    assert result.measure == "span / nfev" and abs(result.order - 5) <= ORDER_SLACK


def test_the_dp54_with_its_extension_passes_the_whole_kit():
    check_method(DormandPrince())
    assert isinstance(DormandPrince(), AdaptiveMethod)
    assert DormandPrince().solve(rotation(), Request(rtol=1e-6)).status.name == "OK"


def _readme_example(path):
    """The README's Python example marked ``<!-- example: path -->``, run; its namespace."""
    from test_readme import EXAMPLE_BLOCK, readme_text

    (body,) = [m["body"] for m in EXAMPLE_BLOCK.finditer(readme_text()) if m["path"] == path]
    namespace: dict = {}
    exec(compile(body, f"README.md:{path}", "exec"), namespace)
    return namespace


def test_the_readmes_dormand_prince_passes_the_kit_with_its_own_dense_output():
    from test_adaptive import _trajectory_ratio

    from gear_harness.testing import oscillator

    dp54 = _readme_example("solvers.py")["dp54"]
    check_method(dp54)
    assert dp54.dense_order == 4 and type(dp54).has_extension()
    traj, final = _trajectory_ratio(dp54, oscillator(), 1e-8)
    assert traj < 1.5 * final


def test_the_readmes_python_objects_example_runs(capsys):
    import gear_harness

    namespace = _readme_example("objects.py")
    assert namespace["solution"].status.name == "OK"
    assert isinstance(namespace["rk45"], gear_harness.Method) and isinstance(namespace["pair"], gear_harness.Problem)
    assert namespace["pair"].params["Omega"] == 0.8
    assert "ok" in capsys.readouterr().out.lower()

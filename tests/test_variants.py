"""The registry's derived names (variants such as +restart), and the references' one restart implementation."""
import numpy as np
import pytest

from gear_harness import references, registry, switching
from gear_harness.core import Request
from gear_harness.registry import UnknownNameError, Variant, get_method, methods, register_variant


def test_a_registered_variant_derives_a_form_of_each_method_with_its_trait():
    built = []

    def build(base):
        built.append(base)
        return base  # the form itself does not matter here

    register_variant(Variant("+probe", build, trait="terminal_events",
                             refusal=lambda name: f"{name} has no terminal events", does="be probed"))
    try:
        assert get_method("scipy-dop853+probe") is get_method("scipy-dop853") and len(built) == 1  # made once, kept
        assert "scipy-dop853+probe" not in methods()
        with pytest.raises(UnknownNameError, match="unknown method 'rk4\\+probe': rk4 has no terminal events"):
            get_method("rk4+probe")
        with pytest.raises(UnknownNameError, match="methods that can be probed: .*scipy-dop853"):
            get_method("no-such-method+probe")
    finally:
        registry._VARIANTS.pop("+probe")


def test_the_references_restart_is_the_switching_modules():
    assert references.RESTARTED == switching.RESTART_SUFFIX
    assert isinstance(get_method("scipy-dop853" + references.RESTARTED), switching.RestartedMethod)
    problem = registry.get_problem("gear-pair", backlash="exact", Omega=0.8, settle_periods=2, periods=2)
    grid = np.linspace(problem.t0, problem.t_end, 101)
    method = get_method("scipy-dop853")
    solved = references.reference_solve(problem, method, 1e-10, 1e-12, grid)
    again = switching.restarted_solve(method, problem, Request(rtol=1e-10, atol=1e-12, t_eval=grid))
    assert np.array_equal(solved.y_eval, again.y_eval) and np.array_equal(solved.y_final, again.y_final)

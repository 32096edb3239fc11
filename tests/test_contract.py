"""Every registered method and problem passes the conformance kit (parametrized over the registry)."""

import pytest
from conftest import method_or_skip

from gear_harness.registry import Unavailable, methods, problems
from gear_harness.testing import check_method, check_problem


@pytest.mark.parametrize("name", sorted(methods()))
def test_method_contract(name):
    check_method(method_or_skip(name))


@pytest.mark.parametrize("name", sorted(problems()))
def test_problem_contract(name):
    factory = problems()[name]
    assert not isinstance(factory, Unavailable), f"problem {name} failed to load: {factory.reason}"
    check_problem(factory)


def test_every_built_in_is_loadable():
    """A built-in plugin that fails to import is a bug (only CVODE may be missing, outside CI)."""
    broken = {n: m.reason for n, m in methods().items() if isinstance(m, Unavailable)}
    broken.update({n: p.reason for n, p in problems().items() if isinstance(p, Unavailable)})
    assert not broken


def test_the_kit_asks_a_method_for_a_citation():
    from gear_harness.methods.fixed_step import Euler
    from gear_harness.testing import check_method

    method = Euler()
    check_method(method)
    for missing in ("", "   "):
        method.citation = missing
        with pytest.raises(AssertionError, match="give a citation"):
            check_method(method)

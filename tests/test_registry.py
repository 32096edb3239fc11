"""Registry behaviour: clashes, replacement, unknown names, parameter specs, plugins by entry point."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gear_harness
from gear_harness.methods.fixed_step import Euler
from gear_harness.registry import (
    UnknownNameError,
    get_method,
    get_problem,
    methods,
    parse_spec,
    register_method,
    unregister,
)

EXAMPLE = Path(__file__).parent / "example_plugin"


class Renamed(Euler):
    name = "euler-copy"


def test_name_clash_raises_unless_replace():
    register_method(Renamed())
    try:
        with pytest.raises(ValueError, match="registered already"):
            register_method(Renamed())
        replacement = Renamed()
        register_method(replacement, replace=True)
        assert get_method("euler-copy") is replacement
    finally:
        unregister("method", "euler-copy")


class Aliased(Euler):
    name = "euler-aliased"
    aliases = ("euler-alias",)


def test_an_alias_resolves_to_its_method_which_is_listed_once():
    method = register_method(Aliased())
    try:
        assert get_method("euler-alias") is method
        assert "euler-alias" not in methods() and "euler-aliased" in methods()
        # a registered name wins over an alias spelled the same
        shadow = Renamed()
        shadow.name = "euler-alias"
        register_method(shadow)
        assert get_method("euler-alias") is shadow
        unregister("method", "euler-alias")
        # an alias two methods claim is refused with both names
        twin = Aliased()
        twin.name = "euler-aliased-twin"
        register_method(twin)
        with pytest.raises(UnknownNameError, match="alias of 2 methods: euler-aliased, euler-aliased-twin"):
            get_method("euler-alias")
    finally:
        for name in ("euler-aliased", "euler-aliased-twin", "euler-alias"):
            unregister("method", name)


@pytest.mark.parametrize("alias", ["euler-aliased", "", "bad/name"])
def test_an_alias_must_be_another_valid_name(alias):
    method = Aliased()
    method.aliases = (alias,)
    with pytest.raises(ValueError, match=f"has the alias {alias!r}"):
        register_method(method)


def test_aliases_must_be_a_tuple():
    method = Aliased()
    method.aliases = "euler-alias"  # a string, not a tuple of names: its letters would be aliases
    with pytest.raises(TypeError, match="must be a tuple of names"):
        register_method(method)


def test_register_refuses_what_is_not_a_method():
    with pytest.raises(TypeError, match="not a gear_harness.Method"):
        gear_harness.register_method(object())


def test_unknown_names_suggest_close_ones():
    with pytest.raises(UnknownNameError, match="did you mean scipy-bdf"):
        get_method("scipy-bfd")
    with pytest.raises(UnknownNameError, match="did you mean rober"):
        get_problem("robber")


def test_parse_spec():
    assert parse_spec("gear-pair:backlash=poly7,Omega=0.8") == ("gear-pair", {"backlash": "poly7", "Omega": "0.8"})
    assert parse_spec("pendulum") == ("pendulum", {})
    with pytest.raises(ValueError, match="expected key=value"):
        parse_spec("pendulum:rate")


def test_list_functions():
    assert "cvode-bdf" in gear_harness.list_methods() and "pendulum" in gear_harness.list_problems()


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory):
    """The example plugin package installed (with pip) into a folder of its own."""
    target = tmp_path_factory.mktemp("plugin")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(EXAMPLE)], check=True, timeout=300)
    return target


def _with_plugin(plugin_path, *args):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_path), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=120)


def test_entry_point_plugins_are_discovered_and_broken_ones_listed(plugin_path):
    out = _with_plugin(plugin_path, "-m", "gear_harness", "list", "methods")
    assert out.returncode == 0, out.stderr
    lines = {line.split()[0]: line for line in out.stdout.splitlines() if line.strip()}
    assert "available" in lines["example-midpoint"].split()
    assert "unavailable" in lines["example-broken"] and "ModuleNotFoundError" in out.stdout
    assert "cvode-bdf" in lines and "rk4" in lines  # the others are still listed
    out = _with_plugin(plugin_path, "-m", "gear_harness", "list", "problems")
    assert "example-decay" in out.stdout


def test_a_plugin_passes_the_conformance_kit_and_runs(plugin_path, tmp_path):
    code = (
        "import gear_harness as gh; from gear_harness.testing import check_method, check_problem;"
        "check_method(gh.get_method('example-midpoint')); check_problem(gh.get_problem('example-decay'));"
        f"df = gh.run(['example-decay:rate=3'], ['example-midpoint'], h=[0.01], db={str(tmp_path / 'p.db')!r},"
        " repeats=1); print(df.iloc[0]['status'], df.iloc[0]['err_final'])"
    )
    out = _with_plugin(plugin_path, "-c", code)
    assert out.returncode == 0, out.stderr
    status, err = out.stdout.split()
    assert status == "ok" and float(err) < 1e-3


def test_conformance_kit_catches_a_broken_method():
    from gear_harness.testing import check_method

    class Wrong(Euler):
        name = "wrong"

        def advance(self, problem, t, y, fy, h):
            return y - h * fy  # the wrong sign

    with pytest.raises(AssertionError, match="too large"):
        check_method(Wrong())


def test_conformance_kit_catches_a_wrong_jacobian():
    from gear_harness.testing import check_problem

    bad = gear_harness.Problem(name="bad-jac", rhs=lambda t, y: -2 * y, jac=lambda t, y: np.array([[-1.0]]), y0=[1.0],
                          t_span=(0, 1), description="d", citation="c")
    with pytest.raises(AssertionError, match="finite differences"):
        check_problem(bad)


def test_distribution_names_the_package_of_an_entry_point_and_not_a_replacement():
    import copy

    from gear_harness.registry import distribution, methods, register_method, restore

    original = methods()["rk4"]
    assert distribution("method", "rk4").startswith("gear-harness ")
    register_method(copy.copy(original), replace=True)
    try:
        assert distribution("method", "rk4") is None  # registered at run time: no distribution
    finally:
        restore("method", "rk4", original)
    assert distribution("method", "rk4").startswith("gear-harness ")


CLASH_MODULE = '''
import numpy as np
from gear_harness.core import Capabilities, Method, Solution, Status


class Clash(Method):
    name = "clash-x"
    capabilities = Capabilities(adaptive=True)
    description = "from {dist}"

    def solve(self, problem, request):
        return Solution(status=Status.OK, t_final=problem.t_end, y_final=np.array(problem.y0, dtype=float))


clash = Clash()
'''


def _clashing_distributions(root):
    """Two installed-looking distributions (dist-info folders) that both register the method ``clash-x``."""
    for dist in ("clash-a", "clash-b"):
        module = dist.replace("-", "_")
        (root / f"{module}.py").write_text(CLASH_MODULE.format(dist=dist))
        info = root / f"{module}-1.0.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
        (info / "entry_points.txt").write_text(f"[gear_harness.methods]\nclash-x = {module}:clash\n")


def test_two_distributions_registering_one_name_are_both_unavailable_until_one_is_chosen(tmp_path, monkeypatch):
    from gear_harness.registry import METHOD_GROUP, PREFER_ENV, Unavailable, _Registry

    _clashing_distributions(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv(PREFER_ENV, raising=False)
    fresh = _Registry("method", METHOD_GROUP, {})
    fresh.load_entry_points()
    entry = fresh.entries["clash-x"]
    assert isinstance(entry, Unavailable)
    assert "clash-a 1.0" in entry.reason and "clash-b 1.0" in entry.reason and PREFER_ENV in entry.reason
    assert not isinstance(fresh.entries["rk4"], Unavailable)  # the others load as before

    monkeypatch.setenv(PREFER_ENV, "clash-x=clash_b")
    chosen = _Registry("method", METHOD_GROUP, {})
    chosen.load_entry_points()
    assert chosen.entries["clash-x"].description == "from clash-b"

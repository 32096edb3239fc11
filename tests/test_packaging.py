"""One import name: the folders harness/, methods/ and problems/ install as gear_harness,
gear_harness.methods and gear_harness.problems (pyproject.toml), in editable and regular installs, and
nothing called ``harness``, ``methods`` or ``problems`` is installed for a user's own folders to clash with."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

PROBE = (
    "import importlib.util, gear_harness, gear_harness.methods.gear as g, gear_harness.problems.pendulum as p;"
    "from gear_harness import get_method, get_problem;"
    "print(gear_harness.__file__); print(g.__file__); print(p.__file__);"
    "print(type(get_method('gear')).__module__, get_problem('pendulum').name);"
    "print([n for n in ('harness', 'methods', 'problems') if importlib.util.find_spec(n) is not None])"
)


def _probe(cwd: Path, env: dict | None = None) -> list[str]:
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=cwd, capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


def test_the_editable_install_maps_the_three_folders_and_a_users_folders_do_not_shadow_them(tmp_path):
    # a user's working directory with folders and modules of the generic names
    (tmp_path / "methods").mkdir()
    (tmp_path / "methods" / "__init__.py").write_text("raise ImportError('the user folder was imported')\n")
    (tmp_path / "problems.py").write_text("raise ImportError('the user module was imported')\n")
    package, gear, pendulum, registered, generic = _probe(tmp_path)
    assert Path(package) == REPO / "harness" / "__init__.py"
    assert Path(gear) == REPO / "methods" / "gear.py"
    assert Path(pendulum) == REPO / "problems" / "pendulum.py"
    assert registered.split() == ["gear_harness.methods.gear", "pendulum"]
    assert generic == "['methods', 'problems']"  # only the user's own; the harness installs neither, nor harness
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _probe(empty)[-1] == "[]"  # from a folder of no such names, nothing of those names is importable


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # built from a copy: a build writes build/ and gear_harness.egg-info beside the sources
    source = tmp_path_factory.mktemp("source")
    for name in ("pyproject.toml", "setup.py", "README.md", "LICENSE"):
        if (REPO / name).exists():
            shutil.copy(REPO / name, source / name)
    for folder in ("harness", "methods", "problems"):  # not the checkout's own build of the kernel
        shutil.copytree(REPO / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.c"))
    out_dir = tmp_path_factory.mktemp("wheel")
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(out_dir), str(source)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (built,) = out_dir.glob("gear_harness-*.whl")
    return built


def test_the_regular_wheel_holds_one_package_and_its_entry_points_name_it(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {name.split("/")[0] for name in names if not name.split("/")[0].endswith(".dist-info")}
    assert tops == {"gear_harness"}
    for module in ("gear_harness/__init__.py", "gear_harness/cli/__init__.py", "gear_harness/methods/gear.py",
                   "gear_harness/methods/cvode.py", "gear_harness/problems/pendulum.py",
                   "gear_harness/problems/testset.py", "gear_harness/methods/gear_kernel.pyx"):
        assert module in names
    kernels = [n for n in names if n.startswith("gear_harness/methods/gear_kernel")]
    assert any(n.endswith(".so") for n in kernels) and not any(n.endswith(".c") for n in kernels), kernels
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "gear-harness = gear_harness.cli:main" in text
    targets = [line.split("=", 1)[1].strip() for line in text.splitlines() if "=" in line]
    assert targets and all(t.startswith("gear_harness.") for t in targets), targets


def test_the_regular_wheel_imports_and_registers_from_where_it_is_installed(wheel, tmp_path):
    target = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                           str(wheel)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


    env = {**os.environ, "PYTHONPATH": str(target)}
    package, gear, pendulum, registered, generic = _probe(tmp_path, env)
    assert Path(package) == target / "gear_harness" / "__init__.py"
    assert Path(gear) == target / "gear_harness" / "methods" / "gear.py"
    assert Path(pendulum) == target / "gear_harness" / "problems" / "pendulum.py"
    assert registered.split() == ["gear_harness.methods.gear", "pendulum"]
    assert generic == "[]"
    # the compiled Gear kernel was built into the wheel and loads from there, checked against its own .pyx
    probe = ("from gear_harness.methods.gear import compiled_kernel_status, KERNEL_SOURCE; "
             "import gear_harness.methods.gear_kernel as k; print(compiled_kernel_status()); print(KERNEL_SOURCE); "
             "print(k.__file__)")
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    status, source, built = out.stdout.splitlines()
    assert status == "None" and Path(source) == target / "gear_harness" / "methods" / "gear_kernel.pyx"
    assert Path(built).parent == target / "gear_harness" / "methods"

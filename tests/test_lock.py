"""The lock files under requirements/: every requirement of pyproject.toml pinned exactly, with hashes, the files
consistent with each other, and this venv holding their pins when scripts/bootstrap.sh built it from them."""

import os
import re
import sys
from importlib.metadata import PackageNotFoundError, requires

import pytest
from packaging.requirements import Requirement

from gear_harness.provenance import BUILD_LOCKS, CHECKOUT, INSTALLED_LOCKS, lock_differences, lock_pins, normalize

tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11 on")
PYPROJECT = tomllib.loads((CHECKOUT / "pyproject.toml").read_text())
LOCK, HEYOKA_LOCK = INSTALLED_LOCKS
(BUILD_LOCK,) = BUILD_LOCKS
#: the lock file that pins each part of pyproject.toml (None: the dependencies); a new extra must be placed here
#: and in the Makefile's `lock` target
LOCK_OF_PART = {None: LOCK, "dev": LOCK, "distributed": LOCK, "sundae": LOCK, "heyoka": HEYOKA_LOCK}


def text(relative):
    return (CHECKOUT / relative).read_text()


def entries(relative):
    """(requirement, its option lines) for each requirement of a lock file (comments left out)."""
    found = []
    for line in text(relative).splitlines():
        if line.startswith("#") or not line.strip():
            continue
        if line[0].isspace():
            if not line.strip().startswith("#"):
                found[-1][1].append(line.strip())
        else:
            found.append((line.removesuffix("\\").strip(), []))
    return found


def parts():
    """(extra or None, its requirements) for the dependencies and each extra of pyproject.toml."""
    project = PYPROJECT["project"]
    yield None, [Requirement(r) for r in project["dependencies"]]
    for extra, reqs in project["optional-dependencies"].items():
        yield extra, [Requirement(r) for r in reqs]


def test_every_part_of_pyproject_has_its_lock():
    assert {extra for extra, _ in parts()} == set(LOCK_OF_PART)


@pytest.mark.parametrize("extra, reqs", list(parts()), ids=lambda v: str(v) if not isinstance(v, list) else "")
def test_each_requirement_of_pyproject_is_pinned_exactly_within_its_specifier(extra, reqs):
    pins = lock_pins(text(LOCK_OF_PART[extra]))
    for req in reqs:
        name = normalize(req.name)
        assert name in pins, f"{req} (pyproject.toml, {extra or 'dependencies'}) is not in {LOCK_OF_PART[extra]}"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"{LOCK_OF_PART[extra]} pins {name}=={pins[name]}, outside {req} in pyproject.toml: run `make lock`")


@pytest.mark.parametrize("relative", [*INSTALLED_LOCKS, *BUILD_LOCKS])
def test_every_entry_is_an_exact_pin_with_sha256_hashes(relative):
    found = entries(relative)
    assert found
    for head, options in found:
        assert re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*==[^\s;=<>!~,]+", head), f"{relative}: {head!r} is no pin"
        assert options and all(re.fullmatch(r"--hash=sha256:[0-9a-f]{64}( \\)?", o) for o in options), (
            f"{relative}: {head} has no hash, or another option: {options}")
    assert len(lock_pins(text(relative))) == len(found)


@pytest.mark.parametrize("relative", [*INSTALLED_LOCKS, *BUILD_LOCKS])
def test_the_header_names_the_target_platform(relative):
    header = text(relative).split("\n", 3)[:3]
    assert any("Target platform: Debian 12, CPython 3.11, x86_64" in line for line in header)
    assert any("make lock" in line for line in header)


def test_the_locks_agree_on_what_they_share():
    main = lock_pins(text(LOCK))
    for relative in (HEYOKA_LOCK, BUILD_LOCK):
        other = lock_pins(text(relative))
        if relative == BUILD_LOCK:  # its own setuptools and Cython (scikits.odes 2.7.0 caps them); NumPy the same
            other = {name: other[name] for name in ("numpy",)}
        assert {n: v for n, v in other.items() if n in main} == {n: main[n] for n in other if n in main}


def test_the_locked_setuptools_builds_the_project():
    # bootstrap installs the project with --no-build-isolation: the lock's setuptools must meet build-system.requires
    pins = lock_pins(text(LOCK))
    for req in map(Requirement, PYPROJECT["build-system"]["requires"]):
        assert req.specifier.contains(pins[normalize(req.name)])


def test_lock_differences_names_what_differs():
    assert lock_differences({"pytest": pytest.__version__}) == []
    assert lock_differences({"pytest": "0.0.1", "no-such-distribution": "1.0"}) == [
        "no-such-distribution==1.0 (not installed)", f"pytest==0.0.1 (installed {pytest.__version__})"]


def lock_built_venv():
    """The reason this interpreter is not the checkout's .venv as scripts/bootstrap.sh last synced it to the
    lock, or None when it is."""
    venv = CHECKOUT / ".venv"
    if os.path.realpath(sys.prefix) != os.path.realpath(venv):
        return f"not run in the checkout's .venv ({sys.prefix}), which scripts/bootstrap.sh builds from the lock"
    stamp = venv / ".bootstrapped"
    if not stamp.exists():
        return ".venv was not built by scripts/bootstrap.sh (no .venv/.bootstrapped)"
    newest = max((CHECKOUT / relative).stat().st_mtime for relative in INSTALLED_LOCKS)
    if stamp.stat().st_mtime < newest:
        return "a lock file is newer than .venv/.bootstrapped: `make venv` syncs .venv to it"
    return None


needs_lock_built_venv = pytest.mark.skipif(lock_built_venv() is not None, reason=str(lock_built_venv()))


@needs_lock_built_venv
def test_this_venv_holds_the_pins_of_the_lock():
    assert lock_differences(lock_pins(text(LOCK))) == []
    heyoka = lock_pins(text(HEYOKA_LOCK))
    missing = lock_differences(heyoka)
    if os.environ.get("CI") != "true" and missing == [f"heyoka=={heyoka['heyoka']} (not installed)"]:
        pytest.skip("heyoka's wheel did not install here (bootstrap goes on without it outside CI)")
    assert missing == []


@needs_lock_built_venv
@pytest.mark.parametrize("relative", INSTALLED_LOCKS)
def test_the_lock_holds_every_dependency_of_what_it_pins(relative):
    # what each locked distribution requires (its markers read here, with the extras pyproject.toml asks for);
    # heyoka.txt leaves to lock.txt what they share
    pins = {**lock_pins(text(LOCK)), **lock_pins(text(relative))}
    extras = {normalize(req.name): req.extras for _, reqs in parts() for req in reqs}
    for name in lock_pins(text(relative)):
        try:
            declared = requires(name) or []
        except PackageNotFoundError:
            continue  # not installed: the test above says so
        for req in map(Requirement, declared):
            wanted = req.marker is None or any(req.marker.evaluate({"extra": extra})
                                               for extra in ("", *extras.get(name, ())))
            if wanted:
                assert normalize(req.name) in pins, f"{name} requires {req}, which {relative} does not pin"
                assert req.specifier.contains(pins[normalize(req.name)], prereleases=True), f"{name}: {req}"

"""Shared fixtures. In CI (CI=true) the CVODE methods must be available: they are never skipped there."""

import os
import tempfile

import pytest

# computed references made by the tests go to a scratch cache, not the user's results/.cache
os.environ.setdefault("GEAR_HARNESS_CACHE", tempfile.mkdtemp(prefix="gear-harness-test-cache-"))

import gear_harness
from gear_harness.registry import Unavailable, methods

IN_CI = os.environ.get("CI", "").lower() == "true"


def usable_or_skip(method):
    """``method`` (a Method, or the registry's Unavailable) when it can run here; skipped when it cannot,
    except in CI, where that fails."""
    reason = method.reason if isinstance(method, Unavailable) else method.availability()
    if reason:
        if IN_CI:
            pytest.fail(f"{method.name} is unavailable in CI: {reason}")
        pytest.skip(f"{method.name} unavailable here: {reason}")
    return method


def method_or_skip(name):
    """The registered method ``name``; skipped when it cannot run here, except in CI, where that fails."""
    return usable_or_skip(methods()[name])


@pytest.fixture
def db(tmp_path):
    return str(tmp_path / "results.sqlite")


@pytest.fixture(scope="session")
def base_db(tmp_path_factory):
    """A store holding one real row (pendulum, rk4, h=0.01), read and copied by the report tests, never written."""
    path = tmp_path_factory.mktemp("base") / "base.sqlite"
    gear_harness.run(["pendulum"], ["rk4"], h=[0.01], db=str(path), repeats=1, progress=False)
    return path

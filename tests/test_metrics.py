"""The metrics' definitions on hand-computed cases."""

import math

import numpy as np
import pytest

from gear_harness import metrics


def test_err_final_skips_tiny_reference_components():
    assert metrics.err_final([1.1, 5.0], [1.0, 1e-201]) == pytest_approx(0.1)
    assert math.isnan(metrics.err_final([1.0], [0.0]))


def pytest_approx(x):
    import pytest

    return pytest.approx(x, rel=1e-12)


def test_scd_and_mescd():
    assert metrics.digits(1e-7) == pytest_approx(7)
    assert metrics.digits(0.0) == math.inf
    # |err| / (atol/rtol + |ref|): 1e-9 / (1e-2 + 1) for the first component, 1e-6 / (1e-2 + 0) for the second
    value = metrics.mescd(np.array([1.0 + 1e-9, 1e-6]), np.array([1.0, 0.0]), rtol=1e-6, atol=1e-8)
    assert value == pytest_approx(4.0)
    # err_final would skip the zero component; mescd keeps it, scaled by atol/rtol
    assert metrics.mescd(np.array([1.0 + 1e-9]), np.array([1.0]), rtol=1e-6, atol=1e-8) == pytest.approx(
        -math.log10(1e-9 / 1.01), rel=1e-7)


def test_err_traj_is_relative_to_each_components_largest_value():
    ref = np.array([[1.0, 100.0], [-2.0, 50.0]])
    y = ref + np.array([[0.0, 1.0], [0.2, 0.0]])
    assert metrics.err_traj(y, ref) == pytest_approx(0.1)  # max(0.2/2, 1/100)

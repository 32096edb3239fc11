"""The Gear methods on their Python step loop (``gear-python``, ``gear-adams-python``) are twins, not rivals: the
study's verdicts run without them, and those that rest on times once more with each twin in its method's place,
both shown when the kernel decides the verdict."""

from __future__ import annotations

import pandas as pd

from gear_harness.studies.comparison import FAMILIES, PYTHON_KERNEL_TWINS, on_python_kernel, without_twins
from gear_harness.studies.verdicts import FAILS, HOLDS, Verdict, by_kernel

ROWS = pd.DataFrame({
    "method": ["gear", "gear-python", "cvode-bdf", "gear-adams", "gear-adams-python"],
    "wall_median": [1.0, 10.0, 2.0, 3.0, 30.0],
    "nfev": [100, 100, 120, 50, 50],
})


def fastest_is_gear(rows: pd.DataFrame) -> Verdict:
    """A toy time rule: holds when gear is faster than every other row."""
    gear = float(rows.loc[rows["method"] == "gear", "wall_median"].iloc[0])
    others = rows.loc[rows["method"] != "gear", "wall_median"]
    return Verdict("gear is fastest", "here", f"gear {gear:g} s", HOLDS if (others > gear).all() else FAILS, "rule")


def test_every_twin_names_a_registered_method_of_its_own_family():
    from gear_harness.registry import get_method
    for twin, method in PYTHON_KERNEL_TWINS.items():
        assert get_method(twin).kernel == "python" and get_method(method).kernel == "auto"
        assert FAMILIES[twin] == FAMILIES[method]


def test_without_twins_drops_only_the_python_loop_rows():
    assert list(without_twins(ROWS)["method"]) == ["gear", "cvode-bdf", "gear-adams"]


def test_on_python_kernel_puts_each_twin_in_its_methods_place():
    swapped = on_python_kernel(ROWS).set_index("method")["wall_median"].to_dict()
    assert swapped == {"cvode-bdf": 2.0, "gear": 10.0, "gear-adams": 30.0}
    plain = ROWS[~ROWS["method"].isin(PYTHON_KERNEL_TWINS)]
    assert on_python_kernel(plain) is plain  # nothing to swap


def test_by_kernel_shows_both_verdicts_when_the_kernel_decides():
    both = by_kernel(fastest_is_gear, ROWS)
    assert [v.verdict for v in both] == [HOLDS, FAILS]
    assert "the kernel decides it" in both[0].evidence
    assert both[1].claim.endswith("with Gear on its Python step loop (`gear-python`)")
    assert "robustness not measured" in both[0].robustness  # robust() ran (no timing samples here)


def test_by_kernel_gives_one_verdict_when_the_kernels_agree_and_without_twins():
    slow = ROWS.assign(wall_median=[1.0, 1.5, 2.0, 3.0, 30.0])
    (one,) = by_kernel(fastest_is_gear, slow)
    assert one.verdict == HOLDS and "The same verdict with Gear on its Python step loop" in one.evidence
    (alone,) = by_kernel(fastest_is_gear, without_twins(ROWS))
    assert alone.verdict == HOLDS and "Python step loop" not in alone.evidence

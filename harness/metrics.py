"""Error metrics, with fixed names.

``err_final``  max-norm relative error at t_end, over the components whose reference value has
               |ref| ≥ 1e-200 (the IVP Test Set's rule: Mazzia & Magherini, *Test Set for IVP
               Solvers*, release 2.4, 2008, sec. I.3 "scd").
``scd``        −log10(err_final): the number of significant correct digits.
``mescd``      −log10(max_i |err_i| / (atol_i/rtol + |ref_i|)): the mixed-error variant of the test set,
               which does not blow up for components near zero.
``err_traj``   the largest error on ``trajectory_grid(problem)`` (100 equal intervals, 101 times),
               relative per component to that component's largest |ref| on the grid (a trajectory that
               crosses zero has no useful pointwise relative error).
``<qoi>_value``, ``<qoi>_abs_err``, ``<qoi>_pct_err``  a quantity of interest, its absolute error and
               its error in percent of the exact value (as the paper's Table 1 prints it).
"""

from __future__ import annotations

import math

import numpy as np

from .core import Problem, QuantityOfInterest, Reference, Solution

#: reference components smaller than this in magnitude are skipped in err_final (IVP Test Set rule)
TINY_REFERENCE = 1e-200
#: the number of equal intervals of the trajectory grid
TRAJECTORY_INTERVALS = 100


def trajectory_grid(problem: Problem) -> np.ndarray:
    """The times at which trajectory errors are measured: 100 equal intervals of the span."""
    return np.linspace(problem.t0, problem.t_end, TRAJECTORY_INTERVALS + 1)


def err_final(y: np.ndarray, ref: np.ndarray) -> float:
    """Max-norm relative error of ``y`` against ``ref``, skipping components with |ref| < 1e-200."""
    y, ref = np.asarray(y, dtype=float), np.asarray(ref, dtype=float)
    keep = np.abs(ref) >= TINY_REFERENCE
    if not keep.any():
        return math.nan
    return float(np.max(np.abs(y[keep] - ref[keep]) / np.abs(ref[keep])))


def digits(error: float) -> float:
    """−log10(error); +inf for an exact result, NaN for an unknown error."""
    if error is None or not math.isfinite(error) or error < 0:
        return math.nan
    return math.inf if error == 0 else -math.log10(error)


def mescd(y: np.ndarray, ref: np.ndarray, rtol: float, atol: float | np.ndarray) -> float:
    """The IVP Test Set's mixed-error significant correct digits."""
    scale = np.asarray(atol, dtype=float) / rtol + np.abs(ref)
    return digits(float(np.max(np.abs(np.asarray(y) - ref) / scale)))


def err_traj(y_grid: np.ndarray, ref_grid: np.ndarray) -> float:
    """Largest error on the grid, per component relative to the component's largest |ref|."""
    scale = np.max(np.abs(ref_grid), axis=0)
    keep = scale >= TINY_REFERENCE
    if not keep.any():
        return math.nan
    return float(np.max(np.abs(y_grid[:, keep] - ref_grid[:, keep]) / scale[keep]))


def qoi_value(qoi: QuantityOfInterest, solution: Solution, index: int) -> float:
    """The quantity read at the first zero of its event (``index`` is the event's place in the request)."""
    if index >= len(solution.t_events) or len(solution.t_events[index]) == 0:
        return math.nan
    return float(qoi.value(float(solution.t_events[index][0]), solution.y_events[index][0]))


def reference_defect(values: np.ndarray | None, shape: tuple[int, ...], what: str) -> str | None:
    """Why the reference values ``values`` (``what`` they are: "final value", "values on the grid") cannot
    measure an error, or ``None``: not of ``shape``, not numbers, or not finite (NaN, Inf)."""
    if values is None:
        return None
    values = np.asarray(values)
    if values.shape != shape:
        return f"the reference's {what} has shape {values.shape}, expected {shape}"
    if values.dtype.kind not in "fiuc":
        return f"the reference's {what} does not hold numbers ({values.dtype})"
    finite = np.isfinite(values)
    if not finite.all():
        bad = np.unique(np.nonzero(~finite)[-1])
        listed = ", ".join(str(int(i)) for i in bad[:5]) + (", …" if bad.size > 5 else "")
        return f"the reference's {what} is not finite (NaN or Inf) in component{'s' if bad.size > 1 else ''} {listed}"
    return None


def accuracy(
    problem: Problem,
    reference: Reference | None,
    solution: Solution,
    rtol: float | None,
    atol: float | np.ndarray | None,
) -> dict[str, float | str]:
    """All metrics of one accuracy run, as a flat dict of fixed names (NaN where not computable); when the
    reference is to blame for a NaN (:func:`reference_defect`), ``metrics_message`` says why."""
    out: dict[str, float | str] = {"err_final": math.nan, "scd": math.nan, "mescd": math.nan, "err_traj": math.nan}
    defects: list[str] = []
    if reference is not None and solution.y_final is not None and solution.t_final == problem.t_end:
        ref = reference.final()
        defect = reference_defect(ref, (problem.n,), "final value")
        if defect:
            defects.append(f"err_final, scd and mescd not computed: {defect}")
        else:
            out["err_final"] = err_final(solution.y_final, ref)
            out["scd"] = digits(out["err_final"])
            if rtol is not None and atol is not None:
                out["mescd"] = mescd(solution.y_final, ref, rtol, atol)
        grid = trajectory_grid(problem)
        ref_grid = reference.values(grid)
        defect = reference_defect(ref_grid, (grid.size, problem.n), "values on the trajectory grid")
        if defect:
            defects.append(f"err_traj not computed: {defect}")
        elif ref_grid is not None and solution.y_eval is not None:
            out["err_traj"] = err_traj(solution.y_eval, ref_grid)
    if defects:
        out["metrics_message"] = "; ".join(defects)
    for index, qoi in enumerate(problem.qoi):
        value = qoi_value(qoi, solution, index)
        out[f"{qoi.name}_value"] = value
        if qoi.exact is not None:
            out[f"{qoi.name}_abs_err"] = abs(value - qoi.exact)
            out[f"{qoi.name}_pct_err"] = 100.0 * abs(value - qoi.exact) / abs(qoi.exact) if qoi.exact else math.nan
    return out

"""Figure 3 of Wang & Wen (2006): the steady-state response of eq. 9 over four mesh periods.

The paper shows, for its example gear (sec. 4.2: 50 teeth, module 3 mm, face width 20 mm, 3000 rpm, mesh
period 0.0004 s), "the steady state response of gear system during four meshing periods" computed with
Gear's method; the figure itself is not in our copy of the text. We reproduce what the text says it
shows, on the problem ``gear-pair`` (:mod:`gear_harness.problems.gear_pair`, whose docstring lists every
assumption), for both backlash models: ``poly7`` (the paper's eq. 9) and ``exact`` (the dead zone of eq. 8).

How one response (:func:`steady_response`) is made:

1. The problem is built with the registry (``get_problem("gear-pair", backlash=…, **params)``); it spans
   ``settle_periods`` mesh periods of settling and ``periods`` measured ones, from rest in the middle of
   the backlash.
2. The method (``gear`` by default) solves it through the registry, ``method.solve(problem,
   Request(rtol=rtol, atol=problem.atol_for(rtol), t_eval=grid))``, on the problem instrumented as the
   runner does (:func:`gear_harness.instrument.instrument`), so ``nfev`` is counted the harness's way.
   ``grid`` has ``points_per_period`` equal intervals per mesh period, from one period before the
   measured window (the last settled period, for the settling check) to t_end.
3. The reference: the problem's computed reference (:class:`~gear_harness.references.ComputedReference`)
   holds values on its own 101-point grid only (about two per mesh period), too coarse to draw. So the
   reference trajectory is solved here exactly as :mod:`gear_harness.references` solves its values: the
   first usable ``(solver, rtol)`` of the problem's :class:`~gear_harness.references.ComputedReferenceSpec`
   that succeeds (``scipy-dop853`` at 1e-13 when SciPy is there), with ``atol = atol_scale ·
   atol_for(rtol)``, restarted at every crossing of the kinks x = ±1 when the problem has ``switches``
   (``backlash=exact``). With ``compare_cached`` the cached reference (``references.resolve``, the cache the
   report's runs use; computed and stored there when absent) is compared with this trajectory on its own
   grid: ``reference_check`` is their largest disagreement in x, over the measured peak-to-peak.
4. Units (the scales of :data:`~gear_harness.problems.gear_pair.PAPER`): t = τ / ω_n, shown in ms from
   the start of the measured window; the dynamic transmission error x̃ = x b in µm.
5. The dynamic mesh force of eq. 4 is c_e x̃' + k_e(t) G(x̃) (x̃' = dx̃/dt). With x̃ = b x, t = τ / ω_n,
   k_e = k_m k(τ), G(x̃) = b f(x) and c_e = 2 ζ m_e ω_n (the paper's definition of ζ), c_e dx̃/dt = 2 ζ m_e
   ω_n² b x' = 2 ζ k_m b x' (ω_n² = k_m / m_e), so (:func:`mesh_force`)

       F = k_m b [k(τ) f(x) + 2 ζ x'],   k(τ) = 1 + Σ_j B_j cos(j Ω τ + φ_j),

   with f the backlash function of the model (the fitted polynomial for ``poly7``). By eq. 8 it is also
   k_m b [F_m + F_aT cos(Ω_T τ + φ_T) + F_ah Ω² cos(Ω τ + φ_h) − x''], and its mean over whole periods of a
   periodic response is k_m b F_m (the mean mesh force, torque / R_p) when F_aT = 0.
6. Periodicity (the transient has died out): over the measured window, the largest |x(τ + T) − x(τ)|
   (T = 2π / Ω the mesh period) relative to the peak-to-peak of x; and the same between the last settled
   period and the first measured one (``settle_drift``). Both are measured on the method's solution and
   on the reference.

Measured with the defaults (settle_periods 40, rtol 1e-8; the tests assert 1e-3 and 1e-7): the reference
repeats from period to period to 4.1e-4 of its peak-to-peak with the exact dead zone (its transient decays
slowly, by a factor of about 0.81 a mesh period) and to 9.5e-9 with poly7. In absolute terms, the state at
the start of the window is 3.2e-5 (exact) and 1.1e-8 (poly7) from the state 40 periods later, as
``SETTLE_PERIODS`` in :mod:`gear_harness.problems.gear_pair` says.
"""

from __future__ import annotations

import math
import textwrap
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gear_harness.problems.gear_pair import PAPER, PAPER_GEAR, dead_zone

from .. import references
from ..atomic import write_atomic
from ..core import Request, Solution, Status
from ..figures import TITLE_CHARS_PER_INCH, closing, save_png
from ..instrument import CallCounter, instrument
from ..registry import get_method, get_problem, get_problem_factory
from ..styles import method_style
from ..text import one_line

#: the method of the paper's Figure 3
DEFAULT_METHOD = "gear"
#: the rtol of the method's solve: its error on the response is then about 1e-7 of the peak-to-peak
#: (1e-5 µm), far below a line's width and three decades below the exact model's period-to-period change,
#: for 0.6 s a model
DEFAULT_RTOL = 1e-8
#: output points per mesh period
POINTS_PER_PERIOD = 200
#: the two backlash models of the problem, the paper's first
BACKLASH_MODELS = ("poly7", "exact")
PROBLEM = "gear-pair"


@dataclass(frozen=True, eq=False)
class SteadyResponse:
    """The steady response of ``gear-pair`` for one backlash model, from the method and from the reference.

    Arrays are on the measured window only, ``periods × points_per_period + 1`` times:
    ``t_ms``: time in ms, 0 at the start of the window; ``x``, ``v`` / ``x_ref``, ``v_ref``: the
    dimensionless x and x' = dx/dτ of the method / the reference; ``dte_um`` / ``dte_ref_um``: the dynamic
    transmission error x b in µm; ``force_n`` / ``force_ref_n``: the dynamic mesh force in N
    (:func:`mesh_force`).

    ``params``: the problem's parameters; ``method``/``rtol``/``atol``: the method's solve;
    ``reference_solver``: ``"<method>@<rtol>"`` of the reference trajectory; ``mesh_period_ms``: T in ms.
    ``periodicity``/``periodicity_ref``: max |x(τ+T) − x(τ)| over the window, over the reference's
    peak-to-peak; ``settle_drift``/``settle_drift_ref``: the same between the last settled period and the
    first measured one (NaN with ``settle_periods`` 0). ``max_error_um``: max |DTE − DTE_ref| (µm);
    ``max_error_rel``: that over the reference's peak-to-peak. ``reference_check``: max |x_ref − x of the
    cached reference| on its grid over the reference's peak-to-peak (NaN when not compared).
    ``nfev`` (counted by the harness), ``nsteps``, ``nreject``, ``status``, ``message``: the method's solve;
    ``wall_s``/``reference_wall_s``: the wall times of the two solves.
    """

    backlash: str
    params: Mapping[str, object]
    method: str
    rtol: float
    atol: float
    reference_solver: str
    t_ms: np.ndarray
    x: np.ndarray
    v: np.ndarray
    x_ref: np.ndarray
    v_ref: np.ndarray
    dte_um: np.ndarray
    dte_ref_um: np.ndarray
    force_n: np.ndarray
    force_ref_n: np.ndarray
    mesh_period_ms: float
    periods: int
    settle_periods: int
    points_per_period: int
    periodicity: float
    periodicity_ref: float
    settle_drift: float
    settle_drift_ref: float
    max_error_um: float
    max_error_rel: float
    reference_check: float
    nfev: int | None
    nsteps: int | None
    nreject: int | None
    status: str
    message: str
    wall_s: float
    reference_wall_s: float

    @property
    def ptp_um(self) -> float:
        """Peak-to-peak of the reference's DTE over the window (µm)."""
        return float(np.ptp(self.dte_ref_um))

    @property
    def mean_um(self) -> float:
        """Mean of the reference's DTE over the window (µm; whole periods, the last point left out)."""
        return float(np.mean(self.dte_ref_um[:-1]))

    @property
    def force_range_n(self) -> tuple[float, float]:
        """(min, max) of the reference's mesh force over the window (N)."""
        return float(np.min(self.force_ref_n)), float(np.max(self.force_ref_n))

    @property
    def force_mean_n(self) -> float:
        """Mean of the reference's mesh force over the window (N; whole periods)."""
        return float(np.mean(self.force_ref_n[:-1]))

    def summary(self) -> dict[str, object]:
        """The scalar results as a flat dict (for a report's table)."""
        low, high = self.force_range_n
        return {
            "backlash": self.backlash, "method": self.method, "rtol": self.rtol, "reference": self.reference_solver,
            "status": self.status, "nfev": self.nfev, "nsteps": self.nsteps, "nreject": self.nreject,
            "mesh_period_ms": self.mesh_period_ms, "ptp_um": self.ptp_um, "mean_um": self.mean_um,
            "force_min_n": low, "force_max_n": high, "force_mean_n": self.force_mean_n,
            "periodicity": self.periodicity, "periodicity_ref": self.periodicity_ref,
            "settle_drift": self.settle_drift, "settle_drift_ref": self.settle_drift_ref,
            "max_error_um": self.max_error_um, "max_error_rel": self.max_error_rel,
            "reference_check": self.reference_check, "wall_s": self.wall_s, "reference_wall_s": self.reference_wall_s,
        }


@dataclass(frozen=True)
class BacklashComparison:
    """How far the poly7 response is from the exact dead zone's (both the reference trajectories).

    ``max_difference_um``: max |DTE_poly7 − DTE_exact| over the window (µm); ``max_difference_rel``: that
    over the exact response's peak-to-peak. ``ptp_*_um``/``mean_*_um``: peak-to-peak and mean DTE (µm);
    ``x_range_*``: (min, max) of the dimensionless x (|x| ≤ 1 is inside the backlash);
    ``force_mean_*_n``: mean mesh force (N).
    """

    max_difference_um: float
    max_difference_rel: float
    ptp_poly7_um: float
    ptp_exact_um: float
    mean_poly7_um: float
    mean_exact_um: float
    x_range_poly7: tuple[float, float]
    x_range_exact: tuple[float, float]
    force_mean_poly7_n: float
    force_mean_exact_n: float


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------


def stiffness_factor(problem, tau):
    """k(τ) = k_e / k_m = 1 + Σ_j B_j cos(j Ω τ + φ_j), from the problem's ``stiffness_B``/``stiffness_phi``."""
    tau = np.asarray(tau, dtype=float)
    omega = float(problem.params["Omega"])
    total = np.ones_like(tau)
    for j, (b_j, phi_j) in enumerate(zip(problem.stiffness_B, problem.stiffness_phi, strict=True), start=1):
        total = total + b_j * np.cos(j * omega * tau + phi_j)
    return total


def backlash_function(problem, x):
    """f(x) of the problem's model: its fitted polynomial (``poly7``) or the dead zone of eq. 8."""
    x = np.asarray(x, dtype=float)
    return problem.poly7.value(x) if problem.poly7 is not None else dead_zone(x)


def mesh_force(problem, tau, x, v, scales=None):
    """The dynamic mesh force F = k_m b [k(τ) f(x) + 2 ζ x'] in N (eq. 4, see the module docstring, item 5),
    with k_m and b of ``scales`` (default :data:`~gear_harness.problems.gear_pair.PAPER`)."""
    scales = scales if scales is not None else PAPER
    zeta = float(problem.params["zeta"])
    dimensionless = stiffness_factor(problem, tau) * backlash_function(problem, x) + 2.0 * zeta * np.asarray(v)
    return scales.mesh_stiffness * scales.half_backlash * dimensionless


def period_drift(x: np.ndarray, samples_per_period: int) -> float:
    """max_k |x[k + N] − x[k]| for samples x on a grid of N = ``samples_per_period`` intervals per period
    (NaN when the samples span less than one period)."""
    x = np.asarray(x, dtype=float)
    if x.size <= samples_per_period:
        return math.nan
    return float(np.max(np.abs(x[samples_per_period:] - x[:-samples_per_period])))


# ---------------------------------------------------------------------------------------------
# The response
# ---------------------------------------------------------------------------------------------


def reference_trajectory(problem, t_eval: np.ndarray) -> tuple[Solution, str]:
    """The problem's reference trajectory at ``t_eval``, solved as its computed reference's values are (the
    module docstring, item 3): the Solution and ``"<method>@<rtol>"``. ``RuntimeError`` when no solver of
    the spec succeeds, naming each failure."""
    spec = problem.reference
    if not isinstance(spec, references.ComputedReferenceSpec):
        raise TypeError(f"{problem.name}: its reference is not a computed one ({type(spec).__name__})")
    usable, notes = references.usable_methods(spec)
    for method, rtol in usable:
        atol = spec.atol_scale * np.asarray(problem.atol_for(rtol), dtype=float)
        if problem.switches:
            if not hasattr(method, "solver"):
                notes.append(f"{method.name} skipped: it cannot stop at the switches")
                continue
            solution = references.reference_solve(problem, method, rtol, atol, t_eval)
        else:
            solution = method.solve(problem, Request(rtol=rtol, atol=atol, t_eval=t_eval))
        if solution.status is Status.OK and solution.y_eval is not None and np.all(np.isfinite(solution.y_eval)):
            return solution, f"{method.name}@{rtol:g}"
        notes.append(f"{method.name} at rtol {rtol:g} failed ({solution.status}): {solution.message}")
    raise RuntimeError(f"no reference solver succeeded on {problem.name}: " + "; ".join(notes))


def steady_response(backlash: str = "poly7", *, rtol: float = DEFAULT_RTOL, method: str = DEFAULT_METHOD,
                    points_per_period: int = POINTS_PER_PERIOD, compare_cached: bool = True,
                    **params) -> SteadyResponse:
    """The steady response of ``gear-pair`` with ``backlash`` and the other factory ``params`` (defaults:
    the paper's example), from ``method`` at ``rtol`` and from the reference (see the module docstring).

    ``compare_cached``: compare with the problem's cached computed reference (computing and caching it when
    absent: 1–3 s). A failed method solve is kept (its status and message; its arrays NaN past where it
    stopped); a reference that cannot be computed raises ``RuntimeError``.
    """
    if points_per_period < 4:
        raise ValueError(f"points_per_period={points_per_period!r}: at least 4 are needed to draw a period")
    problem = get_problem(PROBLEM, backlash=backlash, **params)
    omega = float(problem.params["Omega"])
    settle, periods = int(problem.params["settle_periods"]), int(problem.params["periods"])
    period = 2.0 * math.pi / omega
    lead = 1 if settle > 0 else 0  # the last settled period, for the settling check
    start = problem.settle_time - lead * period
    count = (periods + lead) * points_per_period
    grid = start + (problem.t_end - start) * np.arange(count + 1) / count
    grid[-1] = problem.t_end

    counter = CallCounter()
    solver = get_method(method)
    atol = float(problem.atol_for(rtol))
    began = time.perf_counter()
    solution = solver.solve(instrument(problem, counter), Request(rtol=rtol, atol=atol, t_eval=grid))
    wall = time.perf_counter() - began

    cached = references.resolve(problem) if compare_cached else None
    extra = np.asarray(cached.t, dtype=float) if cached is not None else np.empty(0)
    times = np.concatenate([grid, extra])
    order = np.argsort(times, kind="stable")
    began = time.perf_counter()
    ref_solution, ref_name = reference_trajectory(problem, times[order])
    ref_wall = time.perf_counter() - began
    ref_all = np.empty_like(ref_solution.y_eval)
    ref_all[order] = ref_solution.y_eval
    ref_y, ref_extra = ref_all[: grid.size], ref_all[grid.size:]

    y = solution.y_eval if solution.y_eval is not None else np.full((grid.size, problem.n), np.nan)
    window = slice(lead * points_per_period, None)
    tau = grid[window]
    x, v = y[window, 0], y[window, 1]
    x_ref, v_ref = ref_y[window, 0], ref_y[window, 1]
    ptp = float(np.ptp(x_ref))
    first = slice(0, 2 * points_per_period + 1)  # the last settled period and the first measured one
    check = (float(np.max(np.abs(ref_extra[:, 0] - cached.y[:, 0]))) / ptp if cached is not None else math.nan)
    error = float(np.max(np.abs(x - x_ref)))
    return SteadyResponse(
        backlash=backlash,
        params=dict(problem.params),
        method=method,
        rtol=float(rtol),
        atol=atol,
        reference_solver=ref_name,
        t_ms=PAPER.seconds(tau - problem.settle_time) * 1e3,
        x=x, v=v, x_ref=x_ref, v_ref=v_ref,
        dte_um=PAPER.micrometres(x),
        dte_ref_um=PAPER.micrometres(x_ref),
        force_n=mesh_force(problem, tau, x, v),
        force_ref_n=mesh_force(problem, tau, x_ref, v_ref),
        mesh_period_ms=PAPER.seconds(period) * 1e3,
        periods=periods,
        settle_periods=settle,
        points_per_period=points_per_period,
        periodicity=period_drift(x, points_per_period) / ptp,
        periodicity_ref=period_drift(x_ref, points_per_period) / ptp,
        settle_drift=period_drift(y[first, 0], points_per_period) / ptp if lead else math.nan,
        settle_drift_ref=period_drift(ref_y[first, 0], points_per_period) / ptp if lead else math.nan,
        max_error_um=PAPER.micrometres(error),
        max_error_rel=error / ptp,
        reference_check=check,
        nfev=counter.nfev,
        nsteps=solution.counters.nsteps,
        nreject=solution.counters.nreject,
        status=str(solution.status),
        message=solution.message,
        wall_s=wall,
        reference_wall_s=ref_wall,
    )


def steady_responses(models: Sequence[str] = BACKLASH_MODELS, **options) -> dict[str, SteadyResponse]:
    """:func:`steady_response` for each backlash model in ``models``, with the same ``options``."""
    return {model: steady_response(model, **options) for model in models}


def poly7_vs_exact(poly7: SteadyResponse, exact: SteadyResponse) -> BacklashComparison:
    """How far the poly7 response is from the exact dead zone's, on their reference trajectories.

    ``ValueError`` unless ``poly7``/``exact`` are those models' responses on the same grid with the same
    other parameters."""
    if poly7.backlash != "poly7" or exact.backlash != "exact":
        raise ValueError(f"expected a poly7 and an exact response, got {poly7.backlash!r} and {exact.backlash!r}")
    differing = sorted(k for k in poly7.params if k != "backlash" and poly7.params[k] != exact.params.get(k))
    if differing or poly7.t_ms.shape != exact.t_ms.shape:
        raise ValueError("the two responses differ in more than the backlash model: "
                         + (", ".join(differing) or "their grids"))
    difference = float(np.max(np.abs(poly7.dte_ref_um - exact.dte_ref_um)))
    return BacklashComparison(
        max_difference_um=difference,
        max_difference_rel=difference / exact.ptp_um,
        ptp_poly7_um=poly7.ptp_um,
        ptp_exact_um=exact.ptp_um,
        mean_poly7_um=poly7.mean_um,
        mean_exact_um=exact.mean_um,
        x_range_poly7=(float(np.min(poly7.x_ref)), float(np.max(poly7.x_ref))),
        x_range_exact=(float(np.min(exact.x_ref)), float(np.max(exact.x_ref))),
        force_mean_poly7_n=poly7.force_mean_n,
        force_mean_exact_n=exact.force_mean_n,
    )


# ---------------------------------------------------------------------------------------------
# The figure
# ---------------------------------------------------------------------------------------------

#: inches of one model's column and of the figure's height
COLUMN_WIDTH, FIGURE_HEIGHT = 5.2, 6.4


def figure_title(params: Mapping[str, object]) -> str:
    """The figure's title: the paper's example gear, and any parameter changed from the factory's defaults."""
    defaults = {p.name: p.default for p in get_problem_factory(PROBLEM).parameters}
    changed = ", ".join(f"{k}={params[k]!r}" for k in sorted(params)
                        if k != "backlash" and k in defaults and params[k] != defaults[k])
    gear = (f"{PAPER_GEAR.teeth_pinion} teeth, module {PAPER_GEAR.module * 1e3:g} mm, face width "
            f"{PAPER_GEAR.face_width * 1e3:g} mm, {PAPER_GEAR.speed:g} rpm, "
            f"mesh period {PAPER.mesh_period * 1e3:.2g} ms")
    title = (f"Steady-state response of eq. 9 after {params['settle_periods']} settling mesh periods: "
             f"Wang & Wen's example gear ({gear})")
    return title + (f"; changed: {changed}" if changed else "")


def steady_state_figure(responses: Sequence[SteadyResponse], target: Path | str) -> Path:
    """Write the PNG of ``responses`` (one column each, e.g. poly7 and exact) to ``target`` and return its path.

    Top: DTE [µm] against t [ms], the method solid, the reference dashed; bottom: the dynamic mesh force
    [N] of both; dotted lines mark the mesh periods. Colours are the methods' :func:`method_style`.
    ``ValueError`` for no responses or responses of different settings. Written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    responses = list(responses)
    if not responses:
        raise ValueError("steady_state_figure needs at least one SteadyResponse; got none")
    if any(not isinstance(r, SteadyResponse) for r in responses):
        raise TypeError("steady_state_figure takes SteadyResponse objects (from steady_response)")
    first = responses[0]
    fig, axes = plt.subplots(2, len(responses), figsize=(COLUMN_WIDTH * len(responses), FIGURE_HEIGHT),
                             sharex="col", squeeze=False, layout="constrained")
    with closing(fig):
        for column, response in enumerate(responses):
            top, bottom = axes[0][column], axes[1][column]
            ours = {"color": method_style(response.method)["color"], "linestyle": "-", "linewidth": 1.4}
            ref_method = response.reference_solver.rsplit("@", 1)[0]
            theirs = {"color": method_style(ref_method)["color"], "linestyle": "--", "linewidth": 1.2}
            label = f"{response.method}, rtol {response.rtol:g}"
            ref_label = f"reference ({response.reference_solver.replace('@', ', rtol ')})"
            top.plot(response.t_ms, response.dte_um, label=label, **ours)
            top.plot(response.t_ms, response.dte_ref_um, label=ref_label, **theirs)
            bottom.plot(response.t_ms, response.force_n / 1e3, label=label, **ours)
            bottom.plot(response.t_ms, response.force_ref_n / 1e3, label=ref_label, **theirs)
            model = "poly7 (eq. 9)" if response.backlash == "poly7" else "exact dead zone (eq. 8)"
            top.set_title(f"backlash: {model}\nrepeats per period to {response.periodicity_ref:.1e} of its "
                          f"peak-to-peak; |{response.method} − reference| ≤ {response.max_error_um:.1e} µm",
                          fontsize=8)
            contact = PAPER.micrometres(1.0)
            if np.min(response.dte_ref_um) < contact < np.max(response.dte_ref_um):
                top.axhline(contact, color="0.35", linestyle="-.", linewidth=0.8)
                top.annotate("x̃ = b: contact", (response.t_ms[-1], contact), xytext=(-3, 3),
                             textcoords="offset points", ha="right", va="bottom", fontsize=7, color="0.35")
            top.set_ylabel("dynamic transmission error x̃ [µm]")
            bottom.set_ylabel("dynamic mesh force [kN]")
            bottom.set_xlabel("t [ms] (0 at the start of the measured periods)")
            for ax in (top, bottom):
                for k in range(1, response.periods):
                    ax.axvline(k * response.mesh_period_ms, color="0.6", linestyle=":", linewidth=0.8)
                ax.grid(True, alpha=0.35)
            bottom.set_xlim(response.t_ms[0], response.t_ms[-1])
        handles, labels = _unique_legend(axes)
        handles.append(Line2D([], [], color="0.6", linestyle=":", linewidth=0.8))
        labels.append(f"mesh periods ({first.mesh_period_ms:.3g} ms)")
        fig.legend(handles, labels, loc="outside lower center",
                   ncols=len(labels), fontsize=8, frameon=False)
        width = int(TITLE_CHARS_PER_INCH * COLUMN_WIDTH * len(responses))
        fig.suptitle("\n".join(textwrap.wrap(one_line(figure_title(first.params)), width)), fontsize=9)
        return write_atomic(target, lambda temporary: save_png(fig, temporary))


def _unique_legend(axes) -> tuple[list, list[str]]:
    """The legend entries of all ``axes``, each label once (the columns share their methods' styles)."""
    handles, labels = [], []
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    return handles, labels


__all__ = [
    "BACKLASH_MODELS", "DEFAULT_METHOD", "DEFAULT_RTOL", "POINTS_PER_PERIOD", "BacklashComparison", "SteadyResponse",
    "backlash_function", "mesh_force", "period_drift", "poly7_vs_exact", "reference_trajectory", "stiffness_factor",
    "steady_response", "steady_responses", "steady_state_figure",
]

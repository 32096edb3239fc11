"""Issue 21, last bullet: why GearBDF fails SciPy's test_integration_const_jac -> results/benchmarks/const-jac.md.

Usage::

    .venv/bin/python benchmarks/const_jac_study.py                    # every table; writes the page (seconds)
    .venv/bin/python benchmarks/const_jac_study.py --only phase,scan  # those tables on stdout, nothing written

The case (SciPy's ``test_integration_const_jac``): the linear oscillator y' = J y, J = [[-1, -5], [1, 1]]
(eigenvalues ±2i), y(0) = (0, 2) on [0, 2], rtol 1e-3, atol 1e-6, the constant Jacobian given. The test's
figure is SciPy's ``compute_error``: the error in units of atol + rtol |y_true| of each component, normed over
the two and divided by sqrt 2; its bounds are 10 at the step points, 15 for the dense output on
``linspace(0, 2)`` (50 points), and nfev < 100, 0 < nlu < 15. The second component crosses zero at
t* = (pi - atan 2) / 2 = 1.0172, where its tolerance unit shrinks to about atol.

What is measured (reported, not asserted; every GearBDF run is on the Python kernel, ``kernel="python"``, the
reference: the subclasses below override its methods, which the compiled kernel never calls):

* **baseline**: GearBDF and SciPy's BDF on the case: the test's figures, counters, first step, and the
  error against each component's amplitude (max |y - y_true| / (rtol amplitude) on the dense grid, a phase-free
  global accuracy figure); the compiled kernel's row beside it where it is built;
* **(a) trace**: per step near the crossing, the error at the step point and the largest error of the dense
  output inside the step: does the dense output add anything to the step-end error?
* **(b) interpolants**: the dense figure on GearBDF's own steps with other interpolants (the predicted array,
  cubic Hermite, linear, and the exact flow from each step's y, a floor no interpolant can go below);
* **phase**: the error split in the eigen-coordinates of J: the complex mode w = (V^-1 y)[i] against the exact
  one, log|w / w_true| the amplitude error, arg(w / w_true) the phase error (radians); at a zero of y2 its
  error is the phase error times y2' / 2 (the amplitude error times y2, which vanishes there);
* **roots**: the per-step phase and amplitude error of constant-step BDF_q and SciPy's NDF_q on y' = 2i y at
  the step sizes the two solvers take at order 4;
* **increase**: GearBDF with the new column of an order increase taken from the exact solution (LSODE's rule
  is l[q] acor / (q+1)), and with the whole history exact at every order change;
* **(c) error constants**: GearBDF with the test quantities tq (and tq_down, tq_up) scaled, including CVODE's
  local constants tq / l[1] (``nordsieck.coefficients`` wrapped in gear's namespace, restored afterwards);
* **(d) step policy**: module constants of methods/gear.py patched (H0_ERROR, ETA_MAX, ETA_KEEP_BELOW, the
  biases; restored afterwards), ``max_order`` 1..4 and ``first_step``; and the orders in use at the crossing;
* **scan**: 35 neighbours of the case (rtol 5e-4 .. 2e-3 times the start phase s = 0 .. pi/2: t_span
  [s, s + 2], y0 = y_true(s)) for SciPy's BDF, GearBDF and three variants that pass or nearly pass the case:
  the dense figure of each, pass counts of the two bounds, medians of the amplitude figure and of nfev;
* **stiff**: what tq x 4 (the variant that passes most neighbours) costs on the stiff set (vdpol, rober,
  hires, orego, e5, pollu at rtol 1e-4, 1e-6, 1e-8 through the registry's ``gear-python``): nsteps and
  nfev_backend against GearBDF as it is.

Neither methods/gear.py nor methods/nordsieck.py is edited: the variants patch module attributes inside a
context manager that restores them, or subclass GearBDF.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy
from scipy.integrate import BDF, solve_ivp
from scipy.linalg import expm

import gear_harness.methods.gear as gear
from gear_harness.core import Request
from gear_harness.methods.gear import GearBDF, compiled_kernel_status
from gear_harness.methods.nordsieck import bdf_l_exact, evaluate
from gear_harness.provenance import commit_sentence, git_commit
from gear_harness.registry import get_method, get_problem

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "const-jac.md"
COMMAND = ".venv/bin/python benchmarks/const_jac_study.py"

# --- the case ------------------------------------------------------------------------------------
J = np.array([[-1.0, -5.0], [1.0, 1.0]])
RTOL, ATOL = 1e-3, 1e-6
SPAN = 2.0
#: the test's bounds: step points, dense output, nfev, nlu
STEP_BOUND, DENSE_BOUND, NFEV_BOUND, NLU_BOUND = 10.0, 15.0, 100, 15
#: each component's amplitude (y1 = -5 sin 2t, y2 = 2 cos 2t + sin 2t)
AMPLITUDE = np.array([[5.0], [math.sqrt(5.0)]])
#: the zero of y2 inside the span
T_CROSS = (math.pi - math.atan(2.0)) / 2.0
#: the steps shown in the trace, (a)
TRACE_WINDOW = (0.75, 1.3)
#: the steps shown in the phase table
PHASE_WINDOW = (0.4, 1.4)
#: the neighbours of the case
SCAN_RTOLS = (5e-4, 7e-4, 1e-3, 1.4e-3, 2e-3)
SCAN_SHIFTS = tuple(float(s) for s in np.round(np.linspace(0.0, math.pi / 2, 7), 3))
#: the stiff set and tolerances on which the cost of tq x 4 is counted (method gear-python, each problem's atol)
STIFF_PROBLEMS = ("vdpol", "rober", "hires", "orego", "e5", "pollu")
STIFF_RTOLS = (1e-4, 1e-6, 1e-8)
#: SciPy's NDF constants kappa_q (scipy/integrate/_ivp/bdf.py; Shampine & Reichelt 1997), written out here
#: because SciPy keeps them private
NDF_KAPPA = (0.0, -0.1850, -1.0 / 9.0, -0.0823, -0.0415, 0.0)


def fun(t, y):
    return J @ y


def exact(t) -> np.ndarray:
    """The exact solution at ``t`` (scalar or 1-D), shape (2, t.size)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    # + 0.0: y1(0) is +0, as in the test's y0 = (0, 2), not -0
    return np.vstack((-5.0 * np.sin(2.0 * t), 2.0 * np.cos(2.0 * t) + np.sin(2.0 * t))) + 0.0


def exact_derivative(t: float, k: int) -> np.ndarray:
    """The k-th derivative of the exact solution at ``t``: J^k y(t)."""
    return np.linalg.matrix_power(J, k) @ exact(t)[:, 0]


def compute_error(y: np.ndarray, y_true: np.ndarray, rtol: float, atol: float) -> np.ndarray:
    """SciPy's test figure: per column, the norm of the error in units of atol + rtol |y_true|, / sqrt(n)."""
    e = (y - y_true) / (atol + rtol * np.abs(y_true))
    return np.linalg.norm(e, axis=0) / np.sqrt(e.shape[0])


# --- eigen-coordinates: phase and amplitude ------------------------------------------------------
_EIGENVALUES, _V = np.linalg.eig(J)
MODE = int(np.argmax(_EIGENVALUES.imag))
V_INV = np.linalg.inv(_V)


def phase_amplitude(y: np.ndarray, t: float) -> tuple[float, float]:
    """(phase error [rad], amplitude error log|w / w_true|) of the state ``y`` at ``t`` in the mode +2i."""
    r = (V_INV @ y)[MODE] / (V_INV @ exact(t)[:, 0])[MODE]
    return float(np.angle(r)), float(np.log(abs(r)))


# --- running the solvers ---------------------------------------------------------------------------
def is_gear(method) -> bool:
    return isinstance(method, type) and issubclass(method, GearBDF)


def with_kernel(method, options: dict) -> dict:
    """``options`` with ``kernel="python"`` for a GearBDF class unless a kernel is named."""
    return {"kernel": "python", **options} if is_gear(method) else dict(options)


@dataclass(frozen=True)
class Figures:
    """The test's figures of one solve, and the amplitude figure."""

    steps: float  # max compute_error at the step points
    t_steps: float
    dense: float  # max compute_error of the dense output on linspace(t0, t0 + 2)
    t_dense: float
    nfev: int
    nlu: int
    nsteps: int
    h0: float
    amplitude: float  # max |y - y_true| / (rtol amplitude) on the dense grid

    @property
    def bounds_met(self) -> bool:
        """The test's two accuracy bounds."""
        return self.steps < STEP_BOUND and self.dense < DENSE_BOUND

    @property
    def passes(self) -> bool:
        """Every bound of the test (accuracy and counters)."""
        return self.bounds_met and self.nfev < NFEV_BOUND and 0 < self.nlu < NLU_BOUND


def run(method, rtol: float = RTOL, t0: float = 0.0, **options) -> Figures:
    """One solve of the case (or of a neighbour: start ``t0`` on the exact solution, tolerance ``rtol``)."""
    name = method if isinstance(method, str) else method.__name__
    res = solve_ivp(fun, [t0, t0 + SPAN], exact(t0)[:, 0], method=method, rtol=rtol, atol=ATOL, dense_output=True,
                    jac=J, **with_kernel(method, options))
    if not res.success:
        raise RuntimeError(f"{name} {options} failed on the case at rtol={rtol:g}, t0={t0:g}: {res.message}")
    tc = np.linspace(t0, t0 + SPAN)
    es = compute_error(res.y, exact(res.t), rtol, ATOL)
    yc = res.sol(tc)
    ed = compute_error(yc, exact(tc), rtol, ATOL)
    return Figures(steps=float(es.max()), t_steps=float(res.t[es.argmax()]), dense=float(ed.max()),
                   t_dense=float(tc[ed.argmax()]), nfev=int(res.nfev), nlu=int(res.nlu), nsteps=res.t.size - 1,
                   h0=float(res.t[1] - res.t[0]),
                   amplitude=float((np.abs(yc - exact(tc)) / (rtol * AMPLITUDE)).max()))


@dataclass
class Step:
    """One accepted step of a solver driven by hand."""

    t_old: float
    t: float
    q: int  # the order used in the step
    y: np.ndarray
    dense: Callable  # the step's dense output
    y_old: np.ndarray
    zn: np.ndarray | None = None  # GearBDF: the corrected history the dense output evaluates
    zp: np.ndarray | None = None  # GearBDF: the predicted history of the step
    h: float = 0.0  # GearBDF: the step size zn is scaled to

    @property
    def size(self) -> float:
        return self.t - self.t_old


def steps_of(cls, **options) -> list[Step]:
    """The accepted steps of ``cls`` (GearBDF, a subclass, or SciPy's BDF) on the case."""
    solver = cls(fun, 0.0, exact(0.0)[:, 0], SPAN, rtol=RTOL, atol=ATOL, jac=J, **with_kernel(cls, options))
    out = []
    while solver.status == "running":
        q_before, y_old = solver.order, solver.y.copy()
        message = solver.step()
        if solver.status == "failed":
            raise RuntimeError(f"{cls.__name__} failed on the case at t={solver.t:g}: {message}")
        step = Step(t_old=solver.t_old, t=solver.t, q=solver.order if is_gear(cls) else q_before,
                    y=solver.y.copy(), dense=solver.dense_output(), y_old=y_old)
        if is_gear(cls):  # the order changes at the start of the next step: solver.order is the step's
            step.zn = step.dense.zn.copy()
            step.zp = solver.zp[: step.zn.shape[0]].copy()
            step.h = solver.h
        out.append(step)
    return out


@contextlib.contextmanager
def patched(module, **values) -> Iterator[None]:
    """Module attributes set to ``values`` for the duration, then restored."""
    missing = [name for name in values if not hasattr(module, name)]
    if missing:
        raise AttributeError(f"{module.__name__} has no attribute(s) {', '.join(missing)} to patch")
    old = {name: getattr(module, name) for name in values}
    for name, value in values.items():
        setattr(module, name, value)
    try:
        yield
    finally:
        for name, value in old.items():
            setattr(module, name, value)


def l1(q: int) -> float:
    """l[1] of BDF order q (1 for q = 0)."""
    return float(bdf_l_exact(q)[1]) if q >= 1 else 1.0


def scaled_tq(scale: Callable[[int, str], float]):
    """A context in which GearBDF's coefficients have tq, tq_down and tq_up multiplied by ``scale(q, which)``,
    which = "q", "down" or "up" (``coefficients`` is replaced in gear's namespace, where GearBDF.__init__
    reads it)."""
    original = gear.coefficients

    def coefficients(family, q):
        c = original(family, q)
        return dataclasses.replace(c, tq=c.tq * scale(q, "q"), tq_down=c.tq_down * scale(q, "down"),
                                   tq_up=c.tq_up * scale(q, "up"))

    return patched(gear, coefficients=coefficients)


def cvode_local_q(q: int, which: str) -> float:
    """tq / l[1] at order q, the others as they are (CVODE's local error constant for the error test)."""
    return 1.0 / l1(q) if which == "q" else 1.0


def cvode_local_all(q: int, which: str) -> float:
    """All three test quantities divided by l[1] of their own order (q - 1, q, q + 1)."""
    return 1.0 / l1({"q": q, "down": q - 1, "up": q + 1}[which])


class ExactIncrease(GearBDF):
    """GearBDF whose new column on an order increase is the exact h^(q+1) y^(q+1)(t_n) / (q+1)! (Python kernel
    only: the compiled kernel does not call ``_change_order``)."""

    def _change_order(self, q_new: int) -> None:
        q = self.order
        super()._change_order(q_new)
        if q_new == q + 1:
            self.zn[q_new] = self.h**q_new * exact_derivative(self.t, q_new) / math.factorial(q_new)


class ExactHistory(GearBDF):
    """GearBDF whose whole history is replaced by the exact Taylor coefficients at every order change."""

    def _change_order(self, q_new: int) -> None:
        super()._change_order(q_new)
        for j in range(1, q_new + 1):
            self.zn[j] = self.h**j * exact_derivative(self.t, j) / math.factorial(j)


# --- formatting ---------------------------------------------------------------------------------------
def verdict(fig: Figures) -> str:
    return "pass" if fig.passes else "**fail**"


def figure_row(name: str, fig: Figures) -> str:
    return (f"| {name} | {fig.steps:.1f} (t={fig.t_steps:.3f}) | {fig.dense:.1f} (t={fig.t_dense:.3f}) | {fig.nfev} | "
            f"{fig.nlu} | {fig.nsteps} | {fig.amplitude:.2f} | {verdict(fig)} |")


FIGURE_HEADER = ["| variant | step points (bound 10) | dense (bound 15) | nfev | nlu | nsteps | max err / (rtol amp) | "
                 "test |", "|---|---:|---:|---:|---:|---:|---:|:--|"]


def command(section: str) -> str:
    return f"Command: `{COMMAND} --only {section}`."


@dataclass
class Section:
    key: str
    title: str
    lines: list[str]


FACTS: dict = {}  # what the summary quotes, filled in by the sections


# --- the sections -----------------------------------------------------------------------------------
def kernel_checks() -> list[tuple[str, type, Callable]]:
    """(name, solver class, context) of variants run on both kernels in the baseline section."""
    return [("tq, tq_down, tq_up x 4 (coefficients patched in gear's namespace)", GearBDF,
             lambda: scaled_tq(lambda q, w: 4.0)),
            ("ETA_MAX = 2 (a module constant)", GearBDF, lambda: patched(gear, ETA_MAX=2.0)),
            ("the subclass ExactIncrease (an overridden _change_order)", ExactIncrease, contextlib.nullcontext)]


def section_baseline() -> Section:
    gear_fig, scipy_fig = run(GearBDF), run("BDF")
    FACTS.update(gear=gear_fig, scipy=scipy_fig)
    lines = ["| solver | nsteps | nfev | nlu | h0 | step points (bound 10) | dense (bound 15) | max err / (rtol amp) "
             "| test |", "|---|---:|---:|---:|---:|---:|---:|---:|:--|"]
    rows = [("GearBDF, Python kernel", gear_fig)]
    why = compiled_kernel_status()
    if why is None:
        rows.append(("GearBDF, compiled kernel", run(GearBDF, kernel="compiled")))
    rows.append(("SciPy BDF", scipy_fig))
    for name, f in rows:
        lines.append(f"| {name} | {f.nsteps} | {f.nfev} | {f.nlu} | {f.h0:.3g} | {f.steps:.1f} (t={f.t_steps:.3f}) "
                     f"| {f.dense:.1f} (t={f.t_dense:.3f}) | {f.amplitude:.2f} | {verdict(f)} |")
    y0 = exact(0.0)[:, 0]
    f0 = fun(0.0, y0)
    with np.errstate(divide="ignore"):
        hub = float(np.min((gear.HUB_FACTOR * np.abs(y0) + ATOL + RTOL * np.abs(y0)) / np.abs(f0)))
    lines += ["", f"GearBDF's first step, {gear_fig.h0:.3g}, comes from CVODE's bounds on it alone: the upper "
              f"bound is the step that changes a component by HUB_FACTOR = {gear.HUB_FACTOR:g} of itself plus its "
              f"tolerance, {hub:.3g} here because y1(0) = 0, and even that step commits less than H0_ERROR, so "
              "H0_ERROR does not enter (its rows in (d) equal the baseline)."]
    if why is None:
        lines += ["", "Which variants reach the compiled kernel (the same variant run on both kernels):", ""]
        for name, method, context in kernel_checks():
            with context():
                same = run(method) == run(method, kernel="compiled")
            outcome = "the same figures on both" if same else "different figures: it reaches the Python kernel only"
            lines.append(f"- {name}: {outcome}.")
    else:
        lines.append(f"The compiled kernel is not shown: {why}.")
    return Section("baseline", "Baseline: the test's figures", lines)


def section_trace() -> Section:
    lines = ["| solver | t_old | t | h | q | err y1 at t | err y2 at t | y2 err in tol. units at t | "
             "max abs dense err inside the step (y1, y2) |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, cls in (("GearBDF", GearBDF), ("SciPy BDF", BDF)):
        for st in steps_of(cls):
            if not TRACE_WINDOW[0] < st.t < TRACE_WINDOW[1]:
                continue
            tt = np.linspace(st.t_old, st.t, 41)
            inside = np.abs(st.dense(tt) - exact(tt)).max(axis=1)
            e = st.y - exact(st.t)[:, 0]
            units = abs(e[1]) / (ATOL + RTOL * abs(exact(st.t)[1, 0]))
            lines.append(f"| {name} | {st.t_old:.4f} | {st.t:.4f} | {st.size:.4f} | {st.q} | {e[0]:+.2e} | "
                         f"{e[1]:+.2e} | {units:.1f} | {inside[0]:.2e}, {inside[1]:.2e} |")
            if name == "GearBDF" and st.t_old < T_CROSS <= st.t:
                FACTS["crossing_step"] = (st.t_old, st.t, abs(e[1]), inside[1])
            if name == "GearBDF" and st.t < T_CROSS:
                FACTS["before_crossing"] = (st.t, e[1], units)
    t_old, t, e_end, e_inside = FACTS["crossing_step"]
    t_b, e_b, u_b = FACTS["before_crossing"]
    lines += ["", f"GearBDF's step {t_old:.4f}-{t:.4f} holds the crossing t* = {T_CROSS:.4f}: |err y2| {e_end:.2e} at "
              f"its end, {e_inside:.2e} at most inside it. The step point before it (t = {t_b:.4f}) already has a y2 "
              f"error of {e_b:+.2e}, {u_b:.1f} tolerance units of y2 alone; it meets the step-point bound only "
              "because the norm averages in y1 and no step point lands nearer the zero."]
    return Section("trace", "(a) Step points against dense output, near the crossing", lines)


def section_interpolants() -> Section:
    steps = steps_of(GearBDF)
    tc = np.linspace(0.0, SPAN)

    def value(kind: str, t: float) -> np.ndarray:
        st = next(s for s in steps if s.t_old <= t <= s.t)
        x = (t - st.t) / st.h
        th = (t - st.t_old) / st.size
        if kind == "corrected zn (GearBDF's dense output)":
            return evaluate(st.zn, x)
        if kind == "predicted zp of the step":
            return evaluate(st.zp, x)
        if kind == "linear":
            return (1 - th) * st.y_old + th * st.y
        if kind == "cubic Hermite (y, f at both ends)":
            f0, f1 = fun(0, st.y_old), fun(0, st.y)
            h00, h10 = 2 * th**3 - 3 * th**2 + 1, th**3 - 2 * th**2 + th
            h01, h11 = -2 * th**3 + 3 * th**2, th**3 - th**2
            return h00 * st.y_old + h10 * st.size * f0 + h01 * st.y + h11 * st.size * f1
        return expm(J * (t - st.t)) @ st.y  # the exact flow through the step's end value

    kinds = ("corrected zn (GearBDF's dense output)", "predicted zp of the step", "cubic Hermite (y, f at both ends)",
             "linear", "exact flow from the step's y (the floor)")
    lines = ["| interpolant on GearBDF's steps | dense figure (bound 15) | at t |", "|---|---:|---:|"]
    for kind in kinds:
        e = compute_error(np.array([value(kind, t) for t in tc]).T, exact(tc), RTOL, ATOL)
        lines.append(f"| {kind} | {e.max():.1f} | {tc[e.argmax()]:.4f} |")
        FACTS[f"interp {kind.split()[0]}"] = float(e.max())
    return Section("interpolants", "(b) Other interpolants on the same steps", lines)


def phase_trace(cls, **options) -> list[tuple[Step, float, float, float]]:
    """(step, phase error, amplitude error, phase added by the step) per step."""
    out, prev = [], 0.0
    for st in steps_of(cls, **options):
        ph, am = phase_amplitude(st.y, st.t)
        out.append((st, ph, am, ph - prev))
        prev = ph
    return out


def steady_increments(trace) -> tuple[int, list[float]]:
    """The order in use at t*, and the phase each step at that order adds before t* (the steps of the run of
    that order that end before t*, but its first, which also carries the change of q and h)."""
    i = next(k for k, x in enumerate(trace) if x[0].t_old <= T_CROSS <= x[0].t)
    q = trace[i][0].q
    lo = i
    while lo > 0 and trace[lo - 1][0].q == q:
        lo -= 1
    return q, [x[3] for x in trace[lo + 1 : i]]


def section_phase() -> Section:
    lines = ["| solver | t | h | q | amplitude err | phase err [rad] | phase added by the step |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    notes = []
    yc_true = exact(T_CROSS)[:, 0]
    y2_rate = exact_derivative(T_CROSS, 1)[1]
    for name, cls in (("GearBDF", GearBDF), ("SciPy BDF", BDF)):
        trace = phase_trace(cls)
        for st, ph, am, inc in trace:
            if PHASE_WINDOW[0] < st.t < PHASE_WINDOW[1]:
                lines.append(f"| {name} | {st.t:.4f} | {st.size:.4f} | {st.q} | {am:+.2e} | {ph:+.2e} | {inc:+.2e} |")
        low = [x for x in trace if x[0].q < 4 and x[0].t < T_CROSS]
        q4 = [x for x in trace if x[0].q == 4 and x[0].t_old < T_CROSS]
        st_c = next(x[0] for x in trace if x[0].t_old <= T_CROSS <= x[0].t)
        yc = st_c.dense(np.array([T_CROSS]))[:, 0]
        ph_c, am_c = phase_amplitude(yc, T_CROSS)
        predicted_phase = ph_c / 2 * y2_rate
        _, incs = steady_increments(trace)
        # the same split at the test's worst grid point, where y2 is not quite zero
        t_w = FACTS["gear"].t_dense if "gear" in FACTS else run(GearBDF).t_dense
        st_w = next(x[0] for x in trace if x[0].t_old <= t_w <= x[0].t)
        yw = st_w.dense(np.array([t_w]))[:, 0]
        ph_w, am_w = phase_amplitude(yw, t_w)
        yw_true = exact(t_w)[:, 0]
        split_w = (yw[1] - yw_true[1], ph_w / 2 * exact_derivative(t_w, 1)[1], am_w * yw_true[1])
        zero = None
        for (s0, p0, *_), (s1, p1, *_) in zip(trace, trace[1:]):
            if s1.t < T_CROSS + 0.2 and s0.t > 0.3 and p0 < 0 <= p1:
                zero = s0.t + (s1.t - s0.t) * (-p0) / (p1 - p0)
        FACTS[name] = dict(phase=ph_c, amp=am_c, low=(low[-1][0].t, low[-1][1]), pred=predicted_phase,
                           meas=yc[1] - yc_true[1], incs=(min(incs), max(incs), statistics.median(incs)), zero=zero,
                           amp_run=trace[-1][2])
        notes.append(
            f"{name}: after its order 1-3 steps (to t = {low[-1][0].t:.3f}) phase error {low[-1][1]:+.2e} rad; "
            f"its order-4 steps that end before t* add {min(incs):+.2e} .. {max(incs):+.2e} rad each (median "
            f"{statistics.median(incs):+.2e}; the first order-4 step, which also changed q and h, "
            f"{q4[0][3]:+.2e}); at t* (dense output) phase error {ph_c:+.2e} rad, amplitude error {am_c:+.2e}. "
            f"The y2 error there, {yc[1] - yc_true[1]:+.3e}, against the phase part (phase/2) y2'(t*) = "
            f"{predicted_phase:+.3e} (the amplitude part, amplitude error times y2, is zero at t*); at the test's "
            f"worst grid point t = {t_w:.4f} (y2 = {yw_true[1]:+.4f}) the y2 error {split_w[0]:+.3e} against "
            f"{split_w[1]:+.3e} (phase) {split_w[2]:+.1e} (amplitude)"
            + (f"; its phase error crosses zero at t = {zero:.3f} (step points, linear between)." if zero else "."))
    lines += [""] + notes
    return Section("phase", "Phase and amplitude, by eigen-modes of J (eigenvalues ±2i)", lines)


def principal_root(q: int, z: complex, kappa: float = 0.0) -> complex:
    """The principal root zeta of sum_{j=1..q} (1/j) (1 - 1/zeta)^j - kappa gamma_q (1 - 1/zeta)^(q+1) = z:
    constant-step BDF_q (kappa = 0) or NDF_q on y' = lambda y, z = h lambda."""
    poly = np.polynomial.Polynomial
    nabla = poly([1.0, -1.0])  # in w = 1/zeta
    gamma_q = sum(1.0 / j for j in range(1, q + 1))
    p = sum((nabla**j) * (1.0 / j) for j in range(1, q + 1)) - z - kappa * gamma_q * nabla ** (q + 1)
    zeta = 1.0 / p.roots()
    return complex(zeta[np.argmin(np.abs(zeta - np.exp(z)))])


def section_roots() -> Section:
    gear_q4 = [s.size for s in steps_of(GearBDF) if s.q == 4 and s.t_old < T_CROSS]
    scipy_q4 = [s.size for s in steps_of(BDF) if s.q == 4 and s.t_old < T_CROSS]
    sizes = [(f"GearBDF order 4, before t*: {gear_q4[0]:.4f}", gear_q4[0]),
             (f"GearBDF order 4, over t*: {gear_q4[-1]:.4f}", gear_q4[-1]),
             (f"SciPy BDF order 4: {scipy_q4[0]:.4f}", scipy_q4[0])]
    lines = ["| step size h | formula | phase err per step [rad] | amplitude err per step |", "|---|---|---:|---:|"]
    for label, h in sizes:
        for q in (3, 4):
            for name, kappa in (("BDF", 0.0), ("NDF", NDF_KAPPA[q])):
                z = 2j * h
                r = principal_root(q, z, kappa) / np.exp(z)
                lines.append(f"| {label} | {name}{q} | {np.angle(r):+.2e} | {np.log(abs(r)):+.2e} |")
    return Section("roots", "Constant-step phase error per step on y' = 2i y (principal root against e^z)", lines)


def section_increase() -> Section:
    lines = [FIGURE_HEADER[0] + " order at t*: phase added per step before t* [rad] |", FIGURE_HEADER[1] + "---:|"]
    for name, cls in (("GearBDF as is", GearBDF), ("new column on q -> q+1 exact", ExactIncrease),
                      ("whole history exact at every order change", ExactHistory)):
        q, incs = steady_increments(phase_trace(cls))
        fig = run(cls)
        FACTS[f"increase {cls.__name__}"] = fig
        lines.append(figure_row(name, fig) + f" {q}: {min(incs):+.1e} .. {max(incs):+.1e} |")
    return Section("increase", "The new column of an order increase", lines)


def section_tq() -> Section:
    variants: list[tuple[str, Callable[[int, str], float]]] = [
        ("as is (LSODE's tq, the error as it enters the global error)", lambda q, w: 1.0),
        ("tq / l[1] at q (CVODE's local constant), tq_down and tq_up as is", cvode_local_q),
        ("tq, tq_down, tq_up all / l[1] of their own order", cvode_local_all),
    ] + [(f"all three x {s:g}", lambda q, w, s=s: s) for s in (0.5, 2.0, 3.0, 4.0)]
    lines = list(FIGURE_HEADER)
    for name, scale in variants:
        with scaled_tq(scale):
            fig = run(GearBDF)
        FACTS[f"tq {name}"] = fig
        if not name.startswith("as is"):
            FACTS.setdefault("variants", []).append((name, fig))
        lines.append(figure_row(name, fig))
    return Section("tq", "(c) Error constants (test quantities)", lines)


BIAS_20 = {"BIAS_SAME": 20.0, "BIAS_DOWN": 20.0, "BIAS_UP": 20.0 * 10.0 / 6.0}


def policy_variants() -> list[tuple[str, dict, dict]]:
    """(name, module constants to patch, solver options)."""
    out = [("as is", {}, {})]
    out += [(f"H0_ERROR = {v:g} (as is {gear.H0_ERROR:g})", {"H0_ERROR": v}, {}) for v in (0.25, 0.05, 0.001)]
    out += [(f"ETA_MAX = {v:g} (as is {gear.ETA_MAX:g})", {"ETA_MAX": v}, {}) for v in (1e4, 5.0, 2.0)]
    out += [(f"ETA_KEEP_BELOW = {v:g} (as is {gear.ETA_KEEP_BELOW:g})", {"ETA_KEEP_BELOW": v}, {})
            for v in (1.2, 1.0, 2.0)]
    for b in (3.0, 10.0, 20.0):
        out.append((f"BIAS_SAME = BIAS_DOWN = {b:g}, BIAS_UP = {b * 10 / 6:.3g} (as is {gear.BIAS_SAME:g}, "
                    f"{gear.BIAS_UP:g})", {"BIAS_SAME": b, "BIAS_DOWN": b, "BIAS_UP": b * 10.0 / 6.0}, {}))
    out.append(("BIAS_UP = 6", {"BIAS_UP": 6.0}, {}))
    out += [(f"max_order = {q}", {}, {"max_order": q}) for q in (1, 2, 3, 4)]
    out += [(f"first_step = {v:g}", {}, {"first_step": v}) for v in (1e-4, 1e-3, 1e-2)]
    return out


def section_policy() -> Section:
    lines = list(FIGURE_HEADER)
    for name, constants, options in policy_variants():
        with patched(gear, **constants):
            fig = run(GearBDF, **options)
        FACTS[f"policy {name}"] = fig
        if name != "as is":
            FACTS.setdefault("variants", []).append((name, fig))
        lines.append(figure_row(name, fig))
    lines += ["", "Orders in use at the crossing t*:", ""]
    for name, cls in (("GearBDF", GearBDF), ("SciPy BDF", BDF)):
        steps = steps_of(cls)
        i = next(k for k, s in enumerate(steps) if s.t_old <= T_CROSS <= s.t)
        lo = hi = i
        while lo > 0 and steps[lo - 1].q == steps[i].q:
            lo -= 1
        while hi + 1 < len(steps) and steps[hi + 1].q == steps[i].q:
            hi += 1
        lines.append(f"- {name}: order {steps[i].q} from t = {steps[lo].t_old:.3f} to {steps[hi].t:.3f}.")
    return Section("policy", "(d) Step-size and order policy, max_order, first step", lines)


def scan(method, make_context: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext,
         **options) -> dict[tuple[float, float], Figures]:
    with make_context():
        return {(r, s): run(method, rtol=r, t0=s, **options) for r in SCAN_RTOLS for s in SCAN_SHIFTS}


def scan_variants() -> list[tuple[str, object, Callable, dict]]:
    """(name, method, context, options) of the scan."""
    return [("SciPy BDF", "BDF", contextlib.nullcontext, {}), ("GearBDF", GearBDF, contextlib.nullcontext, {}),
            ("GearBDF max_order = 3", GearBDF, contextlib.nullcontext, {"max_order": 3}),
            ("GearBDF tq, tq_down, tq_up x 4", GearBDF, lambda: scaled_tq(lambda q, w: 4.0), {}),
            ("GearBDF BIAS_SAME = BIAS_DOWN = 20, BIAS_UP = 33.3", GearBDF, lambda: patched(gear, **BIAS_20), {})]


def section_scan() -> Section:
    lines = []
    summary = ["| solver | the case: step points / dense / nfev | neighbours passing both bounds | "
               "max err / (rtol amp): median, max | nfev median |", "|---|---:|---:|---:|---:|"]
    for name, method, context, options in scan_variants():
        grid = scan(method, context, **options)
        case = grid[(RTOL, 0.0)]
        passes = sum(f.bounds_met for f in grid.values())
        amps = [f.amplitude for f in grid.values()]
        nfev = statistics.median(f.nfev for f in grid.values())
        FACTS[f"scan {name}"] = (passes, len(grid), statistics.median(amps))
        summary.append(f"| {name} | {case.steps:.1f} / {case.dense:.1f} / {case.nfev} | {passes}/{len(grid)} | "
                       f"{statistics.median(amps):.2f}, {max(amps):.2f} | {nfev:.0f} |")
        if name in ("SciPy BDF", "GearBDF"):
            lines += [f"{name}: the dense figure (bound 15; * = a bound of the test missed), rows rtol, columns "
                      "the start phase s:", "",
                      "| rtol | " + " | ".join(f"s = {s:.3f}" for s in SCAN_SHIFTS) + " |",
                      "|---:|" + "---:|" * len(SCAN_SHIFTS)]
            for r in SCAN_RTOLS:
                cells = [f"{grid[(r, s)].dense:.1f}{'' if grid[(r, s)].bounds_met else '*'}" for s in SCAN_SHIFTS]
                lines.append(f"| {r:.1e} | " + " | ".join(cells) + " |")
            lines.append("")
    return Section("scan", "The 35 neighbours of the case", lines + summary)


def section_stiff() -> Section:
    method = get_method("gear-python")
    lines = ["| problem | rtol | status | nsteps as is / x 4 | ratio | nfev_backend as is / x 4 | ratio |",
             "|---|---:|:--|---:|---:|---:|---:|"]
    ratios = []
    for name in STIFF_PROBLEMS:
        problem = get_problem(name)
        for rtol in STIFF_RTOLS:
            base = method.solve(problem, Request(rtol=rtol))
            with scaled_tq(lambda q, w: 4.0):
                x4 = method.solve(problem, Request(rtol=rtol))
            b, v = base.counters, x4.counters
            ratios.append((v.nsteps / b.nsteps, v.nfev_backend / b.nfev_backend))
            lines.append(f"| {name} | {rtol:g} | {base.status} / {x4.status} | {b.nsteps} / {v.nsteps} | "
                         f"{ratios[-1][0]:.2f} | {b.nfev_backend} / {v.nfev_backend} | {ratios[-1][1]:.2f} |")
    FACTS["stiff"] = ratios
    steps, calls = [r[0] for r in ratios], [r[1] for r in ratios]
    lines += ["", f"tq x 4 costs nsteps x {min(steps):.2f} .. {max(steps):.2f} and nfev_backend x {min(calls):.2f} .. "
              f"{max(calls):.2f} (medians {statistics.median(steps):.2f}, {statistics.median(calls):.2f})."]
    return Section("stiff", "What tq x 4 costs on the stiff set", lines)


SECTIONS: dict[str, Callable[[], Section]] = {
    "baseline": section_baseline, "trace": section_trace, "interpolants": section_interpolants,
    "phase": section_phase, "roots": section_roots, "increase": section_increase, "tq": section_tq,
    "policy": section_policy, "scan": section_scan, "stiff": section_stiff,
}


def summary() -> list[str]:
    """The answer in three sentences, from the figures measured (the sections must all have run)."""
    g, s = FACTS["gear"], FACTS["scipy"]
    gp, sp = FACTS["GearBDF"], FACTS["SciPy BDF"]
    variants = FACTS["variants"]
    passing = [name for name, f in variants if f.passes]
    tq_half, tq4 = FACTS["tq all three x 0.5"], FACTS["tq all three x 4"]
    sg, ss, q3 = FACTS["scan GearBDF"], FACTS["scan SciPy BDF"], FACTS["scan GearBDF max_order = 3"]
    tx4 = FACTS["scan GearBDF tq, tq_down, tq_up x 4"]
    first = (f"GearBDF fails the test on its dense output ({g.dense:.1f} tolerance units at t = {g.t_dense:.3f}, "
             f"bound 15; SciPy's BDF {s.dense:.1f}) because of the phase error of the oscillation where y2 crosses "
             f"zero: {gp['phase']:+.1e} rad at t* = {T_CROSS:.4f}, which alone predicts a y2 error of "
             f"{gp['pred']:+.2e} (measured {gp['meas']:+.2e}), already in the step-end values.")
    stiff_steps = [r[0] for r in FACTS["stiff"]]
    second = (f"It is not the interpolant (the exact flow from each step's y gives {FACTS['interp exact']:.1f}), "
              f"the error constant (tq x 0.5 .. x 4: dense {tq_half.dense:.1f} .. {tq4.dense:.1f}; x 4 misses "
              f"the step-point bound with {tq4.steps:.1f}, passes {tx4[0]} of the 35 neighbours and costs x "
              f"{min(stiff_steps):.2f} .. {max(stiff_steps):.2f} steps on the stiff set) or the step policy: of "
              f"{len(variants)} variants of the "
              f"constants, max_order and first step only {', '.join(passing) or 'none'} "
              f"pass{'es' if len(passing) == 1 else ''} the case")
    if "max_order = 3" in passing:
        second += (f", and it passes {q3[0]} of the 35 neighbours with a median amplitude figure of {q3[2]:.2f} "
                   f"rtol (GearBDF {sg[2]:.2f})")
    second += "."
    third = (f"SciPy's BDF passes by luck: its phase error, {sp['low'][1]:+.1e} rad after its order 1-3 steps, is "
             f"brought back through zero at t = {sp['zero']:.3f} by its order-4 steps just before the crossing, "
             f"while its error against the amplitude is {s.amplitude:.2f} rtol against GearBDF's "
             f"{g.amplitude:.2f}; on 35 neighbours of the case SciPy's BDF passes {ss[0]} and GearBDF {sg[0]} "
             f"(median amplitude figure {ss[2]:.2f} against {sg[2]:.2f}).")
    return [first, second, third]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", help=f"comma-separated sections to print, nothing written: {', '.join(SECTIONS)}")
    args = parser.parse_args(argv)
    keys = list(SECTIONS) if args.only is None else [k.strip() for k in args.only.split(",")]
    unknown = [k for k in keys if k not in SECTIONS]
    if unknown:
        parser.error(f"unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    start = time.perf_counter()
    sections = [SECTIONS[k]() for k in keys]
    body = []
    for sec in sections:
        body += [f"## {sec.title}", "", command(sec.key), "", *sec.lines, ""]
    if args.only is not None:
        print("\n".join(body))
        return 0
    wall = time.perf_counter() - start
    page = [
        "# test_integration_const_jac: why GearBDF fails it (issue 21)", "",
        " ".join(summary()), "",
        f"Written by `{COMMAND}` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} in {wall:.0f} s. "
        f"{commit_sentence(git_commit())} SciPy {scipy.__version__}, NumPy {np.__version__}. Every GearBDF row is "
        "the Python kernel (`kernel=\"python\"`); the variants patch module attributes of methods/gear.py "
        "before each solver is built, restored afterwards, or subclass GearBDF (the subclasses reach the Python "
        "kernel only; see the baseline section).", "",
        f"The case: y' = [[-1, -5], [1, 1]] y, y(0) = (0, 2), t in [0, 2], rtol {RTOL:g}, atol {ATOL:g}, the "
        "constant Jacobian given. Figures in SciPy's `compute_error` units (per component atol + rtol |y_true|, "
        "normed over the two, / sqrt 2); bounds: step points < 10, dense output on linspace(0, 2) < 15, nfev < 100, "
        "0 < nlu < 15. *max err / (rtol amp)*: max |y - y_true| / (rtol amplitude) over the dense grid, the error "
        "against each component's amplitude (5, sqrt 5), free of the zero crossing.", "",
        *body,
    ]
    OUT.write_text("\n".join(page).rstrip() + "\n")
    print(f"wrote {OUT.relative_to(ROOT)} in {wall:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

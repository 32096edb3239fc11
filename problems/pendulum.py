"""The nonlinear pendulum of Wang & Wen (2006), section 4.1, with its exact elliptic-function solution.

    θ'' + ω0² sin θ = 0,   ω0² = g / l,   θ(0) = θ0 = 0,   θ'(0) = θ'0

State ``y = [θ, θ']``. With θ(0) = 0 the motion is θ(t) = 2 arcsin(k sn(ω0 t | m)), m = k², where
``k = sin(θmax / 2) = θ'0 / (2 ω0)``; then θ'(t) = 2 k ω0 cn(ω0 t | m). The peak angle is
θmax = 2 arcsin(k) (energy conservation: ½ (l θ'0)² = g l (1 − cos θmax)); the paper prints
0.09586819289916 rad for g = 9.8 m/s², l = 1 m, θ'0 = 0.3 rad/s. The period is 4 K(m) / ω0.

Reference: Lawden, *Elliptic Functions and Applications*, Springer 1989, sec. 5.2 (the pendulum);
Abramowitz & Stegun 16 (sn, cn); the problem and the printed peak angle: Wang & Wen (2006), eq. 20–21
and Table 1.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ellipj, ellipk

from gear_harness.core import (
    Event,
    ExactReference,
    Parameter,
    Problem,
    ProblemFactory,
    QuantityOfInterest,
    SecondOrderForm,
)
from gear_harness.validate import bounded

#: the paper's data (section 4.1)
G_PAPER = 9.8  # m/s²
LENGTH_PAPER = 1.0  # m
OMEGA0_RATE_PAPER = 0.3  # θ'(0), rad/s
PEAK_ANGLE_PRINTED = 0.09586819289916  # rad, as printed in the paper


#: the most swings (spans of the small-swing period 2π sqrt(l/g)) a span may hold: at 1000 an explicit
#: Runge-Kutta pair (SciPy's RK45) at rtol 1e-10 takes 1.9e5 steps, well inside RunOptions.max_steps
MAX_SWINGS = 1000


def _below_separatrix(value: float) -> str | None:
    return None if value > 0 else "must be > 0 (θ'(0) = 0 is the rest state)"


def build(g: float, length: float, rate: float, t_end: float) -> Problem:
    """The pendulum with gravity ``g``, length ``length``, initial rate θ'(0) = ``rate``, on [0, t_end]."""
    w0 = math.sqrt(g / length)
    k = rate / (2.0 * w0)
    if not k < 1.0:
        raise ValueError(
            f"problem 'pendulum': parameter rate={rate!r} makes the pendulum go over the top "
            f"(k = rate/(2 sqrt(g/l)) = {k:.4g} ≥ 1); allowed: rate < {2.0 * w0:.6g}"
        )
    m = k * k
    w0_sq = w0 * w0

    def rhs(t, y):
        return np.array([y[1], -w0_sq * math.sin(y[0])])

    def jac(t, y):
        return np.array([[0.0, 1.0], [-w0_sq * math.cos(y[0]), 0.0]])

    def accel(t, x, v):
        return -w0_sq * np.sin(x)

    def symbolic(ops, t, y):
        return [y[1], -w0_sq * ops.sin(y[0])]

    def exact(t):
        sn, cn, _dn, _ph = ellipj(w0 * np.asarray(t, dtype=float), m)
        return np.column_stack([2.0 * np.arcsin(k * sn), 2.0 * k * w0 * cn])

    peak = 2.0 * math.asin(k)
    period = 4.0 * ellipk(m) / w0
    return Problem(
        name="pendulum",
        rhs=rhs,
        jac=jac,
        y0=np.array([0.0, rate]),
        t_span=(0.0, t_end),
        stiff=False,
        tags=frozenset({"nonstiff", "exact-reference", "paper"}),
        reference=ExactReference(
            solution=exact,
            t_end=t_end,
            source="θ(t) = 2 arcsin(k sn(ω0 t | k²)), θ'(t) = 2 k ω0 cn(ω0 t | k²) (Jacobi elliptic functions)",
        ),
        description=(
            f"nonlinear pendulum θ'' + (g/l) sin θ = 0, θ(0) = 0, θ'(0) = {rate:g} rad/s "
            f"(g = {g:g}, l = {length:g}; period {period:.6f} s, peak angle {peak:.14f} rad)"
        ),
        citation="Wang & Wen (2006), sec. 4.1, eq. 21 and Table 1; exact solution: Lawden (1989), sec. 5.2",
        second_order=SecondOrderForm(accel=accel, n_dof=1),
        qoi=(
            QuantityOfInterest(
                name="peak_angle",
                event=Event("theta_dot_zero", lambda t, y: y[1], direction=-1.0),
                value=lambda t, y: float(y[0]),
                exact=peak,
                description="the first maximum of θ, where θ' falls through 0",
                unit="rad",
            ),
        ),
        atol_for=lambda rtol: 1e-2 * rtol,
        params={"g": g, "length": length, "rate": rate, "t_end": t_end},
        component_names=("theta", "theta_dot"),
        symbolic=symbolic,
    )


def _swings_below_the_top(values: dict) -> str | None:
    """The factory's check: the pendulum swings (θ'(0) below the separatrix 2 sqrt(g/l)), and the span holds
    at most :data:`MAX_SWINGS` small-swing periods."""
    g, length, rate, t_end = values["g"], values["length"], values["rate"], values["t_end"]
    w0 = math.sqrt(g / length)
    k = rate / (2.0 * w0)
    if not k < 1.0:
        return (f"parameter rate={rate!r} makes the pendulum go over the top (k = rate/(2 sqrt(g/l)) = {k:.4g} ≥ 1); "
                f"allowed: rate < {2.0 * w0:.6g}")
    period = 2.0 * math.pi / w0
    if t_end > MAX_SWINGS * period:
        return (f"t_end={t_end!r} holds {t_end / period:.4g} swings of the small-swing period 2π sqrt(l/g) = "
                f"{period:.4g} s (g={g!r}, length={length!r}), more than a solve can take; allowed: "
                f"t_end ≤ {MAX_SWINGS * period:.4g} ({MAX_SWINGS} swings)")
    return None


pendulum = ProblemFactory(
    name="pendulum",
    build=build,
    parameters=(
        Parameter("g", G_PAPER, float, "gravity, m/s²",
                  check=bounded("g", 1e-3, 1e3, why="m/s²; a small moon's to more than the Sun's surface gravity")),
        Parameter("length", LENGTH_PAPER, float, "length l, m",
                  check=bounded("length", 1e-3, 1e3, why="m; a millimetre to a kilometre")),
        Parameter("rate", OMEGA0_RATE_PAPER, float, "initial rate θ'(0), rad/s", check=_below_separatrix),
        Parameter("t_end", 10.0, float, "end of the span, s (the paper gives none; 10 s is ≈ 5 periods)",
                  check=bounded("t_end", 1e-6, 1e4, why="s")),
    ),
    summary="the paper's nonlinear pendulum (sec. 4.1) with its exact elliptic solution",
    check=_swings_below_the_top,
)

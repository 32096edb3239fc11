"""Linear test equations with exact solutions: Prothero-Robinson and Dahlquist.

``prothero-robinson``: y' = λ (y − g(t)) + g'(t), y(0) = g(0), with g(t) = sin t, whose exact
solution is y = g(t) for every λ. The equation of A. Prothero and A. Robinson, *On the stability and
accuracy of one-step methods for solving stiff systems of ordinary differential equations*,
Math. Comp. 28 (1974) 145-162, written there for a general smooth g; it exposes order reduction of
implicit Runge-Kutta methods when h|λ| is large (Hairer & Wanner, *Solving ODEs II*, sec. IV.15).

``dahlquist``: y' = λ y, y(0) = 1, for one or more eigenvalues λ, the test equation of
G. Dahlquist, *A special stability problem for linear multistep methods*, BIT 3 (1963) 27-43. The
harness's state is real, so a complex λ = a + ib acts on two components (Re y, Im y) through the
real block [[a, −b], [b, a]]; the block carries λ and its conjugate.

Both are tagged "stiff" when the largest decay rate times the span, max(−Re λ)·(t_end − t0), is
at least :data:`STIFF_DECAY_PRODUCT`, and "nonstiff" otherwise.
"""

from __future__ import annotations

import cmath
import re

import numpy as np

from gear_harness.core import ExactReference, Parameter, Problem, ProblemFactory
from gear_harness.validate import bounded, number_text, parse_complex

#: max(−Re λ)·span from which a problem counts as stiff: a mode that decays that fast is gone after a
#: moment, yet an explicit method's stability bound h ≲ 3/|λ| keeps its steps small all along. (A mode
#: with a large imaginary part and a small real part is oscillatory, not stiff: every method must
#: resolve its oscillation, so it is not counted.)
STIFF_DECAY_PRODUCT = 1.0e3

#: what separates the eigenvalues in the text of dahlquist's ``lam`` (',' and '=' belong to the
#: command line's problem spec syntax, "name:key=value,key=value")
EIGENVALUE_SEPARATORS = r"[;\s]+"

PROTHERO_ROBINSON_CITATION = (
    "A. Prothero and A. Robinson, On the stability and accuracy of one-step methods for solving stiff systems "
    "of ordinary differential equations, Math. Comp. 28 (1974) 145-162; Hairer & Wanner, Solving ODEs II, "
    "sec. IV.15"
)
DAHLQUIST_CITATION = "G. Dahlquist, A special stability problem for linear multistep methods, BIT 3 (1963) 27-43"


def _stiffness_tags(max_decay_rate: float, span: float) -> tuple[bool, frozenset[str]]:
    stiff = max_decay_rate * span >= STIFF_DECAY_PRODUCT
    return stiff, frozenset({"stiff" if stiff else "nonstiff", "exact-reference", "linear"})


#: the largest |λ| accepted: stiffness ratios of real problems (chemical kinetics) reach about this; near 1e308
#: h λ overflows in an implicit method's iteration matrix
MAX_EIGENVALUE = 1.0e12
#: the most eigenvalues of dahlquist's ``lam`` (its Jacobian is dense: n ≤ 200)
MAX_EIGENVALUES = 100
#: the most oscillations (|Im λ| t_end / 2π) a span may hold: at 1000 an explicit Runge-Kutta pair (SciPy's RK45)
#: at rtol 1e-10 takes 1.9e5 steps, well inside RunOptions.max_steps
MAX_OSCILLATIONS = 1000
#: the span's end: from a microsecond-like moment to many time units
T_END_RANGE = (1e-6, 1e4)


# ---------------------------------------------------------------------------------------------
# Prothero-Robinson
# ---------------------------------------------------------------------------------------------


def build_prothero_robinson(lam: float, t_end: float) -> Problem:
    """y' = lam (y − sin t) + cos t, y(0) = 0 on [0, t_end]; exact y = sin t."""

    def rhs(t, y):
        return lam * (y - np.sin(t)) + np.cos(t)

    def jac(t, y):
        return np.array([[lam]])

    def exact(t):
        return np.sin(np.asarray(t, dtype=float))[:, None]

    stiff, tags = _stiffness_tags(-lam, t_end)
    return Problem(
        name="prothero-robinson",
        rhs=rhs,
        jac=jac,
        y0=np.array([0.0]),
        t_span=(0.0, t_end),
        stiff=stiff,
        tags=tags,
        reference=ExactReference(solution=exact, t_end=t_end, source="y(t) = g(t) = sin t"),
        description=(
            f"Prothero-Robinson equation y' = λ (y - g) + g', g = sin t, λ = {lam:g}, on [0, {t_end:g}]; "
            "exact y = sin t"
        ),
        citation=PROTHERO_ROBINSON_CITATION,
        atol_for=lambda rtol: rtol,  # |y| ≤ 1 and y passes through 0
        params={"lam": lam, "t_end": t_end},
    )


prothero_robinson = ProblemFactory(
    name="prothero-robinson",
    build=build_prothero_robinson,
    parameters=(
        Parameter("lam", -1.0e4, float, "the stiffness λ of y' = λ (y - g) + g'",
                  check=bounded("lam", -MAX_EIGENVALUE, 0.0, high_open=True,
                                why="for instance -1e4; tested down to -1e6")),
        Parameter("t_end", 10.0, float, "end of the span [0, t_end]", check=bounded("t_end", *T_END_RANGE)),
    ),
    summary="y' = λ (y - sin t) + cos t, exact y = sin t (Prothero & Robinson 1974)",
)


# ---------------------------------------------------------------------------------------------
# Dahlquist
# ---------------------------------------------------------------------------------------------


def parse_eigenvalues(value: str | complex | float | list | tuple) -> tuple[complex, ...]:
    """The eigenvalues in ``value``: a text of numbers separated by ';' or spaces ("-1;-1e4;-1+10j"),
    a number, or a sequence of numbers. Raises ``ValueError`` for anything else or an empty list."""
    if isinstance(value, str):
        tokens = [token for token in re.split(EIGENVALUE_SEPARATORS, value.strip()) if token]
        try:
            eigenvalues = tuple(complex(token) for token in tokens)
        except ValueError:
            raise ValueError(f"cannot read {value!r} as numbers separated by ';' or spaces") from None
    elif isinstance(value, (int, float, complex)):
        eigenvalues = (complex(value),)
    else:
        eigenvalues = tuple(complex(v) for v in value)
    if not eigenvalues:
        raise ValueError("no eigenvalue given")
    return eigenvalues


def _eigenvalue_text(lam: complex) -> str:
    return repr(lam.real) if lam.imag == 0 else repr(lam).strip("()")


def _check_eigenvalues(value) -> str | None:
    allowed = (
        "allowed: one or more numbers separated by ';' or spaces (e.g. '-1;-100;-1e4+10j'), each with "
        "Re λ < 0, or Re λ = 0 and Im λ ≠ 0"
    )
    try:
        eigenvalues = parse_eigenvalues(value)
    except (TypeError, ValueError) as exc:
        return f"is not a list of eigenvalues ({exc}); {allowed}"
    infinite = [lam for lam in eigenvalues if not cmath.isfinite(lam)]
    if infinite:
        return f"has eigenvalue(s) {', '.join(map(_eigenvalue_text, infinite))} that are not finite; {allowed}"
    if isinstance(value, str):
        for token in re.split(EIGENVALUE_SEPARATORS, value.strip()):
            try:
                if token:
                    parse_complex(token)
            except ValueError:
                return (f"has {token!r}, which is not an ASCII number as Python writes it (such as -1, 2.5e3 or "
                        f"-1+10j: no underscores, other digits or spaces); {allowed}")
    bad = [lam for lam in eigenvalues if not (lam.real < 0 or (lam.real == 0 and lam.imag != 0))]
    if bad:
        return f"has eigenvalue(s) {', '.join(map(_eigenvalue_text, bad))} with Re λ > 0 or λ = 0; {allowed}"
    large = [lam for lam in eigenvalues if abs(lam) > MAX_EIGENVALUE]
    if large:
        return (f"has eigenvalue(s) {', '.join(map(_eigenvalue_text, large))} with |λ| > "
                f"{number_text(MAX_EIGENVALUE)}; {allowed} and |λ| ≤ {number_text(MAX_EIGENVALUE)}")
    if len(eigenvalues) > MAX_EIGENVALUES:
        return f"has {len(eigenvalues)} eigenvalues; {allowed}, at most {MAX_EIGENVALUES} of them"
    return None


def _oscillations_fit(values: dict) -> str | None:
    """The factory's check: the span holds at most :data:`MAX_OSCILLATIONS` oscillations of the fastest mode."""
    fastest = max(abs(lam.imag) for lam in parse_eigenvalues(values["lam"]))
    oscillations = fastest * values["t_end"] / (2.0 * cmath.pi)
    if oscillations <= MAX_OSCILLATIONS:
        return None
    most = MAX_OSCILLATIONS * 2.0 * cmath.pi / fastest
    return (f"lam={values['lam']!r} with t_end={values['t_end']!r} holds {oscillations:.4g} oscillations of the "
            f"eigenvalue with |Im λ| = {fastest:g}, more than a solve can take; allowed: at most "
            f"{MAX_OSCILLATIONS} oscillations: here t_end ≤ {most:.4g}, or |Im λ| ≤ "
            f"{MAX_OSCILLATIONS * 2.0 * cmath.pi / values['t_end']:.4g}")


def build_dahlquist(lam, t_end: float) -> Problem:
    """y' = λ y, y(0) = 1 on [0, t_end] for each eigenvalue in ``lam`` (see :func:`parse_eigenvalues`).

    A real λ gives one component; a complex λ = a + ib two, (Re y, Im y), starting at (1, 0), with
    the Jacobian block [[a, −b], [b, a]]. The Jacobian is the constant block-diagonal matrix.
    """
    eigenvalues = parse_eigenvalues(lam)
    size = sum(1 if lam_k.imag == 0 else 2 for lam_k in eigenvalues)
    matrix = np.zeros((size, size))
    real_index: list[int] = []  # components y_k = exp(λ t)
    complex_index: list[tuple[int, int, complex]] = []  # blocks (Re y, Im y) = exp(a t) (cos bt, sin bt)
    names: list[str] = []
    i = 0
    for k, lam_k in enumerate(eigenvalues, start=1):
        if lam_k.imag == 0:
            matrix[i, i] = lam_k.real
            real_index.append(i)
            names.append(f"y{k}")
            i += 1
        else:
            matrix[i : i + 2, i : i + 2] = [[lam_k.real, -lam_k.imag], [lam_k.imag, lam_k.real]]
            complex_index.append((i, i + 1, lam_k))
            names += [f"re_y{k}", f"im_y{k}"]
            i += 2
    y0 = np.zeros(size)
    y0[real_index] = 1.0
    y0[[re_index for re_index, _im_index, _lam in complex_index]] = 1.0

    def rhs(t, y):
        return matrix @ y

    def jac(t, y):
        return matrix.copy()

    real_rates = np.array([matrix[j, j] for j in real_index])
    # each row of the block-diagonal matrix as (column, entry) pairs of its nonzero entries
    rows = [[(int(j), float(matrix[i, j])) for j in np.flatnonzero(matrix[i])] for i in range(size)]

    def symbolic(ops, t, y):
        return [sum(entry * y[j] for j, entry in row) for row in rows]

    def exact(t):
        t = np.asarray(t, dtype=float)
        y = np.empty((t.size, size))
        y[:, real_index] = np.exp(np.outer(t, real_rates))
        for re_index, im_index, lam_k in complex_index:
            z = np.exp(lam_k * t)
            y[:, re_index], y[:, im_index] = z.real, z.imag
        return y

    text = ";".join(map(_eigenvalue_text, eigenvalues))
    stiff, tags = _stiffness_tags(max(-lam_k.real for lam_k in eigenvalues), t_end)
    return Problem(
        name="dahlquist",
        rhs=rhs,
        jac=jac,
        y0=y0,
        t_span=(0.0, t_end),
        stiff=stiff,
        tags=tags,
        reference=ExactReference(solution=exact, t_end=t_end, source="y(t) = exp(λ t) (Re and Im parts for complex λ)"),
        description=(
            f"Dahlquist's test equation y' = λ y, y(0) = 1, for λ = {text.replace(';', ', ')}, on [0, {t_end:g}]. "
            "A component that decays below atol is not controlled relatively: its error at t_end shows how "
            "strongly a method damps it"
        ),
        citation=DAHLQUIST_CITATION,
        atol_for=lambda rtol: rtol,  # the components start at magnitude 1
        params={"lam": text, "t_end": t_end},
        component_names=tuple(names),
        symbolic=symbolic,
    )


dahlquist = ProblemFactory(
    name="dahlquist",
    build=build_dahlquist,
    parameters=(
        Parameter(
            "lam",
            "-1",
            str,
            "the eigenvalue(s) λ, separated by ';' or spaces; complex as in Python, e.g. '-1;-1e4;-10+100j'",
            check=_check_eigenvalues,
        ),
        Parameter("t_end", 1.0, float, "end of the span [0, t_end]", check=bounded("t_end", *T_END_RANGE)),
    ),
    summary="y' = λ y for one or more (real or complex) eigenvalues λ, exact y = exp(λ t) (Dahlquist 1963)",
    check=_oscillations_fit,
)

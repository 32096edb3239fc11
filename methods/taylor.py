"""The Taylor series method of order p, fixed step, with Taylor-mode automatic differentiation.

The method (Wang & Wen 2006, Table 1, row "Taylor"; the paper gives no formula, we take the classic one):
on each step from ``(t_n, y_n)`` compute the normalised Taylor coefficients ``y_[k] = y^(k)(t_n) / k!`` of
the solution through ``t_n`` for k = 0 … p, then ``y_{n+1} = Σ_k y_[k] h^k`` (Horner's rule). The
coefficients come from the ODE itself, ``y_[k+1] = f_[k] / (k + 1)``, where ``f_[k]`` is the k-th
coefficient of ``f(t, y(t))``; ``f_[k]`` depends only on ``y_[0..k]``, so p passes, the k-th on jets
truncated after order k, give ``y_[1] … y_[p]``.

Glossary
--------
``p``         the order of the method (``TaylorMethod.order``); the local error is O(h^{p+1}).
``u_[k]``     the k-th normalised Taylor coefficient of a function u(s) of the step variable s = t − t_n,
              ``u(s) = Σ_k u_[k] s^k``.
jet           the truncated series ``(u_[0], …, u_[L-1])`` of one scalar, class :class:`Jet`.

How the jets pass through the problem's own NumPy right-hand side
-----------------------------------------------------------------
The right-hand side is called as written, ``problem.rhs(t, y)``, with ``t`` a scalar :class:`Jet`
(``t_n + s``) and ``y`` an **object ndarray of scalar Jets**. This one choice covers the ways the
problems of the harness are written:

* arithmetic on components (``y1, y2, y3 = y``; ``y[1]``; ``y2**2``; ``0.04 * y1``): the Jet operators;
* ufuncs on a Jet (``np.sin(t)``): :meth:`Jet.__array_ufunc__`; on an object array (``np.sin(y)``,
  ``lam * (y - np.sin(t))``, ``matrix @ y``): NumPy's object loops, which call the elements' operators
  and their methods of the ufunc's name (``elem.sin()``);
* building the output with ``np.array([...])`` or ``np.concatenate``: an object array, read back by
  :func:`jets_to_coefficients`;
* ``math.sin(y[0])`` (the pendulum, the gear pair): ``math.sin`` converts its argument with
  ``__float__``, which no object can survive, so while the method runs the functions of
  :data:`MATH_FUNCTIONS` in the ``math`` module are replaced by dispatchers that send a Jet to its
  method and anything else to the original function (results for floats are unchanged; see
  :func:`jet_aware_math`). A RHS that imported them by name (``from math import sin``) bypasses this;
* builtins ``sum``, ``abs``, comparisons (``abs(x) > limit``, ``min``/``max``): comparisons compare the
  value ``u_[0]``, so a piecewise RHS is differentiated along the branch taken at t_n.

Anything else fails with :class:`UnsupportedOperation` naming the operation (``numpy.arctan``, a float
conversion), and :meth:`TaylorMethod.solve` returns a ``failed`` Solution with that message. Item
assignment into a float ``np.empty(n)`` inside a RHS is one such failure (a float conversion); none of
the harness's problems does it.

Recurrences (Griewank & Walther, *Evaluating Derivatives*, 2nd ed., SIAM 2008, sec. 13.2, Table 13.2;
Moore, *Interval Analysis*, 1966; Jorba & Zou, Experiment. Math. 14 (2005) 99-117): the Cauchy product for
×, ``q_[k] = (u_[k] − Σ_{j=1}^{k} v_[j] q_[k−j]) / v_[0]`` for q = u / v, and for w = φ(u) with
``w' = g u'`` the convolution ``w_[k] = (1/k) Σ_{j=1}^{k} j u_[j] g_[k−j]`` (exp: g = w; sin/cos: g =
±cos/sin, coupled; tanh: g = 1 − w²; real power: ``u w' = r w u'``; log: ``u w' = u'``).

Cost: one step is p calls of ``problem.rhs`` on jets (counted in ``nfev`` like any call) and no other
calls; the run makes one more, on floats, for the slope at the last point. The dense output (and so
``y_eval`` and events) is the cubic Hermite interpolant of the base class, of order 3 between the
grid points whatever p is; ``y_final`` has the method's order p.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import os
import threading
import traceback
from collections.abc import Callable, Iterator

import numpy as np

from gear_harness.core import Capabilities, Problem, Request, Solution, Status
from gear_harness.methods.fixed_step import FixedStepMethod, StepHistory

#: the order of the registered ``taylor`` instance (the paper does not say which order it used)
DEFAULT_ORDER = 4
#: the largest integer exponent ``u**n`` evaluated by repeated multiplication (valid where u_[0] = 0),
#: beyond it the real-power recurrence is used
MAX_INTEGER_POWER = 64

#: the ``math`` functions a Jet can pass through while the method runs, and the Jet method each calls
MATH_FUNCTIONS = {"sin": "sin", "cos": "cos", "exp": "exp", "log": "log", "sqrt": "sqrt", "tanh": "tanh",
                  "fabs": "__abs__"}


class UnsupportedOperation(Exception):
    """The right-hand side used an operation Taylor jets cannot pass through; the message names it."""


# ---------------------------------------------------------------------------------------------
# Kernels on coefficient vectors u = (u_[0], …, u_[L-1]); all results have the length of the input
# ---------------------------------------------------------------------------------------------


def series_mul(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The Cauchy product: ``(uv)_[k] = Σ_{j=0}^{k} u_[j] v_[k−j]``."""
    return np.convolve(u, v)[: u.size]


def series_div(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q = u / v``: ``q_[k] = (u_[k] − Σ_{j=1}^{k} v_[j] q_[k−j]) / v_[0]``."""
    q = np.empty(u.size)
    for k in range(u.size):
        q[k] = (u[k] - np.dot(v[1 : k + 1], q[k - 1 :: -1] if k else q[:0])) / v[0]
    return q


def _chain(u: np.ndarray, w: np.ndarray, g: Callable[[int], float], k: int) -> float:
    """``w_[k] = (1/k) Σ_{j=1}^{k} j u_[j] g_[k−j]`` for ``w' = g u'`` (``g(i)`` is g_[i], i < k)."""
    return sum(j * u[j] * g(k - j) for j in range(1, k + 1)) / k


def series_exp(u: np.ndarray) -> np.ndarray:
    """``w = exp(u)``: w' = w u'."""
    w = np.empty(u.size)
    w[0] = np.exp(u[0])
    for k in range(1, u.size):
        w[k] = _chain(u, w, w.__getitem__, k)
    return w


def series_log(u: np.ndarray) -> np.ndarray:
    """``w = log(u)``: u w' = u', so ``w_[k] = (u_[k] − (1/k) Σ_{j=1}^{k−1} j w_[j] u_[k−j]) / u_[0]``."""
    w = np.empty(u.size)
    w[0] = np.log(u[0])
    for k in range(1, u.size):
        w[k] = (u[k] - sum(j * w[j] * u[k - j] for j in range(1, k)) / k) / u[0]
    return w


def series_sin_cos(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sin u, cos u)`` by the coupled recurrence: sin' = cos u', cos' = −sin u'."""
    s, c = np.empty(u.size), np.empty(u.size)
    s[0], c[0] = np.sin(u[0]), np.cos(u[0])
    for k in range(1, u.size):
        s[k] = _chain(u, s, c.__getitem__, k)
        c[k] = -_chain(u, c, s.__getitem__, k)
    return s, c


def series_tanh(u: np.ndarray) -> np.ndarray:
    """``w = tanh u``: w' = (1 − w²) u', with g = 1 − w² built alongside."""
    w, g = np.empty(u.size), np.empty(u.size)
    w[0] = np.tanh(u[0])
    g[0] = 1.0 - w[0] * w[0]
    for k in range(1, u.size):
        w[k] = _chain(u, w, g.__getitem__, k)
        g[k] = -np.dot(w[: k + 1], w[k::-1])
    return w


def series_sqrt(u: np.ndarray) -> np.ndarray:
    """``w = sqrt u``: w² = u, so ``w_[k] = (u_[k] − Σ_{j=1}^{k−1} w_[j] w_[k−j]) / (2 w_[0])``."""
    w = np.empty(u.size)
    w[0] = np.sqrt(u[0])
    for k in range(1, u.size):
        w[k] = (u[k] - np.dot(w[1:k], w[k - 1 : 0 : -1])) / (2.0 * w[0])
    return w


def series_pow(u: np.ndarray, r: float) -> np.ndarray:
    """``w = u^r`` for a real constant r.

    An integer r with ``|r| ≤ MAX_INTEGER_POWER`` is done by repeated squaring (exact where u_[0] = 0,
    as in ``y2**2`` with y2(0) = 0); otherwise u w' = r w u' gives
    ``w_[k] = Σ_{j=0}^{k−1} (r (k − j) − j) u_[k−j] w_[j] / (k u_[0])``, which needs u_[0] ≠ 0.
    """
    if float(r).is_integer() and abs(r) <= MAX_INTEGER_POWER:
        n = int(abs(r))
        w, base = _one(u.size), u
        while n:
            if n & 1:
                w = series_mul(w, base)
            n >>= 1
            if n:
                base = series_mul(base, base)
        return series_div(_one(u.size), w) if r < 0 else w
    w = np.empty(u.size)
    w[0] = u[0] ** r
    for k in range(1, u.size):
        w[k] = sum((r * (k - j) - j) * u[k - j] * w[j] for j in range(k)) / (k * u[0])
    return w


def _one(size: int) -> np.ndarray:
    one = np.zeros(size)
    one[0] = 1.0
    return one


# ---------------------------------------------------------------------------------------------
# The jet
# ---------------------------------------------------------------------------------------------


def _is_constant(x: object) -> bool:
    return isinstance(x, numbers.Real) or (isinstance(x, np.ndarray) and x.ndim == 0 and x.dtype.kind in "biuf")


class Jet:
    """A truncated Taylor series ``u(s) = Σ_{k<L} c[k] s^k`` of one scalar; ``c`` is a float array.

    It behaves as a number: arithmetic with numbers and Jets of the same length, the ufuncs of
    :data:`UFUNCS` (as ``np.sin(jet)`` or, inside an object array, as ``jet.sin()``), ``abs``, and
    comparisons and truth by its value ``c[0]``. ``float(jet)`` raises :class:`UnsupportedOperation`:
    it would drop the derivatives.
    """

    __slots__ = ("c",)

    def __init__(self, c) -> None:
        self.c = np.asarray(c, dtype=float)

    @classmethod
    def variable(cls, value: float, size: int) -> Jet:
        """The independent variable ``value + s`` with ``size`` coefficients."""
        c = np.zeros(size)
        c[0] = value
        if size > 1:
            c[1] = 1.0
        return cls(c)

    @property
    def value(self) -> float:
        return float(self.c[0])

    def _coefficients_of(self, other: object) -> np.ndarray | None:
        """``other``'s coefficients at this jet's length (a constant is padded), or None if not a number."""
        if isinstance(other, Jet):
            return other.c
        if _is_constant(other):
            c = np.zeros(self.c.size)
            c[0] = float(other)
            return c
        return None

    # arithmetic ------------------------------------------------------------------------------
    def __add__(self, other):
        if isinstance(other, Jet):
            return Jet(self.c + other.c)
        if _is_constant(other):
            c = self.c.copy()
            c[0] += float(other)
            return Jet(c)
        return NotImplemented

    __radd__ = __add__

    def __sub__(self, other):
        if isinstance(other, Jet):
            return Jet(self.c - other.c)
        return self.__add__(-other) if _is_constant(other) else NotImplemented

    def __rsub__(self, other):
        return (-self).__add__(other) if _is_constant(other) else NotImplemented

    def __mul__(self, other):
        if isinstance(other, Jet):
            return Jet(series_mul(self.c, other.c))
        return Jet(self.c * float(other)) if _is_constant(other) else NotImplemented

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Jet):
            return Jet(series_div(self.c, other.c))
        return Jet(self.c / float(other)) if _is_constant(other) else NotImplemented

    def __rtruediv__(self, other):
        c = self._coefficients_of(other)
        return NotImplemented if c is None or isinstance(other, Jet) else Jet(series_div(c, self.c))

    def __pow__(self, other):
        if isinstance(other, Jet):
            return (other * self.log()).exp()
        return Jet(series_pow(self.c, float(other))) if _is_constant(other) else NotImplemented

    def __rpow__(self, other):
        return (self * math.log(float(other))).exp() if _is_constant(other) else NotImplemented

    def __neg__(self):
        return Jet(-self.c)

    def __pos__(self):
        return self

    def __abs__(self):
        return Jet(-self.c) if self.c[0] < 0 else self

    # elementary functions (also the methods NumPy's object loops call) -----------------------
    def sin(self):
        return Jet(series_sin_cos(self.c)[0])

    def cos(self):
        return Jet(series_sin_cos(self.c)[1])

    def exp(self):
        return Jet(series_exp(self.c))

    def log(self):
        return Jet(series_log(self.c))

    def sqrt(self):
        return Jet(series_sqrt(self.c))

    def tanh(self):
        return Jet(series_tanh(self.c))

    def __getattr__(self, name: str):
        # NumPy's object loop of an unsupported ufunc looks up a method of its name: say which it was
        if name in _UFUNC_NAMES:
            raise UnsupportedOperation(f"numpy.{name} is not supported by the Taylor jets")
        raise AttributeError(f"a Taylor jet has no attribute {name!r}")

    # comparisons and truth by value ----------------------------------------------------------
    def _value_of(self, other: object) -> float:
        return other.value if isinstance(other, Jet) else float(other)

    def __lt__(self, other):
        return self.value < self._value_of(other)

    def __le__(self, other):
        return self.value <= self._value_of(other)

    def __gt__(self, other):
        return self.value > self._value_of(other)

    def __ge__(self, other):
        return self.value >= self._value_of(other)

    def __eq__(self, other):
        return self.value == self._value_of(other)

    def __ne__(self, other):
        return self.value != self._value_of(other)

    __hash__ = None

    def __bool__(self) -> bool:
        return bool(self.c[0])

    def __float__(self):
        raise UnsupportedOperation(
            "the right-hand side converts a Taylor jet to a float (float(), a math function other than "
            f"math.{', math.'.join(MATH_FUNCTIONS)}, or a float array), which drops its derivatives"
        )

    def __repr__(self) -> str:
        return f"Jet({self.c.tolist()})"

    # the NumPy protocols ----------------------------------------------------------------------
    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            raise UnsupportedOperation(f"numpy.{ufunc.__name__}.{method} (or with out=/where=) on Taylor jets")
        if any(isinstance(x, np.ndarray) and x.ndim > 0 for x in inputs):
            # an array operand: let NumPy's object loop apply the operation element by element
            return ufunc(*(np.asarray(x).astype(object) if isinstance(x, np.ndarray) else _boxed(x) for x in inputs))
        operation = UFUNCS.get(ufunc)
        if operation is None:
            raise UnsupportedOperation(f"numpy.{ufunc.__name__} is not supported by the Taylor jets")
        return operation(*inputs)

    def __array_function__(self, func, types, args, kwargs):
        if func not in ARRAY_FUNCTIONS:
            raise UnsupportedOperation(f"numpy.{func.__name__} is not supported by the Taylor jets")
        return func(*_boxed_tree(args), **_boxed_tree(kwargs))


def _boxed(x: object) -> object:
    """A Jet as a 0-d object array (which NumPy handles itself), anything else as it is."""
    if isinstance(x, Jet):
        box = np.empty((), dtype=object)
        box[()] = x
        return box
    return x


def _boxed_tree(x):
    if isinstance(x, (list, tuple)):
        return type(x)(_boxed_tree(item) for item in x)
    if isinstance(x, dict):
        return {key: _boxed_tree(item) for key, item in x.items()}
    return _boxed(x)


#: the names of NumPy's ufuncs (an object loop of one looks up the element's method of that name)
_UFUNC_NAMES = frozenset(name for name in dir(np) if isinstance(getattr(np, name, None), np.ufunc))

#: the ufuncs a scalar Jet implements, as functions of the ufunc's operands
UFUNCS: dict[np.ufunc, Callable[..., Jet]] = {
    np.add: lambda a, b: a + b if isinstance(a, Jet) else b + a,
    np.subtract: lambda a, b: a - b if isinstance(a, Jet) else b.__rsub__(a),
    np.multiply: lambda a, b: a * b if isinstance(a, Jet) else b * a,
    np.true_divide: lambda a, b: a / b if isinstance(a, Jet) else b.__rtruediv__(a),
    np.power: lambda a, b: a**b if isinstance(a, Jet) else b.__rpow__(a),
    np.negative: Jet.__neg__,
    np.positive: Jet.__pos__,
    np.absolute: Jet.__abs__,
    np.square: lambda a: a * a,
    np.sin: Jet.sin,
    np.cos: Jet.cos,
    np.exp: Jet.exp,
    np.log: Jet.log,
    np.sqrt: Jet.sqrt,
    np.tanh: Jet.tanh,
}

#: the array functions a Jet may be passed to: NumPy's object-array versions are right for jets
ARRAY_FUNCTIONS = frozenset({
    np.concatenate, np.stack, np.hstack, np.vstack, np.column_stack, np.atleast_1d, np.sum, np.prod,
    np.cumsum, np.dot, np.inner, np.outer, np.where, np.reshape, np.ravel, np.squeeze, np.transpose,
})  # fmt: skip


_math_lock = threading.Lock()
_math_users = 0
_math_originals: dict[str, Callable] = {}


def _dispatcher(original: Callable, method: str) -> Callable:
    def dispatch(x, *rest):
        return getattr(x, method)(*rest) if isinstance(x, Jet) else original(x, *rest)

    dispatch.__name__, dispatch.__doc__, dispatch.__wrapped__ = original.__name__, original.__doc__, original
    return dispatch


@contextlib.contextmanager
def jet_aware_math() -> Iterator[None]:
    """While inside, the functions :data:`MATH_FUNCTIONS` of the ``math`` module accept Jets.

    The replacement calls the original for anything but a Jet, so other code (and other threads) sees
    the same results; the originals are put back when the last user leaves.
    """
    global _math_users
    with _math_lock:
        if _math_users == 0:
            for name, method in MATH_FUNCTIONS.items():
                _math_originals[name] = getattr(math, name)
                setattr(math, name, _dispatcher(_math_originals[name], method))
        _math_users += 1
    try:
        yield
    finally:
        with _math_lock:
            _math_users -= 1
            if _math_users == 0:
                for name, original in _math_originals.items():
                    setattr(math, name, original)
                _math_originals.clear()


def jets_to_coefficients(result: object, n: int, size: int) -> np.ndarray:
    """The RHS's result (an object array of Jets and numbers, shape (n,)) as coefficients, shape (size, n)."""
    items = np.asarray(result, dtype=object)
    if items.shape != (n,):
        raise ValueError(f"the right-hand side returned shape {items.shape} on jets, expected ({n},)")
    out = np.zeros((size, n))
    for i, item in enumerate(items):
        if isinstance(item, Jet):
            out[:, i] = item.c
        elif _is_constant(item):
            out[0, i] = float(item)
        else:
            raise UnsupportedOperation(f"the right-hand side returned a {type(item).__name__} in component {i}")
    return out


def taylor_coefficients(rhs: Callable, t: float, y: np.ndarray, order: int) -> np.ndarray:
    """The normalised Taylor coefficients ``y_[0..order]`` (shape (order + 1, n)) of the solution of
    ``y' = rhs(t, y)`` through ``(t, y)``, by ``order`` calls of ``rhs`` on jets of length 1 … order.

    The ``math`` functions of :data:`MATH_FUNCTIONS` accept jets meanwhile (:func:`jet_aware_math`).
    """
    n = y.size
    coefficients = np.zeros((order + 1, n))
    coefficients[0] = y
    with jet_aware_math():
        for k in range(order):
            coefficients[k + 1] = _next_coefficient(rhs, t, coefficients, k)
    return coefficients


def _next_coefficient(rhs: Callable, t: float, coefficients: np.ndarray, k: int) -> np.ndarray:
    """``y_[k+1] = f_[k] / (k + 1)`` from ``y_[0..k]`` (the rows 0 … k of ``coefficients``)."""
    n = coefficients.shape[1]
    size = k + 1
    y_jet = np.empty(n, dtype=object)
    for i in range(n):
        y_jet[i] = Jet(coefficients[:size, i])
    try:
        result = rhs(Jet.variable(t, size), y_jet)
    except UnsupportedOperation as exc:
        raise UnsupportedOperation(f"{exc}{_where(exc)}") from exc
    except (TypeError, AttributeError) as exc:
        # an operation with no jet version that did not say so itself (a scipy.sparse product …)
        raise UnsupportedOperation(f"{type(exc).__name__}: {exc}{_where(exc)}") from exc
    return jets_to_coefficients(result, n, size)[k] / (k + 1)


def _where(exc: BaseException) -> str:
    """`` (at file:line: source)`` of the innermost frame of ``exc`` outside this module and installed
    packages: the line of the right-hand side that used the operation."""
    frames = [frame for frame in traceback.extract_tb(exc.__traceback__)
              if frame.filename != __file__ and "site-packages" not in frame.filename]
    if not frames:
        return ""
    frame = frames[-1]
    source = f": {frame.line.strip()}" if frame.line else ""
    return f" (at {os.path.basename(frame.filename)}:{frame.lineno}{source})"


def horner(coefficients: np.ndarray, h: float) -> np.ndarray:
    """``Σ_k coefficients[k] h^k``."""
    total = coefficients[-1].copy()
    for c in coefficients[-2::-1]:
        total = total * h + c
    return total


class TaylorMethod(FixedStepMethod):
    """The Taylor series method of order ``order`` (p ≥ 1), fixed step, derivatives by Taylor-mode AD of
    the problem's own right-hand side (see the module docstring for how jets pass through it).

    Named ``taylor`` for p = 4 (the registered instance) and ``taylor-<p>`` otherwise. One step costs p
    calls of ``problem.rhs`` on jets; a run of N steps makes ``p N + 1`` calls. A RHS using an operation
    the jets do not support gives a ``failed`` Solution naming it; a non-finite state (the method's
    instability on stiff problems) gives ``diverged``.
    """

    description = "Taylor series method of order p, fixed step h, Taylor-mode automatic differentiation"
    citation = (
        "Moore, Interval Analysis (1966), ch. 11; Griewank & Walther, Evaluating Derivatives, 2nd ed. (2008), "
        "ch. 13; Jorba & Zou, Experiment. Math. 14 (2005) 99-117; Wang & Wen (2006), Table 1"
    )

    def __init__(self, order: int = DEFAULT_ORDER) -> None:
        if isinstance(order, bool) or not isinstance(order, int) or order < 1:
            raise ValueError(f"TaylorMethod: order must be an int ≥ 1, got {order!r}")
        self.order = order
        self.name = "taylor" if order == DEFAULT_ORDER else f"taylor-{order}"
        self.capabilities = Capabilities(fixed_step=True, order=order, events=True)
        self.description = f"{TaylorMethod.description} (order {order})"

    def integrate(self, problem: Problem, ts: np.ndarray) -> StepHistory:
        history = StepHistory(ys=np.empty((ts.size, problem.n)), fs=np.empty((ts.size, problem.n)))
        history.ys[0] = problem.y0
        for k in range(ts.size - 1):
            coefficients = taylor_coefficients(problem.rhs, ts[k], history.ys[k], self.order)
            history.fs[k] = coefficients[1]
            y_next = horner(coefficients, ts[k + 1] - ts[k])
            if not np.all(np.isfinite(coefficients[1])):
                # the slope at an accepted point overflowed: that point cannot be interpolated, drop it
                history.n = max(k - 1, 0)
                history.status, history.message = Status.DIVERGED, f"non-finite slope at t={ts[k]:.6g}"
                return history
            if not (np.all(np.isfinite(coefficients)) and np.all(np.isfinite(y_next))):
                history.status, history.message = Status.DIVERGED, f"non-finite state at t={ts[k + 1]:.6g}"
                return history
            history.ys[k + 1] = y_next
            history.n = k + 1
        history.fs[history.n] = problem.rhs(ts[history.n], history.ys[history.n])
        return history

    def solve(self, problem: Problem, request: Request) -> Solution:
        try:
            with jet_aware_math(), np.errstate(all="ignore"):
                return super().solve(problem, request)
        except UnsupportedOperation as exc:
            return Solution.failure(Status.FAILED, f"{self.name}: cannot differentiate the right-hand side: {exc}")


taylor = TaylorMethod()
#: the order-2 reading of the paper's Taylor row, registered as ``taylor-2`` beside ``taylor``: the paper does not
#: say which order it used, and order 2 comes closer to the magnitude of its Table 1 error than order 4
taylor_2 = TaylorMethod(2)

"""Dense output and event location from a step history, for methods that have neither of their own.

A method that records its accepted steps ``t_k``, ``y_k`` and slopes ``f_k = f(t_k, y_k)`` gets a
piecewise cubic Hermite interpolant (exact for cubics, error O(h⁴) per step) and the zeros of event
functions on it. Fixed-step methods (Euler, RK4, Adams, k-step Gear) use both. Methods that stop at
terminal events check each accepted step with :func:`first_terminal_zero`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import brentq

from .core import Event


def hermite_dense(ts: np.ndarray, ys: np.ndarray, fs: np.ndarray) -> CubicHermiteSpline:
    """The piecewise cubic Hermite interpolant of a step history (``ys``/``fs`` of shape (m, n))."""
    return CubicHermiteSpline(np.asarray(ts), np.asarray(ys), np.asarray(fs), axis=0, extrapolate=False)


def locate_events(
    events: tuple[Event, ...], ts: np.ndarray, ys: np.ndarray, dense
) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """All zeros of each event function along a step history, refined on ``dense`` with Brent's method.

    A zero is bracketed by a sign change of ``g`` between two consecutive steps (a zero exactly at a
    step point counts once); ``direction`` filters rising (>0) or falling (<0) zeros. Returns one array
    of times and one array of states per event.
    """
    t_out, y_out = [], []
    for event in events:
        g = np.array([event.fun(t, y) for t, y in zip(ts, ys)])
        times: list[float] = []
        for k in range(len(ts) - 1):
            zero = _zero_in_step(event, ts[k], ts[k + 1], g[k], g[k + 1], dense)
            if zero is not None:
                times.append(zero)
        t_out.append(np.array(times))
        y_out.append(np.array([dense(s) for s in times]).reshape(len(times), ys.shape[1]))
    return tuple(t_out), tuple(y_out)


def _zero_in_step(event: Event, t0: float, t1: float, g0: float, g1: float, dense) -> float | None:
    """The zero of ``event`` in the step (t0, t1] with ``g0 = g(t0)``, ``g1 = g(t1)``, refined on ``dense``
    by Brent's method, or ``None`` when g does not change sign there in a direction the event keeps."""
    # a zero at a step point belongs to the interval it ends; a zero at t0 itself is no event here
    # (SciPy's solve_ivp would report it)
    if g0 == 0.0 or (g1 != 0.0 and (g0 < 0.0) == (g1 < 0.0)):
        return None
    rising = g1 > g0
    if (event.direction > 0 and not rising) or (event.direction < 0 and rising):
        return None
    if g1 == 0.0:
        return float(t1)
    return brentq(lambda s, g=event.fun: g(s, dense(s)), t0, t1, xtol=1e-15, rtol=1e-15)


@dataclass(frozen=True)
class TerminalZero:
    """Where a solve stops: the zero ``t`` of the terminal event ``events[index]`` and the state ``y`` there."""

    index: int
    t: float
    y: np.ndarray


def first_terminal_zero(events: tuple[Event, ...], t0: float, y0: np.ndarray, t1: float, y1: np.ndarray,
                        dense) -> TerminalZero | None:
    """The earliest zero in the step (t0, t1] of the events with ``terminal`` set, or ``None``.

    The rules are those of :func:`locate_events` for one step (a sign change of g between the step's ends,
    kept by ``direction``; a zero at t0 itself does not count, one at t1 does), so that a method that stops
    there and one that does not find the same zero. ``dense(s)`` is the state at s in [t0, t1], for
    instance the step's own interpolant; ``y`` is ``y1`` when the zero is at t1, else ``dense(t)``.
    Of zeros at the same time the first event listed wins.
    """
    first: tuple[int, float] | None = None
    for index, event in enumerate(events):
        if not event.terminal:
            continue
        zero = _zero_in_step(event, t0, t1, event.fun(t0, y0), event.fun(t1, y1), dense)
        if zero is not None and (first is None or zero < first[1]):
            first = (index, zero)
    if first is None:
        return None
    index, t = first
    y = y1 if t == t1 else dense(t)
    return TerminalZero(index, float(t), np.array(y, dtype=float))


def with_terminal_zero(t_events: tuple[np.ndarray, ...], y_events: tuple[np.ndarray, ...], stop: TerminalZero,
                       after: float) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """The zeros ``locate_events`` found on a history that ends at ``stop.t``, with the zero of the event that
    stopped the solve recorded exactly as ``stop`` (its zeros past ``after``, the start of the last step, can
    only be the same zero located again, to within Brent's tolerance)."""
    k = stop.index
    keep = t_events[k] <= after
    times = np.append(t_events[k][keep], stop.t)
    states = np.vstack([y_events[k][keep], stop.y[np.newaxis, :]])
    return (t_events[:k] + (times,) + t_events[k + 1:], y_events[:k] + (states,) + y_events[k + 1:])

"""The steady response of a forced oscillator, classified: what one sweep point shows, and where branches jump.

Pure kernels on arrays and points, with no solver and no store: :func:`classify_response` summarises a
measured window (amplitude, RMS, mean, extremes, the contact regime of Kahraman & Singh (1990), the period
in forcing periods from the Poincaré samples); :func:`detect_jumps` compares an up- and a down-sweep (the
hysteresis intervals where the branches part, and the abrupt changes of amplitude on each). The points
given to :func:`abrupt_changes` and :func:`detect_jumps` are :class:`~gear_harness.studies.sweep.SweepPoint`
objects or anything with their ``ok``, ``value`` and ``amplitude``.

Symbols: x the dynamic transmission error over the half backlash b (contact on the drive side for x > 1,
on the back side for x < −1), x' = dx/dτ, T the forcing period.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

#: two Poincaré samples agree when they differ by at most this fraction of the peak-to-peak of x (for x)
#: and of x' (for x'): well above a solve's error at rtol 1e-6, well below a period-doubled orbit's split
PERIOD_TOL = 1e-3
#: the longest period looked for, in forcing periods
MAX_PERIOD = 16
#: a peak-to-peak below this (an equilibrium) counts as this, so that a constant response has period 1
SCALE_FLOOR = 1e-12
#: the contact regimes of Kahraman & Singh (1990)
NO_IMPACT, SINGLE_SIDED, DOUBLE_SIDED = "no impact", "single-sided impact", "double-sided impact"
NOT_PERIODIC = "not periodic"
#: detect_jumps: branches part where their amplitudes differ by more than REL_TOL of the larger; an
#: amplitude change between neighbouring values is abrupt when larger than ABRUPT_FRACTION of the larger
#: of the two amplitudes. On the exact model's coarse sweep (step 0.02) the jumps change the amplitude by
#: 38–79 %, the steepest smooth stretches by at most 16 % (and less at a finer step)
REL_TOL = 0.05
ABRUPT_FRACTION = 0.3


class Point(Protocol):
    """What the jump rules read of a sweep point (:class:`~gear_harness.studies.sweep.SweepPoint` has it)."""

    @property
    def ok(self) -> bool: ...

    value: float
    amplitude: float


@dataclass(frozen=True)
class ResponseSummary:
    """What :func:`classify_response` finds in a measured window (see :class:`SweepPoint` for the fields)."""

    amplitude: float
    rms: float
    mean: float
    min: float
    max: float
    regime: str
    period: int | None
    poincare_x: tuple[float, ...]
    poincare_v: tuple[float, ...]



# ---------------------------------------------------------------------------------------------
# Classifying one response (pure kernels)
# ---------------------------------------------------------------------------------------------


def contact_regime(x: np.ndarray) -> str:
    """Kahraman & Singh's regimes from samples of x: ``"no impact"`` if x > 1 throughout (the teeth stay in
    drive-side contact), ``"single-sided impact"`` if x ≤ 1 at times but never < −1 (contact is lost and
    regained on the drive side), ``"double-sided impact"`` if x < −1 at times (back-side contact). Judged
    on the samples: a dip shorter than their spacing can be missed."""
    x = np.asarray(x, dtype=float)
    if np.min(x) > 1.0:
        return NO_IMPACT
    return DOUBLE_SIDED if np.min(x) < -1.0 else SINGLE_SIDED


def response_period(poincare_x: Sequence[float], poincare_v: Sequence[float], *, tol: float = PERIOD_TOL,
                    max_period: int = MAX_PERIOD, x_scale: float | None = None,
                    v_scale: float | None = None) -> int | None:
    """The period of a response in forcing periods from its Poincaré samples (x_j, x'_j) = (x, x') at
    τ0 + jT, j = 0 … n−1: the smallest p ≤ ``max_period`` (and ≤ n/2, so that each sample of the first p
    is compared at least once) with |x_{j+p} − x_j| ≤ tol · x_scale and |x'_{j+p} − x'_j| ≤ tol · v_scale
    for every j; None (not periodic) when there is none. Every p is tried, so a period 3 is found as 3;
    a period-doubling cascade gives 1, 2, 4, …. ``x_scale``/``v_scale``: the peak-to-peak of x and x' over
    the window (default: of the samples), at least :data:`SCALE_FLOOR`."""
    px, pv = np.asarray(poincare_x, dtype=float), np.asarray(poincare_v, dtype=float)
    if px.shape != pv.shape or px.ndim != 1:
        raise ValueError(f"response_period: poincare_x and poincare_v must be 1-D of one length; got {px.shape} "
                         f"and {pv.shape}")
    sx = max(float(np.ptp(px)) if x_scale is None else x_scale, SCALE_FLOOR)
    sv = max(float(np.ptp(pv)) if v_scale is None else v_scale, SCALE_FLOOR)
    for p in range(1, min(max_period, px.size // 2) + 1):
        if (np.max(np.abs(px[p:] - px[:-p])) <= tol * sx) and (np.max(np.abs(pv[p:] - pv[:-p])) <= tol * sv):
            return p
    return None


def classify_response(x: np.ndarray, v: np.ndarray, points_per_period: int, *, tol: float = PERIOD_TOL,
                      max_period: int = MAX_PERIOD) -> ResponseSummary:
    """The summary of a measured window: ``x``, ``v`` (x') on a grid of ``points_per_period`` equal
    intervals per forcing period, starting at a Poincaré instant τ0 and ending after whole periods (so
    ``len(x) = periods · points_per_period + 1``). Poincaré samples: every ``points_per_period``-th point.
    The RMS and mean are over whole periods (the last point, which repeats the first's phase, left out)."""
    x, v = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
    if x.shape != v.shape or x.ndim != 1 or (x.size - 1) % points_per_period or x.size < 2 * points_per_period + 1:
        raise ValueError(f"classify_response: x and v must be 1-D with periods · {points_per_period} + 1 points "
                         f"and at least 2 periods; got {x.shape} and {v.shape}")
    whole = x[:-1]
    mean = float(np.mean(whole))
    px, pv = x[::points_per_period], v[::points_per_period]
    return ResponseSummary(
        amplitude=0.5 * float(np.ptp(x)),
        rms=float(np.sqrt(np.mean((whole - mean) ** 2))),
        mean=mean, min=float(np.min(x)), max=float(np.max(x)),
        regime=contact_regime(x),
        period=response_period(px, pv, tol=tol, max_period=max_period, x_scale=float(np.ptp(x)),
                               v_scale=float(np.ptp(v))),
        poincare_x=tuple(float(a) for a in px),
        poincare_v=tuple(float(a) for a in pv),
    )



# ---------------------------------------------------------------------------------------------
# Jumps and hysteresis
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AbruptChange:
    """An abrupt change of amplitude between neighbouring values on one branch (``"up"`` or ``"down"``
    sweep): from ``before`` (its amplitude ``amplitude_before``) to the next value of the sweep, ``after``.
    The jump lies between them: it is located to the sweep step."""

    branch: str
    before: float
    after: float
    amplitude_before: float
    amplitude_after: float

    @property
    def rises(self) -> bool:
        return self.amplitude_after > self.amplitude_before


@dataclass(frozen=True)
class Jump:
    """A hysteresis interval: the values ``low`` … ``high`` (consecutive common values of both sweeps)
    where the up- and down-sweep amplitudes differ by more than the tolerance, and the abrupt changes of
    each branch that touch it (None when that branch changes smoothly there). The branches agree at the
    neighbouring values outside it, so its true ends lie within one step outside [low, high]."""

    low: float
    high: float
    up_change: AbruptChange | None
    down_change: AbruptChange | None


def abrupt_changes(points: Sequence[Point], branch: str,
                   fraction: float = ABRUPT_FRACTION) -> list[AbruptChange]:
    """The abrupt changes of amplitude on one branch: between neighbouring OK points of ``points`` (in sweep
    order; a failed point breaks the neighbourhood), |A_after − A_before| > ``fraction`` ·
    max(A_before, A_after). A jump stays that large as the step shrinks; a smooth curve's change between
    neighbours shrinks with the step."""
    changes = []
    for a, b in zip(points, points[1:], strict=False):
        if a.ok and b.ok and abs(b.amplitude - a.amplitude) > fraction * max(abs(a.amplitude), abs(b.amplitude)):
            changes.append(AbruptChange(branch, a.value, b.value, a.amplitude, b.amplitude))
    return changes


def detect_jumps(up: Sequence[Point], down: Sequence[Point], rel_tol: float = REL_TOL,
                 abrupt_fraction: float = ABRUPT_FRACTION) -> list[Jump]:
    """The hysteresis intervals of an up- and a down-sweep, in increasing order of the value.

    The branches part at a value both hold (rounded to 9 digits) where both points are OK and
    |A_up − A_down| > ``rel_tol`` · max(A_up, A_down) (A the amplitude); each maximal run of such values,
    consecutive among the common OK ones, is one :class:`Jump` [low, high]. An amplitude change between
    neighbouring values of a branch is abrupt when it exceeds ``abrupt_fraction`` of the larger of the
    two amplitudes (:func:`abrupt_changes`); each jump carries the abrupt change of each branch whose
    span [before, after] meets [low, high] (the largest when there are several). On Kahraman & Singh's
    softening resonance (contact loss bends the backbone to lower Ω) the up-sweep stays on the
    no-impact branch and jumps up at the interval's upper end (the jump-up frequency), the down-sweep
    stays on the impacting branch and jumps down at its lower end (the jump-down frequency); which is
    which is read from the changes (:attr:`AbruptChange.rises`), not assumed.
    """
    if not rel_tol > 0 or not abrupt_fraction > 0:
        raise ValueError(f"detect_jumps: rel_tol={rel_tol!r} and abrupt_fraction={abrupt_fraction!r} must be > 0")

    def by_value(points: Iterable[Point]) -> dict[float, Point]:
        return {round(p.value, 9): p for p in points if p.ok}

    ups, downs = by_value(up), by_value(down)
    common = sorted(set(ups) & set(downs))
    changes = {"up": abrupt_changes(up, "up", abrupt_fraction), "down": abrupt_changes(down, "down", abrupt_fraction)}
    runs: list[list[float]] = []
    previous_parted = False
    for value in common:
        a, b = ups[value].amplitude, downs[value].amplitude
        parted = abs(a - b) > rel_tol * max(abs(a), abs(b))
        if parted:
            if previous_parted:
                runs[-1].append(value)
            else:
                runs.append([value])
        previous_parted = parted

    def touching(branch: str, low: float, high: float) -> AbruptChange | None:
        found = [c for c in changes[branch] if min(c.before, c.after) <= high and max(c.before, c.after) >= low]
        return max(found, key=lambda c: abs(c.amplitude_after - c.amplitude_before), default=None)

    return [Jump(run[0], run[-1], touching("up", run[0], run[-1]), touching("down", run[0], run[-1]))
            for run in runs]

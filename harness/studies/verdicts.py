"""The claims of Wang & Wen (2006) judged from stored rows: one rule per claim, each a pure function of rows.

A rule (``verdict_*``) reads rows (DataFrames with the store's columns) and returns a :class:`Verdict`: the
evidence it measured, the verdict word (:data:`HOLDS`, :data:`PARTLY`, :data:`FAILS`, :data:`UNTESTABLE`,
or :data:`UNSTABLE` from :func:`robust`), the rule that decided it and how robust that is. The rules keep
four conventions:

1. **The tie band.** Two times, errors or counts within :data:`TIE_FACTOR` of each other are a tie, and a
   rule says "tie" for them and decides nothing on them (:func:`~gear_harness.studies.comparison.contest`,
   :func:`~gear_harness.studies.comparison.tie_ranks`).
2. **Work beside time.** One method is more efficient than another only when it is faster by more than the
   band *and* does not need more than the band times the other's rhs calls (``contest``): a time lead
   that the work does not bear out is not a win. Jacobian and LU counts are shown beside, and decide the
   claim about the calculations Gear takes (:func:`verdict_work_per_step`), where only implicit methods,
   which all form Jacobians and factor them, are compared.
3. **Like with like.** Fixed-step methods are compared with fixed-step ones at the same h, adaptive ones
   with adaptive ones at the same rtol (:func:`verdict_stiff`); "suits large systems" is a comparison with
   methods of other families (:data:`~gear_harness.studies.comparison.FAMILIES`, :func:`verdict_large`).
4. **Robustness.** A rule that rests on times is run again on :data:`~gear_harness.tables.BOOTSTRAP_DRAWS`
   bootstrap resamples of the rows' timing samples (:func:`robust`); a verdict that changes in more than
   :data:`UNSTABLE_SHARE` of them is printed "unstable" with each outcome and its share, and every time
   ratio the rule gives (:attr:`Verdict.ratios`) carries the interval of its resampled values. A rule that
   does not rest on times says so (:data:`NOT_TIMED`).

What the rules compare, how they read a row and the tie band itself (``TIE_FACTOR``, the readings of
Table 1, the method families, the floor of the peak-angle measurement) are
:mod:`gear_harness.studies.comparison`'s. Nothing here runs a solver, reads the store or writes a file:
:mod:`gear_harness.studies.paper` calls the rules on the study's rows and prints :func:`verdict_table`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..figures import numeric
from ..markdown import escape
from ..tables import (
    BOOTSTRAP_DRAWS,
    BOOTSTRAP_SEED,
    INTERVAL,
    Spread,
    bootstrap_medians,
    cost_to_accuracy,
    default_targets,
    fmt,
    interval,
    timing_samples,
)
from .comparison import (
    FAMILIES,
    GEAR_FAMILY,
    GEAR_K,
    GEAR_METHODS,
    IMPLICIT_COMPARED,
    LOSS,
    NOT_RUN,
    PEAK_TARGETS,
    PYTHON_KERNEL_TWINS,
    READINGS,
    SOLVED_ERROR,
    TABLE_STEP,
    TIE_FACTOR,
    WIN,
    WORK_COUNTS,
    Reading,
    at_step,
    contest,
    number,
    ok_rows,
    on_python_kernel,
    param,
    peak_floor,
    pendulum_constants,
    records,
    row_of,
    solves,
    without_twins,
)

# ---------------------------------------------------------------------------------------------
# Verdict words and thresholds
# ---------------------------------------------------------------------------------------------

HOLDS, FAILS, PARTLY, UNTESTABLE, UNSTABLE = "holds", "does not hold", "partly", "cannot be tested", "unstable"
#: the observed order of eq. 18 "is" k when within this of k
ORDER_SLACK = 0.3
#: poly7 is an adequate backlash model when its steady response lies within this fraction of the exact
#: dead zone's peak-to-peak (and a poor one beyond four times it)
POLY7_ADEQUATE = 0.05
#: a verdict is unstable when it changes in more than this share of the timing resamples
UNSTABLE_SHARE = 0.05
#: the robustness of a rule that compares no times
NOT_TIMED = "does not rest on times"


def _trait(method: str, name: str) -> bool:
    """A capability trait of the registered ``method`` (False when it is not loadable here)."""
    from ..registry import get_method

    try:
        return bool(getattr(get_method(method).capabilities, name))
    except Exception:  # noqa: BLE001 - unregistered or unavailable: the trait is not known here
        return False


def nominal_order(method: str) -> str:
    """The nominal order the registered ``method`` states, as text ("?" when not known here)."""
    from ..registry import get_method

    try:
        order = get_method(method).capabilities.order
    except Exception:  # noqa: BLE001 - not loadable here
        return "?"
    return str(order) if order else "?"


# ---------------------------------------------------------------------------------------------
# Verdicts and their robustness
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TimeRatio:
    """A time ratio a rule compared (``label`` names its numerator and denominator) with its spread."""

    label: str
    spread: Spread

    def text(self) -> str:
        return f"{self.label} {self.spread.text()}"


@dataclass(frozen=True)
class Verdict:
    """One claim of the paper (``claim``, quoted short, and ``where`` in the paper), the ``evidence``
    measured (which table or figure of the report, with the numbers), the ``verdict`` (holds, does not
    hold, partly, cannot be tested, or unstable) with ``why`` (the rule that decided it), its ``robustness``
    (how it fares on resampled timings, or :data:`NOT_TIMED`), the ``outcomes`` of an unstable one with
    their shares of the resamples, and the time ``ratios`` the rule compared."""

    claim: str
    where: str
    evidence: str
    verdict: str
    why: str
    robustness: str = NOT_TIMED
    outcomes: tuple[tuple[str, float], ...] = ()
    ratios: tuple[TimeRatio, ...] = ()

    @property
    def word(self) -> str:
        """The verdict as printed: an unstable one with each outcome and its share."""
        if self.verdict != UNSTABLE:
            return self.verdict
        return f"{UNSTABLE} ({', '.join(f'{w} {s:.0%}' for w, s in self.outcomes)})"

    def record(self) -> dict:
        """The verdict as JSON-ready data (a bound not measured is None)."""
        def finite(x: float) -> float | None:
            return x if math.isfinite(x) else None

        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "ratios"}
        data["outcomes"] = [[w, s] for w, s in self.outcomes]
        data["ratios"] = [{"label": r.label, "value": finite(r.spread.value), "low": finite(r.spread.low),
                           "high": finite(r.spread.high)} for r in self.ratios]
        return data


def robust(rule: Callable[[pd.DataFrame], Verdict], rows: pd.DataFrame, draws: int = BOOTSTRAP_DRAWS,
           seed: int = BOOTSTRAP_SEED) -> Verdict:
    """``rule(rows)`` with its robustness: the rule is run again on ``draws`` copies of ``rows`` whose
    wall_median is the median of a resample (with replacement, fixed ``seed``) of each row's timing samples
    (:func:`gear_harness.tables.timing_samples`; a row with one sample keeps it). A verdict another outcome
    replaces in more than :data:`UNSTABLE_SHARE` of the resamples becomes :data:`UNSTABLE`, with each outcome
    and its share; each of its time ratios gets the interval of its resampled values. With no row of more
    than one sample, nothing can be resampled: "robustness not measured"."""
    verdict = rule(rows)
    samples = [timing_samples(row) for _, row in rows.iterrows()]
    timed = sum(s.size > 0 for s in samples)
    resampled = sum(s.size > 1 for s in samples)
    if not timed:
        return dataclasses.replace(verdict, robustness="robustness not measured: no row was timed")
    if not resampled:
        return dataclasses.replace(verdict, robustness=f"robustness not measured: none of the {timed} timed rows holds "
                                                       "more than one timing sample")
    rng = np.random.default_rng(seed)
    walls = numeric(rows, "wall_median").to_numpy(float)
    medians = np.array([bootstrap_medians(s, rng, draws) if s.size > 1 else np.full(draws, w)
                        for s, w in zip(samples, walls)]).reshape(len(rows), draws)
    outcomes: Counter[str] = Counter()
    values: dict[str, list[float]] = {r.label: [] for r in verdict.ratios}
    for draw in range(draws):
        trial = rule(rows.assign(wall_median=medians[:, draw]))
        outcomes[trial.verdict] += 1
        for ratio in trial.ratios:
            values.setdefault(ratio.label, []).append(ratio.spread.value)
    ratios = tuple(TimeRatio(r.label, interval(np.array(values[r.label]), r.spread.value)) for r in verdict.ratios)
    shares = tuple(sorted(((w, n / draws) for w, n in outcomes.items()), key=lambda ws: (-ws[1], ws[0])))
    kept = outcomes[verdict.verdict] / draws
    scope = (f"{draws} bootstrap resamples of the timing samples of {resampled} of the {timed} timed rows "
             f"(seed {seed})")
    # counted in draws, not as 1 − kept: 1 − 190/200 is 0.050000000000000044 > 0.05, which called a verdict
    # replaced in exactly 5 % of the resamples unstable, against the rule's "more than"
    if draws - outcomes[verdict.verdict] > UNSTABLE_SHARE * draws:
        return dataclasses.replace(
            verdict, verdict=UNSTABLE, outcomes=shares, ratios=ratios,
            robustness=f"unstable: on the medians it is {verdict.verdict}; over {scope}: "
                       + ", ".join(f"{w} {s:.1%}" for w, s in shares))
    return dataclasses.replace(verdict, ratios=ratios,
                               robustness=f"stable: {verdict.verdict} in {kept:.1%} of {scope}")


# ---------------------------------------------------------------------------------------------
# The rules
# ---------------------------------------------------------------------------------------------

_TABLE_1_WHERE = "Table 1, sec. 4.1; abstract; sec. 5"


def verdict_precision(pendulum: pd.DataFrame, reading: Reading = READINGS[0]) -> Verdict:
    """Gear (eq. 18, ``gear-k``) against every other fixed-step method at Table 1's step, at one ``reading``
    of Table 1, on the peak-angle error with the tie band and the measurement's floor (:func:`peak_floor`)."""
    claim = (f"Gear is more precise than the other methods at the same step (Table 1 read at {reading.name}: "
             + ", ".join(reading.rivals) + ")", _TABLE_1_WHERE)
    rows = ok_rows(at_step(pendulum, TABLE_STEP)).assign(_e=lambda f: numeric(f, "peak_angle_pct_err"))
    own = set(GEAR_K.values()) - {"gear-k"}  # eq. 18 with another k is Gear's method too, not a rival
    rows = rows[np.isfinite(rows["_e"]) & ~rows["method"].isin(own)]
    gear = row_of(rows, "gear-k")
    missing = [m for m in reading.rivals if row_of(rows, m) is None]
    if gear is None or missing:
        absent = ["gear-k"] * (gear is None) + missing
        return Verdict(*claim, f"no ok row with a peak-angle error at h = {TABLE_STEP:g}: {', '.join(absent)}",
                       UNTESTABLE, "no measurement")
    constants = pendulum_constants(pendulum)
    floor = {i: peak_floor(row, constants) for i, row in rows.iterrows()}
    rows = rows.assign(_floor=pd.Series(floor), _eff=lambda f: np.maximum(f["_e"], f["_floor"])).sort_values("_e")
    gear = row_of(rows, "gear-k")
    better = rows[rows["_eff"] * TIE_FACTOR < gear["_eff"]]
    better_paper = better[better["method"].isin(reading.rivals)]
    at_floor = rows[rows["_e"] <= TIE_FACTOR * rows["_floor"]]
    listed = ", ".join(f"`{m}` {e:.2g} %" + (" (below the floor)" if e <= f else "")
                       for m, e, f in zip(better["method"], better["_e"], better["_floor"]))
    paper_rows = rows[rows["method"].isin(reading.rivals)]

    def against(method: str, effective: float) -> str:
        return ("more precise" if method in set(better["method"]) else
                "tie" if effective <= TIE_FACTOR * gear["_eff"] else "less precise")

    paper_text = ", ".join(f"`{m}` {e:.2g} % ({against(m, g)})"
                           for m, e, g in zip(paper_rows["method"], paper_rows["_e"], paper_rows["_eff"]))
    evidence = (f"Table 1 at {reading.name}, h = {TABLE_STEP:g}: gear-k's peak-angle error is {gear['_e']:.2g} %; "
                f"the floor of the measurement there is {gear['_floor']:.2g} % "
                f"({gear['_floor'] * constants['exact'] / 100:.2g} rad); the paper's other rows: {paper_text}; "
                f"more precise than gear-k by more than {TIE_FACTOR:g}×: "
                + (listed if listed else f"none of the {len(rows) - 1} other fixed-step methods")
                + (f"; within {TIE_FACTOR:g}× of the floor, tied with each other: "
                   + ", ".join(f"`{m}`" for m in at_floor["method"]) if len(at_floor) else ""))
    verdict = HOLDS if better.empty else PARTLY if better_paper.empty else FAILS
    why = (f"holds if no other fixed-step method at the paper's step is more precise than gear-k by more than "
           f"{TIE_FACTOR:g}× (closer is a tie; an error below the floor counts as the floor), partly if only methods "
           f"outside the paper's Table 1 at this reading are; the other k of eq. 18 are Gear's method too and not "
           "counted; the paper does not define its other rows: ours are the classic methods the names stand for "
           "(see \"The methods\")"
           + (f"; the more precise paper rows and their nominal orders (gear-k: {nominal_order('gear-k')}): "
              + ", ".join(f"`{m}` {nominal_order(m)}" for m in better_paper["method"]) if len(better_paper) else ""))
    return Verdict(*claim, evidence, verdict, why)


def verdict_efficiency(pendulum: pd.DataFrame) -> Verdict:
    """Gear against the paper's rows at Table 1's step (both readings) and against every method on the cost
    of the peak-angle targets :data:`PEAK_TARGETS`, each pair by :func:`contest`."""
    claim = ("Gear is more efficient (less time)", _TABLE_1_WHERE)
    at_table = {}
    for row in records(ok_rows(at_step(pendulum, TABLE_STEP))):
        at_table.setdefault(row["method"], row)
    gear = at_table.get("gear-k")
    if gear is None:
        return Verdict(*claim, f"gear-k has no ok row at h = {TABLE_STEP:g}", UNTESTABLE, "no measurement")
    rivals = list(dict.fromkeys(m for r in READINGS for m in r.rivals))
    absent = [m for m in rivals if m not in at_table]
    untimed = [m for m in ("gear-k", *rivals) if m in at_table and not number(at_table[m], "wall_median") > 0]
    if absent or untimed:
        return Verdict(*claim, f"at h = {TABLE_STEP:g}, "
                       + "; ".join(part for part in (f"no ok row: {', '.join(absent)}" if absent else "",
                                                    f"not timed: {', '.join(untimed)}" if untimed else "") if part),
                       UNTESTABLE, "no measurement")
    contests = {m: contest(gear, at_table[m]) for m in rivals}
    ratios = [TimeRatio(f"{m} / gear-k at h = {TABLE_STEP:g}",
                        Spread(number(at_table[m], "wall_median") / number(gear, "wall_median"))) for m in rivals]
    table_win = bool(contests) and all(c.outcome == WIN for c in contests.values())
    costs = cost_to_accuracy(pendulum, "peak_angle_pct_err", ["wall_median", "nfev"], PEAK_TARGETS)
    costs = records(costs[np.isfinite(costs["wall_median"].astype(float))])  # ordered by time
    own = set(GEAR_K.values()) | set(GEAR_METHODS)
    firsts, parts = [], []
    for target in PEAK_TARGETS:
        block = [c for c in costs if c["target"] == target]
        gears = [c for c in block if c["method"] in GEAR_METHODS]
        others = [c for c in block if c["method"] not in own]
        if not gears:
            firsts.append(False)
            parts.append(f"{target:g} %: no Gear method reaches it")
            continue
        best = gears[0]
        unbeaten = [o["method"] for o in others if contest(best, o).outcome != WIN]
        firsts.append(not unbeaten)
        if others:
            ratios.append(TimeRatio(f"{target:g} %: the fastest other method / Gear's fastest",
                                    Spread(others[0]["wall_median"] / best["wall_median"])))
        parts.append(f"{target:g} %: Gear's fastest is `{best['method']}`, "
                     + (f"not more efficient than {len(unbeaten)} of the {len(others)} others that reach it, the "
                        f"fastest `{others[0]['method']}`" if unbeaten else
                        f"more efficient than each of the {len(others)} others that reach it"))
    every_target = bool(firsts) and all(firsts)
    evidence = (f"gear-k at h = {TABLE_STEP:g} against the paper's rows: "
                + "; ".join(f"`{m}` {c.outcome} ({c.why}; {_counts(gear, at_table[m])})" for m, c in contests.items())
                + ". Least time to reach a peak-angle error (cost-to-accuracy table, every method): "
                + "; ".join(parts))
    verdict = HOLDS if table_win and every_target else PARTLY if table_win or every_target else FAILS
    why = (f"holds if gear-k is more efficient than each of the paper's rows at its step (both readings) and a Gear "
           f"method (gear-k or gear) reaches every error target more efficiently than every other method; partly "
           f"if only one of the two; \"more efficient\" is faster by more than {TIE_FACTOR:g}× with at most "
           f"{TIE_FACTOR:g}× the other's rhs calls (a time ratio inside the band is a tie; Jacobian and LU counts "
           "are shown, not weighed: an LU of a 2×2 matrix and an exponential of it do not cost alike)")
    return Verdict(*claim, evidence, verdict, why, ratios=tuple(ratios))


def _counts(a: Mapping, b: Mapping) -> str:
    """The work counts of two rows side by side ("rhs calls 10062 vs 20001, …"; – where one is not reported)."""
    names = {"nfev": "rhs calls", "njev": "Jacobians", "nlu": "LUs"}
    return ", ".join(f"{names[c]} {fmt(number(a, c), '.0f')} vs {fmt(number(b, c), '.0f')}" for c in WORK_COUNTS)


@dataclass(frozen=True)
class _Cell:
    """One setting of a stiff problem compared like with like: ``gear`` (the Gear method there) solves it or
    not, and the ``rivals`` of its kind run there that solve it (with their err_final)."""

    problem: str
    setting: str
    gear: str
    gear_solves: bool
    tried: int
    rivals: tuple[tuple[str, float], ...]

    @property
    def supports(self) -> bool:
        return self.gear_solves and not self.rivals

    def text(self) -> str:
        gear = f"`{self.gear}` solves it" if self.gear_solves else f"`{self.gear}` does not"
        others = ("; of " + str(self.tried) + " others " + (
            "none does" if not self.rivals else "solved by " + ", ".join(f"`{m}` (err_final {e:.1g})"
                                                                           for m, e in self.rivals)))
        return f"{self.problem} {self.setting}: {gear}{others}"


def _stiff_cells(problem: str, frame: pd.DataFrame) -> list[_Cell]:
    """The like-with-like settings of one stiff problem: each h at which gear-k ran (against every other
    fixed-step method at that h) and each rtol at which gear ran (against every adaptive method without the
    implicit trait, the adaptive forms of the paper's explicit methods, at that rtol)."""
    run = frame[~frame["status"].isin(NOT_RUN)].assign(_h=lambda f: numeric(f, "h"), _r=lambda f: numeric(f, "rtol"))
    cells = []
    own = set(GEAR_K.values()) | set(GEAR_METHODS)
    for h, rows in run[run["_h"].notna()].groupby("_h", sort=False):
        gear = row_of(rows, "gear-k")
        if gear is None:
            continue
        rivals = rows[~rows["method"].isin(own)]
        cells.append(_Cell(problem, f"h={h:g}", "gear-k", solves(gear), len(rivals),
                           tuple((r["method"], number(r, "err_final")) for _, r in rivals.iterrows() if solves(r))))
    adaptive = run[run["_h"].isna() & run["_r"].notna()]
    for rtol, rows in adaptive.groupby("_r", sort=False):
        gear = row_of(rows, "gear")
        if gear is None:
            continue
        rivals = rows[~rows["method"].isin(own) & ~rows["method"].map(lambda m: _trait(m, "implicit"))]
        cells.append(_Cell(problem, f"rtol={rtol:g}", "gear", solves(gear), len(rivals),
                           tuple((r["method"], number(r, "err_final")) for _, r in rivals.iterrows() if solves(r))))
    return cells


def verdict_stiff(stiff: Mapping[str, pd.DataFrame]) -> Verdict:
    """Gear against the other methods of its kind at the same setting of each stiff problem (:func:`_stiff_cells`):
    holds when Gear solves each and none of the others does."""
    claim = ("Gear solves stiff equations the other methods cannot",
             "sec. 1 (\"All these methods are not validated for stiff differential equations\"); abstract; sec. 5")
    cells = [c for problem, frame in stiff.items() for c in _stiff_cells(problem, frame)]
    tested = [c for c in cells if c.tried]
    if not tested:
        return Verdict(*claim, "no stiff problem was run with Gear and another method of its kind", UNTESTABLE,
                       "nothing to compare with")
    implicit = sorted({m for f in stiff.values() for m in f["method"].unique()
                       if m not in GEAR_METHODS and m not in GEAR_K.values() and _trait(m, "implicit")
                       and any(solves(r) for _, r in f[f["method"] == m].iterrows())})
    fixed = [c for c in tested if c.gear == "gear-k"]
    adaptive = [c for c in tested if c.gear == "gear"]
    evidence = ("stiff problems section, like with like. Fixed step (eq. 18 against the other fixed-step methods at "
                "the same h): " + ("; ".join(c.text() for c in fixed) or "none run")
                + ". Adaptive (gear against the adaptive explicit methods at the same rtol): "
                + ("; ".join(c.text() for c in adaptive) or "none run"))
    if implicit:
        evidence += f". Other implicit adaptive codes solve them too: {', '.join(f'`{m}`' for m in implicit)}"
    support = sum(c.supports for c in tested)
    verdict = HOLDS if support == len(tested) else FAILS if not support else PARTLY
    why = (f"a method solves a problem at a setting when its row there is ok with err_final ≤ {SOLVED_ERROR:g}; "
           "fixed-step methods are compared with fixed-step ones at the same h (same steps, so the same grid), "
           "adaptive ones with adaptive explicit ones at the same rtol; the claim holds when at every such setting "
           "Gear solves the problem and none of the others does, partly when at some, does not hold when at none "
           "(rows that never ran, unavailable or unsupported, are not counted)"
           + ("; the other implicit codes that solve them show it is a property of implicit methods, not of Gear's"
              if implicit else ""))
    return Verdict(*claim, evidence, verdict, why)


def verdict_order(orders: Mapping[int, float]) -> Verdict:
    claim = ("the k-step formula's truncation error is O(h^{k+1})", "sec. 3, eq. 19")
    if not orders:
        return Verdict(*claim, "no gear-k rows", UNTESTABLE, "no measurement")
    text = ", ".join(f"k={k}: {o:.2f}" for k, o in orders.items())
    off = [k for k in GEAR_K if not (math.isfinite(orders.get(k, math.nan)) and abs(orders[k] - k) <= ORDER_SLACK)]
    verdict = HOLDS if not off else PARTLY if len(off) < len(GEAR_K) else FAILS
    evidence = f"every k section: observed global order on the pendulum (err_traj) {text}"
    if off:
        evidence += f"; off by more than {ORDER_SLACK:g} or not measured: k = {', '.join(map(str, off))}"
    why = ("a local error O(h^{k+1}) gives a global error O(h^k): the claim holds when the observed global order "
           f"is within {ORDER_SLACK:g} of k for every k = 1…6 (fit above the Newton floor, see \"Every k of eq. 18\")")
    return Verdict(*claim, evidence, verdict, why)


def verdict_poly7(distance: float | None, evidence: str) -> Verdict:
    claim = ("the degree-7 polynomial is an adequate model of the backlash", "sec. 2, eq. 9; abstract")
    if distance is None or not math.isfinite(distance):
        return Verdict(*claim, evidence or "Figure 3 was not computed", UNTESTABLE, "no measurement")
    verdict = HOLDS if distance <= POLY7_ADEQUATE else PARTLY if distance <= 4 * POLY7_ADEQUATE else FAILS
    why = (f"holds when the poly7 steady response lies within {POLY7_ADEQUATE:.0%} of the exact dead zone's "
           f"peak-to-peak DTE, partly up to {4 * POLY7_ADEQUATE:.0%}; the paper gives no coefficients: the fit is ours "
           "(least squares on x = −3 … 3), so the verdict is on the polynomial the paper describes, not on its numbers")
    return Verdict(*claim, evidence, verdict, why)


def _size_of(frame: pd.DataFrame) -> str:
    """The dimension of the 2-D Brusselator of ``frame``'s rows (2 N²), as text ("?" when not known)."""
    n = param(frame, "N")
    return str(int(2 * n * n)) if math.isfinite(n) else "?"


def verdict_large(large: pd.DataFrame, memory: Mapping[str, Mapping] | None = None) -> Verdict:
    """``gear`` against every method of another family (:data:`FAMILIES`) that solves the large problem, by
    :func:`contest`; the BDF codes beside it are shown (whether our code keeps up with CVODE) but do not decide."""
    claim = ("Gear suits large systems", "abstract (\"especially for large differential equations\"); sec. 5")
    if large.empty:
        return Verdict(*claim, "no large problem was run", UNTESTABLE, "no measurement")
    rows = records(large)
    gear = next((r for r in rows if r["method"] == "gear"), None)
    if not solves(gear):
        status = "no row" if gear is None else f"{gear['status']}, err_final {fmt(number(gear, 'err_final'), '.2g')}"
        return Verdict(*claim, f"gear did not solve it ({status})", FAILS, "Gear must solve the large problem")
    competitors = [r for r in rows if r["method"] != "gear" and r["method"] in FAMILIES]
    other = [r for r in competitors if FAMILIES[r["method"]] != GEAR_FAMILY]
    solving = [r for r in other if solves(r)]
    ratios = tuple(TimeRatio(f"{r['method']} / gear", Spread(number(r, "wall_median") / number(gear, "wall_median")))
                   for r in competitors if solves(r))
    mem = (memory or {}).get("gear", {})
    head = (f"large problem section: gear solves n = {_size_of(large)} in {number(gear, 'wall_median'):.3g} s "
            f"(err_final {number(gear, 'err_final'):.2g}, {fmt(number(gear, 'nfev'), '.0f')} rhs calls)"
            + (f", its solve adding {mem['added_mb']:.0f} MB to the process" if "added_mb" in mem else ""))
    same = [r for r in competitors if FAMILIES[r["method"]] == GEAR_FAMILY]
    same_text = "; BDF codes beside it: " + (", ".join(f"`{r['method']}` {contest(gear, r).outcome} "
                                                     f"({contest(gear, r).why})" if solves(r) else
                                                     f"`{r['method']}` {r['status']}" for r in same) or "none")
    why = ("the claim is that Gear's kind of method, BDF, suits large systems especially: it holds when gear is more "
           f"efficient (faster by more than {TIE_FACTOR:g}× with at most {TIE_FACTOR:g}× the rhs calls) than every "
           "method of another family that solves the problem, partly when it ties with some and beats the rest, "
           "does not hold when one of them beats it; without a method of another family that solves it, it cannot be "
           "tested as run (gear is given the problem's sparse Jacobian and factors it with sparse LU, which the paper "
           "does not mention)")
    if not solving:
        tried = ", ".join(f"`{r['method']}` ({FAMILIES[r['method']]}) {r['status']}" for r in other) or "none was run"
        return Verdict(*claim, f"{head}; methods of another family: {tried}{same_text}", UNTESTABLE, why,
                       ratios=ratios)
    outcomes = [(r, contest(gear, r)) for r in solving]
    unsolved = [r for r in other if not solves(r)]
    evidence = (f"{head}; against the methods of another family that solve it: "
                + "; ".join(f"`{r['method']}` ({FAMILIES[r['method']]}) {c.outcome}: {c.why}, "
                            f"{fmt(number(r, 'nfev'), '.0f')} rhs calls" for r, c in outcomes)
                + ("; not solved by " + ", ".join(f"`{r['method']}` ({r['status']})" for r in unsolved)
                   if unsolved else "") + same_text)
    kinds = {c.outcome for _, c in outcomes}
    verdict = FAILS if LOSS in kinds else HOLDS if kinds == {WIN} else PARTLY
    return Verdict(*claim, evidence, verdict, why, ratios=ratios)


def verdict_adaptivity(summaries: Sequence) -> Verdict:
    """From step traces of ``gear`` (objects with ``problem``, ``status``, ``h``, ``orders``, ``order_changes``
    and ``nsteps``, as :func:`gear_harness.studies.traces.step_trace` gives)."""
    claim = ("Gear changes step size and order automatically", "sec. 1; sec. 5 (\"auto-adaptive algorithm\")")
    if not summaries:
        return Verdict(*claim, "no trace was computed", UNTESTABLE, "no measurement")
    parts, passed = [], []
    for s in summaries:
        h = np.asarray(s.h[:-1] if len(s.h) > 1 else s.h, dtype=float)  # the last step is cut to end at t_end
        h_min, h_max = (float(h.min()), float(h.max())) if h.size else (math.nan, math.nan)
        ratio = h_max / h_min if h_min > 0 else math.nan
        parts.append(f"{s.problem} ({s.status}): h from {h_min:.2g} to {h_max:.2g} ({ratio:.2g}×), orders "
                     f"{', '.join(map(str, s.orders))}, {s.order_changes} order changes in {s.nsteps} steps")
        passed.append(s.status == "ok" and ratio >= 10 and len(s.orders) >= 2)
    verdict = HOLDS if all(passed) else PARTLY if any(passed) else FAILS
    why = ("holds when each traced solution of the variable-step, variable-order code (`gear`) ends ok and its h "
           "varies by at least 10× (the last step, cut to end at t_end, left out) with more than one order used; "
           "the paper's eq. 18 (`gear-k`) keeps its k and h fixed by construction")
    return Verdict(*claim, "step and order figure: " + "; ".join(parts), verdict, why)


def verdict_work_per_step(stiff: Mapping[str, pd.DataFrame]) -> Verdict:
    """The calculations each implicit method (:data:`IMPLICIT_COMPARED`) takes to reach the err_final targets of
    each stiff problem (:func:`gear_harness.tables.default_targets`), rhs calls, Jacobians and LU factorizations
    ranked apart (:func:`gear_harness.tables.cost_to_accuracy` on each)."""
    claim = ("Gear takes fewer calculations per step for the implicit equations than most other methods", "sec. 5")
    cells, parts = [], []
    for problem, frame in stiff.items():
        rows = ok_rows(frame[frame["method"].isin(IMPLICIT_COMPARED)])
        targets = default_targets(rows, "err_final")
        if rows.empty or not targets:
            continue
        table = cost_to_accuracy(rows, "err_final", list(WORK_COUNTS), targets)
        for target in targets:
            block = table[table["target"] == target]
            for count in WORK_COUNTS:
                reached = block[np.isfinite(block[count].astype(float))]
                gear = reached[reached["method"] == "gear"]
                others = reached[reached["method"] != "gear"]
                if gear.empty or len(others) < 2:
                    continue
                g = float(gear[count].iloc[0])
                values = others[count].astype(float)
                fewer, more = int((values > TIE_FACTOR * g).sum()), int((TIE_FACTOR * values < g).sum())
                cells.append(fewer > len(others) / 2)
                cheapest = others.loc[values.idxmin()]
                parts.append(f"{problem} to {target:g}, {count}: gear {g:.0f}, under 1/{TIE_FACTOR:g} of {fewer} of "
                             f"the {len(others)} others, over {TIE_FACTOR:g}× {more}, tied with "
                             f"{len(others) - fewer - more} (least: `{cheapest['method']}` {cheapest[count]:.0f})")
    if not cells:
        return Verdict(*claim, "gear and at least two other implicit methods did not reach a common err_final target",
                       UNTESTABLE, "no measurement")
    verdict = HOLDS if all(cells) else PARTLY if any(cells) else FAILS
    why = (f"the claim is read as the work a solution of given accuracy costs (a count per step rewards many cheap "
           f"steps): for each stiff problem and err_final target, the rhs calls, Jacobians and LU factorizations "
           f"each implicit method ({', '.join(IMPLICIT_COMPARED)}) needs to reach it (cost-to-accuracy, interpolated), "
           f"each count ranked apart; in a (problem, target, count) cell gear takes fewer calculations than most when "
           f"it needs less than 1/{TIE_FACTOR:g} of the count of more than half of the others that reach the target "
           "(closer is a tie); holds in every cell, partly in some, does not hold in none")
    return Verdict(*claim, "stiff problems section, work to reach an accuracy: " + "; ".join(parts), verdict, why)


def verdict_experiment() -> Verdict:
    return Verdict("the computed response agrees with experimental measurements", "sec. 4.2 (ref. [5])",
                   "none: the paper shows no measured curve and gives too few of the gear's parameters to compare "
                   "with Blankenship & Kahraman (1996), whose data we do not have", UNTESTABLE,
                   "no experimental data; Figure 3 rests on our assumptions for what the paper omits")


def verdict_universal(frames: Mapping[str, pd.DataFrame]) -> Verdict:
    solved, total = [], 0
    for frame in frames.values():
        for spec, rows in frame.groupby(["problem", "params"]):
            total += 1
            gear = rows[rows["method"] == "gear"]
            if not gear.empty and (gear["status"] == "ok").all():
                solved.append(spec[0])
    return Verdict("Gear is valid for all kinds of differential equations", "abstract; sec. 5",
                   f"`gear` solved {len(solved)} of the {total} problem settings of this study at every tolerance",
                   UNTESTABLE, "a universal claim; the study's problems are a sample, which it passes or not as shown")


def by_kernel(rule: Callable[[pd.DataFrame], Verdict], rows: pd.DataFrame) -> list[Verdict]:
    """A verdict that rests on times, for both of Gear's step loops: ``robust(rule, …)`` on the rows without the
    Python-kernel twins (``gear`` is the compiled loop), then on the rows with each twin in its method's place
    (:func:`~gear_harness.studies.comparison.on_python_kernel`). One verdict when the two agree (its evidence says
    so), both when they do not (the second's claim names the Python loop): the kernel decides it then."""
    main = robust(rule, without_twins(rows))
    if rows.empty or "method" not in rows or not rows["method"].isin(PYTHON_KERNEL_TWINS).any():
        return [main]
    twin = robust(rule, on_python_kernel(rows))
    if twin.verdict == main.verdict:
        return [dataclasses.replace(main, evidence=f"{main.evidence}. The same verdict with Gear on its Python step "
                                                   "loop (`gear-python` in `gear`'s place)")]
    return [dataclasses.replace(main, evidence=f"{main.evidence}. With Gear on its Python step loop the verdict is "
                                               f"{twin.verdict} (next row): the kernel decides it"),
            dataclasses.replace(twin, claim=f"{twin.claim}, with Gear on its Python step loop (`gear-python`)")]


def verdict_table(verdicts: Sequence[Verdict]) -> list[str]:
    """The verdicts as a markdown table: each time ratio a verdict compared is printed after its evidence with
    its bootstrap interval ([low–high], :data:`~gear_harness.tables.INTERVAL` of the resamples), or alone when
    its rows hold one timing sample."""
    lines = ["| claim | where | evidence (this report) | verdict | rule | robustness |", "|---|---|---|---|---|---|"]
    for v in verdicts:
        evidence = v.evidence
        if v.ratios:
            evidence += (f". Time ratios [{INTERVAL:.0%} bootstrap interval]: "
                         + "; ".join(r.text() for r in v.ratios))
        cells = [escape(text.replace("`", ""), None) for text in (v.claim, v.where, evidence, v.why, v.robustness)]
        lines.append(f"| {cells[0]} | {cells[1]} | {cells[2]} | **{v.word}** | {cells[3]} | {cells[4]} |")
    return lines

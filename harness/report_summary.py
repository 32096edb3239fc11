"""A comparison's answer first: the fastest method per problem, a ranking over problems and a recommendation.

Everything here is a pure function of a comparison's current rows (a DataFrame with the store's columns, as
:func:`gear_harness.report.write_report` holds it); nothing reads the store or writes a file.
:func:`summary_section` turns it into the markdown that opens a report; the functions under it return small
frozen dataclasses that a study's report and the tests read.

A *problem* is a problem with one parameter set (``gear-pair (backlash=exact)``). Two views:

- **by error target** (:func:`board_at_target`): a method's cost on a problem is the least cost at which its
  work-precision curve reaches the target, exactly as in the report's cost-to-accuracy tables
  (:func:`gear_harness.tables.least_cost`: interpolated log-log between neighbouring settings, never
  extrapolated). Without given targets each problem takes part at the targets of its own cost table
  (:func:`gear_harness.tables.default_targets`: those inside its measured errors); a problem where no method
  reaches a target is left out at it, and said so.
- **by rtol** (:func:`board_at_rtol`): at each rtol of the adaptive methods, a method's cost on a problem is
  the cost of its ok row at that rtol, whatever error that row has (shown beside it). Fixed-step methods have
  no rtol: they appear in the target view only.

The rule, the same in both views (:func:`rule_text` states it in the report):

1. **Tie.** A cost that is a time is noisy: every timed run of a row (``wall_samples``) is resampled
   (:func:`gear_harness.tables.bootstrap_medians`, :data:`~gear_harness.tables.BOOTSTRAP_DRAWS` draws, a fixed
   seed per row), an interpolated cost is recomputed on each draw from its two rows' resampled medians, and two
   costs are **tied** when the central :data:`~gear_harness.tables.INTERVAL` share of their ratio's bootstrap
   distribution includes 1 (:func:`gear_harness.tables.interval`). When neither side has two samples the tie
   **cannot be judged** (said, never guessed). A count (nfev …) has no noise: two counts tie only when equal.
2. **Fastest per problem** (:func:`fastest_per_problem`): the method of least cost, the runner-up and the
   ratio runner-up / fastest; every method tied with the fastest is named with it.
3. **Ranking** (:func:`ranking`): per method, the geometric mean over the problems it reaches of (its cost /
   the least cost on that problem), and how many problems it reaches (k of n, n: the problems some method
   reaches). Methods are ordered by k (more first: a method that misses a problem ranks after every method
   that reaches more, whatever its mean; a missed problem is no ratio at all, neither a penalty nor a free 1),
   then by that mean. A method shares the rank of the method that opens its group when both reach as many
   problems and the geometric mean of their cost ratio over the problems both reach is tied with 1 (rule 1,
   the problems resampled together).
4. **Recommendation** (:func:`recommendation`): the first-ranked method, with the methods tied with it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .figures import error_column, numeric, short_number
from .markdown import escape, plain
from .report_sections import ReportOptions
from .tables import (
    BOOTSTRAP_DRAWS,
    BOOTSTRAP_SEED,
    INTERVAL,
    Spread,
    bootstrap_medians,
    default_targets,
    fmt,
    interval,
    least_cost,
    timing_samples,
)

#: the cost columns whose values are times (noisy: ties are judged on resampled timings)
TIME_COSTS = ("wall_median",)
#: the views of a board
TARGET, RTOL = "target", "rtol"
#: what a fastest-per-problem comparison found: one fastest, a tie, a tie that cannot be judged, one method
#: alone reaching the target, no method at all
WIN, TIE, NOT_JUDGED, ALONE, NONE = "win", "tie", "not judged", "alone", "none"


# ---------------------------------------------------------------------------------------------
# Boards: each method's cost on each problem, at one target or rtol
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cost:
    """One method's cost on one problem: ``value`` of the board's first cost, ``costs`` (every cost column of
    the board, NaN where not known), ``error`` (the row's error at an rtol; the target at a target), ``how``
    (the setting, or the two settings interpolated between) and ``draws`` (the bootstrap values of ``value``;
    None for a count, which has no noise)."""

    value: float
    costs: Mapping[str, float]
    error: float
    how: str
    draws: np.ndarray | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Board:
    """Each method's cost on each problem at one error target or one rtol.

    ``view`` (:data:`TARGET` or :data:`RTOL`) and ``level`` (the target or the rtol); ``error`` the error column
    (its name, or ``"error"`` when problems differ in theirs); ``costs`` the cost columns (the first is compared);
    ``problems`` the problems in play (those where some method has a cost, in order); ``methods`` every method
    compared; ``cells[problem][method]`` the :class:`Cost` of each method that reaches the target (or has an ok
    row at the rtol) on the problem; ``left_out`` the problems that take part but where no method does."""

    view: str
    level: float
    error: str
    costs: tuple[str, ...]
    problems: tuple[str, ...]
    methods: tuple[str, ...]
    cells: Mapping[str, Mapping[str, Cost]]
    left_out: tuple[str, ...] = ()

    @property
    def cost(self) -> str:
        return self.costs[0]

    @property
    def timed(self) -> bool:
        """Whether the compared cost is a time (noisy) rather than a count."""
        return self.cost in TIME_COSTS

    @property
    def what(self) -> str:
        """``err_final ≤ 1e-6`` or ``rtol 1e-6``."""
        level = short_number(self.level)
        return f"{self.error} ≤ {level}" if self.view == TARGET else f"rtol {level}"


def problem_labels(frame: pd.DataFrame) -> dict[tuple[str, str], str]:
    """The label of each (problem, params) of ``frame``: the problem's name, and when it has several parameter
    sets, the parameters in which they differ (``gear-pair (backlash=exact)``). Raw text: escape it to show it."""
    labels = {}
    for problem, group in frame.groupby("problem", sort=True):
        sets = {text: json.loads(text) for text in group["params"].unique()}
        keys = sorted({k for values in sets.values() for k in values})
        varying = [k for k in keys if len({json.dumps(v.get(k), sort_keys=True) for v in sets.values()}) > 1]
        for text, values in sets.items():
            detail = ", ".join(f"{k}={values.get(k)}" for k in varying)
            labels[(problem, text)] = f"{problem} ({detail})" if detail else problem
    return labels


def _problem_sets(frame: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """``(label, rows)`` of each problem with one parameter set, in the order of their labels."""
    labels = problem_labels(frame)
    sets = [(labels[(p, q)], rows) for (p, q), rows in frame.groupby(["problem", "params"], sort=True)]
    return sorted(sets, key=lambda item: item[0])


def _error_of(rows: pd.DataFrame, options: ReportOptions) -> str:
    return options.error or error_column(rows)


def _curve(rows: pd.DataFrame, error: str) -> pd.DataFrame:
    """The ok rows of one method with a finite positive ``error`` (as ``_err``), ordered along the setting axis
    from the loosest setting to the tightest (rtol, then h, each decreasing): the curve of the cost tables."""
    ok = rows[rows["status"] == "ok"].assign(_err=numeric(rows, error), _rtol=numeric(rows, "rtol"),
                                             _h=numeric(rows, "h"))
    ok = ok[np.isfinite(ok["_err"]) & (ok["_err"] > 0)]
    return ok.sort_values(["_rtol", "_h"], ascending=False, na_position="last")


def _row_draws(row: pd.Series) -> np.ndarray:
    """The bootstrap medians of one row's timed runs, with a seed of its own (the same row resamples alike in
    every comparison it is in, and a report made twice reads the same)."""
    key = "|".join(str(row.get(c)) for c in ("problem", "params", "method", "setting"))
    rng = np.random.default_rng([BOOTSTRAP_SEED, zlib.crc32(key.encode())])
    return bootstrap_medians(timing_samples(row), rng, BOOTSTRAP_DRAWS)


def _geometric(parts: Sequence[tuple[np.ndarray, float]]) -> np.ndarray | None:
    """Π draws_i ** weight_i, draw by draw; None when a draw is not a positive number."""
    logs = np.zeros(BOOTSTRAP_DRAWS)
    for draws, weight in parts:
        if not np.all(np.isfinite(draws) & (draws > 0)):
            return None
        logs = logs + weight * np.log(draws)
    return np.exp(logs)


def _target_cost(curve: pd.DataFrame, costs: Sequence[str], target: float, timed: bool) -> Cost | None:
    """One method's :class:`Cost` at ``target`` on its ``curve``, or None when it does not reach it with a
    known first cost."""
    if curve.empty:
        return None
    reaches = {c: least_cost(curve, c, target) for c in costs}
    first = reaches[costs[0]]
    if not math.isfinite(first.cost):
        return None
    # the bootstrap follows the points least_cost made the cost of
    draws = _geometric([(_row_draws(curve.iloc[i]), w) for i, w in first.points]) if timed else None
    return Cost(first.cost, {c: r.cost for c, r in reaches.items()}, target, first.how, draws)


def targets_of(frame: pd.DataFrame, options: ReportOptions) -> tuple[float, ...]:
    """The error targets of a summary of ``frame``: ``options.targets``, or every target of some problem's
    cost table (:func:`gear_harness.tables.default_targets` of each problem), from the loosest."""
    if options.targets:
        return tuple(sorted(set(options.targets), reverse=True))
    found = set()
    for _, rows in _problem_sets(frame):
        found.update(default_targets(rows, _error_of(rows, options)))
    return tuple(sorted(found, reverse=True))


def _costs(frame: pd.DataFrame, options: ReportOptions) -> tuple[str, ...]:
    return tuple(c for c in options.cost if numeric(frame, c).notna().any())


def _common_error(sets: Sequence[tuple[str, pd.DataFrame]], options: ReportOptions) -> str:
    names = {_error_of(rows, options) for _, rows in sets}
    return names.pop() if len(names) == 1 else "error"


def board_at_target(frame: pd.DataFrame, target: float, options: ReportOptions = ReportOptions()) -> Board:
    """Each method's least cost to reach ``target`` on each problem of ``frame`` (see the module docstring);
    without ``options.targets`` a problem takes part only when ``target`` is one of its default targets.
    ``ValueError`` naming the value when ``target`` is not a finite number > 0."""
    if not (isinstance(target, (int, float)) and math.isfinite(target) and target > 0):
        raise ValueError(f"target={target!r} is not an error target: it must be a finite number > 0")
    costs = _costs(frame, options)
    sets = _problem_sets(frame)
    methods = tuple(sorted(set(frame["method"])))
    cells, problems, left_out = {}, [], []
    for label, rows in sets:
        error = _error_of(rows, options)
        if not costs or (not options.targets and target not in default_targets(rows, error)):
            continue
        here = {}
        for method, mine in rows.groupby("method", sort=True):
            cost = _target_cost(_curve(mine, error), costs, target, costs[0] in TIME_COSTS)
            if cost is not None:
                here[method] = cost
        if here:
            cells[label] = here
            problems.append(label)
        else:
            left_out.append(label)
    return Board(TARGET, float(target), _common_error(sets, options), costs or tuple(options.cost[:1]),
                 tuple(problems), methods, cells, tuple(left_out))


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(abs(a), abs(b))


def adaptive_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``frame`` with an rtol and no fixed step h (the adaptive methods')."""
    return frame[numeric(frame, "rtol").notna() & numeric(frame, "h").isna()]


def rtols_of(frame: pd.DataFrame) -> tuple[float, ...]:
    """The rtols of the adaptive rows of ``frame``, from the loosest."""
    found: list[float] = []
    for value in sorted(numeric(adaptive_rows(frame), "rtol").dropna().unique(), reverse=True):
        if value > 0 and not any(_same(value, v) for v in found):
            found.append(float(value))
    return tuple(found)


def _number(row: pd.Series, column: str) -> float:
    value = pd.to_numeric(pd.Series([row.get(column)]), errors="coerce").iloc[0]
    return float(value) if pd.notna(value) else math.nan


def board_at_rtol(frame: pd.DataFrame, rtol: float, options: ReportOptions = ReportOptions()) -> Board:
    """Each adaptive method's cost at ``rtol`` on each problem of ``frame``: its ok row's first cost (and its
    error beside it); a method with no ok row there, or none with that cost, has no cost on the problem.
    ``ValueError`` naming the value when ``rtol`` is not a finite number > 0."""
    if not (isinstance(rtol, (int, float)) and math.isfinite(rtol) and rtol > 0):
        raise ValueError(f"rtol={rtol!r} is not a tolerance: it must be a finite number > 0")
    costs = _costs(frame, options)
    sets = _problem_sets(frame)
    methods: set[str] = set()
    cells, problems = {}, []
    for label, rows in sets:
        at = adaptive_rows(rows)
        at = at[[_same(float(r), rtol) for r in numeric(at, "rtol")]]
        methods.update(at["method"])
        error = _error_of(rows, options)
        here = {}
        for _, row in at[at["status"] == "ok"].sort_values("method").iterrows():
            values = {c: _number(row, c) for c in costs}
            if not costs or not math.isfinite(values[costs[0]]) or row["method"] in here:
                continue
            draws = _row_draws(row) if costs[0] in TIME_COSTS else None
            here[row["method"]] = Cost(values[costs[0]], values, _number(row, error), str(row["setting"]), draws)
        if here:
            cells[label] = here
            problems.append(label)
    return Board(RTOL, float(rtol), _common_error(sets, options), costs or tuple(options.cost[:1]), tuple(problems),
                 tuple(sorted(methods)), cells)


# ---------------------------------------------------------------------------------------------
# Ratios and ties
# ---------------------------------------------------------------------------------------------


def _ratio(top: Sequence[Cost], bottom: Sequence[Cost]) -> Spread:
    """The geometric mean of top_i / bottom_i (one pair: the ratio) with its bootstrap interval, the pairs
    resampled together (NaN bounds: not resampled, a count, or no spread)."""
    value = math.exp(sum(math.log(t.value / b.value) for t, b in zip(top, bottom)) / len(top))
    if any(c.draws is None for c in (*top, *bottom)):
        return Spread(value)
    logs = sum(np.log(t.draws / b.draws) for t, b in zip(top, bottom)) / len(top)
    return interval(np.exp(logs), value)


def _positive(cost: Cost) -> bool:
    return math.isfinite(cost.value) and cost.value > 0


def spread_text(spread: Spread) -> str:
    """``spread`` as :meth:`gear_harness.tables.Spread.text` writes it, its interval left out when its bounds
    read alike at three digits (``1 [1–1]``: a method fastest in nearly every resample)."""
    if spread.measured and f"{spread.low:.3g}" == f"{spread.high:.3g}" == f"{spread.value:.3g}":
        return Spread(spread.value).text()
    return spread.text()


def tie(spread: Spread, timed: bool) -> bool | None:
    """Whether a cost ratio ``spread`` is a tie (rule 1 of the module docstring): its interval includes 1 for a
    time, the ratio is 1 for a count; None when a time's interval could not be resampled (cannot be judged)."""
    if not math.isfinite(spread.value):
        return None
    if not timed:
        return _same(spread.value, 1.0)
    if not spread.measured:
        return True if _same(spread.value, 1.0) else None
    return spread.low <= 1.0 <= spread.high


# ---------------------------------------------------------------------------------------------
# Fastest per problem
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fastest:
    """The fastest method on one problem of a :class:`Board`: ``method`` (None when no method has a cost) with
    its :class:`Cost`, the ``runner_up`` and ``ratio`` = runner-up's cost / the fastest's (with its interval),
    ``outcome`` (:data:`WIN`, :data:`TIE`, :data:`NOT_JUDGED`, :data:`ALONE`, :data:`NONE`) and ``tied``: the
    other methods tied with the fastest (rule 1), cheapest first."""

    problem: str
    method: str | None
    cost: Cost | None
    runner_up: str | None
    ratio: Spread
    outcome: str
    tied: tuple[str, ...] = ()


def _order(cells: Mapping[str, Cost]) -> list[tuple[str, Cost]]:
    return sorted(((m, c) for m, c in cells.items() if _positive(c)), key=lambda item: (item[1].value, item[0]))


def fastest_per_problem(board: Board) -> tuple[Fastest, ...]:
    """The :class:`Fastest` of each problem of ``board`` (its order), then a :data:`NONE` one for each problem
    left out (no method reaches the target there)."""
    found = []
    for problem in board.problems:
        ordered = _order(board.cells[problem])
        if not ordered:
            found.append(Fastest(problem, None, None, None, Spread(math.nan), NONE))
            continue
        (method, cost), rest = ordered[0], ordered[1:]
        if not rest:
            found.append(Fastest(problem, method, cost, None, Spread(math.nan), ALONE))
            continue
        ratio = _ratio([rest[0][1]], [cost])
        verdict = tie(ratio, board.timed)
        tied = tuple(m for m, c in rest if tie(_ratio([c], [cost]), board.timed))
        outcome = TIE if verdict else NOT_JUDGED if verdict is None else WIN
        found.append(Fastest(problem, method, cost, rest[0][0], ratio, outcome, tied))
    found += [Fastest(problem, None, None, None, Spread(math.nan), NONE) for problem in board.left_out]
    return tuple(found)


# ---------------------------------------------------------------------------------------------
# Ranking
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Standing:
    """One method's place in a :class:`Ranking`: ``rank`` (shared by a tie: ``shared``), the problems it
    ``reached`` of ``of``, ``ratio`` the geometric mean over them of its cost / the least cost there (with its
    interval; NaN when it reaches none), ``versus`` the method that opens the rank group before it (None: the
    first, or no problem in common) and ``against`` the geometric-mean cost ratio to that method over the
    problems both reach (rule 3; it shares that rank when tied and reaching as many), ``judged`` False when that
    tie could not be judged, ``fastest_on`` the problems where it is the fastest, and ``error`` the geometric mean
    of its errors there (at an rtol; NaN when not measured)."""

    method: str
    rank: int
    reached: int
    of: int
    ratio: Spread
    shared: bool = False
    versus: str | None = None
    against: Spread = Spread(math.nan)
    judged: bool = True
    fastest_on: int = 0
    error: float = math.nan


@dataclass(frozen=True)
class Ranking:
    """The :class:`Standing` of every method of a :class:`Board` (``board``), first-ranked first."""

    board: Board
    standings: tuple[Standing, ...]


def _best_draws(costs: Sequence[Cost]) -> np.ndarray | None:
    if any(c.draws is None for c in costs):
        return None
    return np.min(np.vstack([c.draws for c in costs]), axis=0)


def ranking(board: Board) -> Ranking:
    """Every method of ``board`` ranked by rule 3 of the module docstring: by problems reached (more first), then
    by the geometric mean of its cost ratio to the least cost on each problem; tied methods share a rank."""
    n = len(board.problems)
    best = {}
    for problem in board.problems:
        ordered = _order(board.cells[problem])
        if ordered:
            best[problem] = (ordered[0], _best_draws([c for _, c in ordered]))
    rows = []
    for method in board.methods:
        mine = {p: board.cells[p][method] for p in board.problems
                if method in board.cells[p] and _positive(board.cells[p][method]) and p in best}
        if mine:
            value = math.exp(sum(math.log(c.value / best[p][0][1].value) for p, c in mine.items()) / len(mine))
            if all(c.draws is not None and best[p][1] is not None for p, c in mine.items()):
                logs = sum(np.log(c.draws / best[p][1]) for p, c in mine.items()) / len(mine)
                spread = interval(np.exp(logs), value)
            else:
                spread = Spread(value)
            errors = [c.error for c in mine.values() if math.isfinite(c.error) and c.error > 0]
            error = math.exp(sum(map(math.log, errors)) / len(errors)) if errors and board.view == RTOL else math.nan
        else:
            spread, error = Spread(math.nan), math.nan
        wins = sum(1 for p in mine if best[p][0][0] == method)
        rows.append((method, mine, spread, wins, error))
    rows.sort(key=lambda r: (-len(r[1]), math.isnan(r[2].value), r[2].value if r[1] else 0.0, r[0]))
    standings: list[Standing] = []
    group: tuple[str, dict, int] | None = None  # the method that opens the current rank group, its costs, rank
    for place, (method, mine, spread, wins, error) in enumerate(rows, start=1):
        against, judged, shared = Spread(math.nan), True, False
        common = [p for p in mine if group is not None and p in group[1]]
        if common:
            against = _ratio([mine[p] for p in common], [group[1][p] for p in common])
            if len(mine) == len(group[1]):
                verdict = tie(against, board.timed)
                judged, shared = verdict is not None, bool(verdict)
        versus = group[0] if common else None
        if not shared:
            group = (method, mine, place)
        standings.append(Standing(method, group[2], len(mine), n, spread, shared, versus, against, judged, wins,
                                  error))
    # the method that opens a group shares its rank when another one ties with it
    tied = {s.rank for s in standings if s.shared}
    standings = [dataclasses.replace(s, shared=True) if s.rank in tied else s for s in standings]
    return Ranking(board, tuple(standings))


# ---------------------------------------------------------------------------------------------
# The recommendation
# ---------------------------------------------------------------------------------------------


def _cost_name(board: Board) -> str:
    return "time" if board.timed else board.cost


def recommendation(result: Ranking) -> str:
    """One sentence: the first-ranked method of ``result`` by the rule of the module docstring, how many
    problems it reaches, its geometric-mean cost ratio, the methods tied with it, else the next method that
    reaches as many problems and its cost ratio (or that the tie cannot be judged), and a method of a lower mean
    that ranks after it because it misses problems."""
    board = result.board
    at_target = board.view == TARGET
    n = len(board.problems)
    standings = [s for s in result.standings if s.reached]
    if not standings:
        return (f"At {escape(board.what)}: no method {'reaches the target' if at_target else 'has an ok row'} on "
                "any problem; nothing to recommend.")
    first = standings[0]
    where = (f"the one problem compared ({escape(board.problems[0])})" if n == 1
             else ("both problems" if n == 2 else f"all {n} problems") if first.reached == n
             else f"{first.reached} of {n} problems (no method {'reaches' if at_target else 'solves'} all)")
    text = (f"At {escape(board.what)}: use `{escape(first.method)}` — it "
            + (f"reaches the target on {where}" if at_target else f"has an ok, timed row on {where}"))
    fewer = [s for s in standings if s.reached < first.reached and s.ratio.value < first.ratio.value]
    if n > 1 and first.fastest_on == first.reached == n:
        text += " and is the fastest on each"
    elif n > 1:
        among = " of the methods that reach as many" if at_target else " of the methods with as many ok rows"
        text += (f" and its geometric-mean {_cost_name(board)} ratio to the fastest, {spread_text(first.ratio)}, is "
                 "the least" + (among if fewer else ""))
    elif len(standings) == 1:
        text += ", the only method that " + ("does" if at_target else "has one")
    else:
        text += " at the least cost"
    if not at_target and math.isfinite(first.error):
        text += f" (its {escape(board.error)}" + (", geometric mean over the problems" if n > 1 else "") \
                + f": {fmt(first.error)})"
    tied = [s for s in standings[1:] if s.shared and s.rank == first.rank]
    if tied:
        text += "; " + "; ".join(f"`{escape(s.method)}` is tied with it ({spread_text(s.against)} × its cost)"
                                 for s in tied)
    else:
        nxt = next((s for s in standings[1:] if s.reached == first.reached), None)
        if nxt is not None and not nxt.judged:
            text += (f"; whether `{escape(nxt.method)}` ({spread_text(nxt.against)} × its cost) ties with it cannot be "
                     "judged (no timing samples)")
        elif nxt is not None and math.isfinite(nxt.against.value):
            text += f"; next: `{escape(nxt.method)}`, {spread_text(nxt.against)} × its cost"
    if fewer:
        s = fewer[0]
        text += (f"; `{escape(s.method)}` has a lower mean ({spread_text(s.ratio)}) but "
                 f"{'reaches the target on' if at_target else 'has an ok, timed row on'} only {s.reached} of {n}")
    return text + "."


# ---------------------------------------------------------------------------------------------
# The markdown
# ---------------------------------------------------------------------------------------------


def rule_text(cost: str = "wall_median") -> str:
    """The rule of a summary that compares ``cost``, once, in plain words (what a tie is, how a missed problem
    counts)."""
    timed = cost in TIME_COSTS
    share = f"{100 * INTERVAL:g} %"
    tie_words = (f"two times are **tied** when the {share} bootstrap interval of their ratio includes 1 (each "
                 f"row's timed runs resampled, {BOOTSTRAP_DRAWS} draws); with no timing samples on either side a tie "
                 "cannot be judged and is said so" if timed else "two counts are tied only when equal")
    return (f"**The rule.** Cost: {cost} (" + ("wall_median: median of the timed runs; " if timed else "")
            + "at a target: the least cost to reach it, as in the cost tables; at an rtol: the cost of the ok row "
            "there; a method without that cost on a problem, not reaching the target or not timed, misses the "
            f"problem). Per problem, the fastest is the least cost; {tie_words}. The ranking orders methods first by "
            "how many problems they reach (k of n: a method that misses a problem ranks after every method that "
            "reaches more; a missed problem counts as no ratio, neither a penalty nor a 1), then by the geometric "
            "mean over the problems they reach of (their cost / the least cost on that problem); a shared rank "
            "(=) is a tie with the method that opens it, on the geometric mean of their cost ratio over the "
            "problems both reach. The recommendation is the first-ranked method.")


def _cost_cells(board: Board, cost: Cost | None, unit: tuple[str, float]) -> list[str]:
    cells = []
    for c in board.costs:
        v = cost.costs.get(c, math.nan) if cost is not None else math.nan
        cells.append(fmt(v / unit[1]) if c in TIME_COSTS and math.isfinite(v) else
                     str(round(v)) if math.isfinite(v) else "–")
    return cells


def _cost_titles(board: Board, unit: tuple[str, float]) -> list[str]:
    return [f"{c} [{unit[0]}]" if c in TIME_COSTS else c for c in board.costs]


def _fastest_cell(f: Fastest) -> str:
    if f.method is None:
        return "not reached by any method"
    if f.outcome == TIE:
        return "tie: " + ", ".join(f"`{escape(m)}`" for m in (f.method, *f.tied))
    return f"`{escape(f.method)}`" + (" (tie not judged)" if f.outcome == NOT_JUDGED else "")


def fastest_table(board: Board, unit: tuple[str, float]) -> list[str]:
    """The markdown table of :func:`fastest_per_problem` on ``board``: problem | fastest | costs | runner-up |
    ratio (runner-up / fastest, with its interval)."""
    titles = _cost_titles(board, unit)
    error_title = [f"{escape(board.error)}"] if board.view == RTOL else []
    lines = ["| problem | fastest | " + " | ".join(titles + error_title) + " | runner-up | ratio |",
             "|---|---|" + "---|" * (len(titles) + len(error_title)) + "---|---|"]
    for f in fastest_per_problem(board):
        error = [fmt(f.cost.error) if f.cost is not None else "–"] if board.view == RTOL else []
        runner = f"`{escape(f.runner_up)}`" if f.runner_up else ("none reaches it" if f.outcome == ALONE else "–")
        lines.append(f"| {escape(f.problem)} | {_fastest_cell(f)} | " + " | ".join(_cost_cells(board, f.cost, unit)
                                                                                  + error)
                     + f" | {runner} | {spread_text(f.ratio)} |")
    return lines


def _rank_cell(s: Standing) -> str:
    if not s.reached:
        return "–"
    return f"{s.rank}{'=' if s.shared else ''} ×{spread_text(s.ratio)} ({s.reached}/{s.of})"


def ranking_table(rankings: Sequence[Ranking], *, errors: bool = False) -> list[str]:
    """One markdown table of several rankings: a row per method, a column per board (its target or rtol), each
    cell ``rank ×ratio [interval] (k/n)`` (``1=``: a shared rank); rows ordered by their ranks summed. A method
    with a cost on no problem of any board has no row: a line after the table names it."""
    everyone = sorted({s.method for r in rankings for s in r.standings})
    methods = [m for m in everyone if any(s.method == m and s.reached for r in rankings for s in r.standings)]
    nowhere = [m for m in everyone if m not in methods]
    places = {m: {i: s for i, r in enumerate(rankings) for s in r.standings if s.method == m} for m in methods}
    worst = 1 + max((len(r.standings) for r in rankings), default=0)
    methods.sort(key=lambda m: (sum(places[m][i].rank if i in places[m] and places[m][i].reached else worst
                                    for i in range(len(rankings))), m))
    heads = [escape(r.board.what) for r in rankings]
    lines = ["| method | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for m in methods:
        cells = []
        for i, _ in enumerate(rankings):
            s = places[m].get(i)
            text = _rank_cell(s) if s is not None else "–"
            if errors and s is not None and s.reached and math.isfinite(s.error):
                text += f", err {fmt(s.error, '.2g')}"
            cells.append(text)
        lines.append(f"| `{escape(m)}` | " + " | ".join(cells) + " |")
    if nowhere:
        what = "reach no target" if rankings[0].board.view == TARGET else "have no ok, timed row at any rtol"
        lines += ["", f"These {what} on any problem: " + ", ".join(f"`{escape(m)}`" for m in nowhere) + "."]
    return lines


def _rtol_table(boards: Sequence[Board]) -> list[str]:
    """Per problem, the fastest adaptive method at each rtol, with its error."""
    problems = sorted({p for b in boards for p in b.problems})
    found = {i: {f.problem: f for f in fastest_per_problem(b)} for i, b in enumerate(boards)}
    lines = ["| problem | " + " | ".join(escape(b.what) for b in boards) + " |", "|---|" + "---|" * len(boards)]
    for p in problems:
        cells = []
        for i, _ in enumerate(boards):
            f = found[i].get(p)
            cells.append("–" if f is None or f.method is None else
                         f"{_fastest_cell(f)} ({fmt(f.cost.error, '.2g')})")
        lines.append(f"| {escape(p)} | " + " | ".join(cells) + " |")
    return lines


@dataclass(frozen=True)
class Summary:
    """What :func:`summary_section` shows: the boards and rankings at each target and at each rtol, and the
    fixed-step methods (no rtol: in the target view only)."""

    targets: tuple[Ranking, ...]
    rtols: tuple[Ranking, ...]
    fixed_step: tuple[str, ...]


def summarize(frame: pd.DataFrame, options: ReportOptions = ReportOptions()) -> Summary:
    """The rankings of ``frame`` at each target (:func:`targets_of`) and at each rtol (:func:`rtols_of`); a
    board where no method has a cost is left out (one that only one method reaches is kept: that is an answer)."""
    targets = []
    for target in targets_of(frame, options):
        board = board_at_target(frame, target, options)
        if any(m in board.cells[p] for m in board.methods for p in board.problems):
            targets.append(ranking(board))
    rtols = []
    for rtol in rtols_of(frame):
        board = board_at_rtol(frame, rtol, options)
        if any(m in board.cells[p] for m in board.methods for p in board.problems):
            rtols.append(ranking(board))
    fixed = tuple(sorted(set(frame.loc[numeric(frame, "h").notna(), "method"])))
    return Summary(tuple(targets), tuple(rtols), fixed)


def summary_section(frame: pd.DataFrame, options: ReportOptions = ReportOptions(), *, level: str = "##",
                    title: str = "Summary", rule: bool = True) -> list[str]:
    """The markdown lines of a comparison's summary (see the module docstring): one recommendation sentence per
    target and per rtol (the answer first), the rule they follow, then a table of the fastest per problem at each
    target, one ranking table over the targets, and the same by rtol (``title``: the heading, at ``level``;
    ``rule=False`` leaves the rule out, for a report that states it once above several summaries,
    :func:`rule_text`). ``[]`` when there is nothing to compare (fewer than two methods, or none with a cost at
    any target or rtol). Times in ``options.unit``; every text from the rows passes
    :func:`~gear_harness.markdown.escape` or :func:`~gear_harness.markdown.plain`."""
    if frame.empty or frame["method"].nunique() < 2:
        return []
    found = summarize(frame, options)
    if not found.targets and not found.rtols:
        return []
    unit = options.unit
    sub = level + "#"
    boards = [r.board for r in (*found.targets, *found.rtols)]
    lines = [f"{level} {plain(title)}", "", *(f"- {recommendation(r)}" for r in (*found.targets, *found.rtols)), ""]
    lines += [rule_text(boards[0].cost), ""] if rule else []
    for r in found.targets:
        board = r.board
        lines += [f"{sub} Fastest per problem at {escape(board.what)}", "", *fastest_table(board, unit), ""]
    if found.targets:
        lines += [f"{sub} Ranking by error target", "",
                  "Each cell: rank (`=` shared: a tie), ×geometric-mean cost ratio to the fastest [interval], "
                  "(problems reached / problems compared).", "", *ranking_table(found.targets), ""]
    if found.rtols:
        lines += [f"{sub} By rtol", "",
                  "The fastest adaptive method per problem at each rtol, with its error in brackets (an ok row at "
                  "that rtol, whatever its error), then the ranking at each rtol (cells as above, with the "
                  "geometric mean of the method's errors)."
                  + (" Fixed-step methods (" + ", ".join(f"`{escape(m)}`" for m in found.fixed_step) + ") have no "
                     "rtol: they are in the error-target tables only." if found.fixed_step else ""), "",
                  *_rtol_table([r.board for r in found.rtols]), "", *ranking_table(found.rtols, errors=True), ""]
    return lines

"""Figures of a report: work-precision diagrams (matplotlib, Agg backend, PNG).

A figure is a matplotlib Figure made from stored rows only; :mod:`gear_harness.report` writes it
(atomically) beside the report. Nothing here reads the store or the registry.

The public pieces:

- :func:`work_precision_plot` draws one problem's diagram: an error column on the y axis against one
  panel per cost column, every cell shown (a cell that did not give a plottable error is an edge marker
  with its status), one legend outside the panels.
- the colour and marker of each method, the families a crowded diagram is split by and the diagrams' file
  names are :mod:`gear_harness.styles`'.
- :func:`validate_axes` checks an error column and cost columns before plotting (for the command line);
  :data:`COST_LABELS` and :func:`error_columns` name what may be chosen.

No single row can break a figure: every text that comes from a row (a method's or a problem's name, a
parameter value, a setting, a status) passes :func:`figure_text`, so that matplotlib draws it as written and
never parses it as mathtext (``$x^$`` would raise), and every value on a log axis is clamped to
:data:`PLOT_RANGE`, so that no limit overflows (an error of 1e308 is drawn at the top of what an axis holds;
the report's tables keep the value).
"""

from __future__ import annotations

import contextlib
import json
import math
import textwrap
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .styles import method_style
from .text import one_line

#: the cost columns a panel may plot, with the axis label that names the column and its unit
COST_LABELS = {
    "wall_median": "median wall time per solve [s]",
    "wall_min": "fastest wall time per solve [s]",
    "cpu_median": "median CPU time per solve [s]",
    "wall_accuracy": "wall time of the accuracy run [s]",
    "nfev": "right-hand side evaluations (nfev)",
    "njev": "Jacobian evaluations (njev)",
    "nlu": "LU factorizations (nlu)",
    "nsteps": "accepted steps (nsteps)",
    "nreject": "rejected step attempts (nreject)",
}
#: the error columns every row has (more come from a problem's quantities of interest, see :func:`error_columns`)
ERROR_LABELS = {
    "err_final": "error at t_end (err_final)",
    "err_traj": "trajectory error (err_traj)",
}
#: the suffixes of a quantity of interest's error columns, with how their axis label ends
QOI_ERROR_SUFFIXES = {"_pct_err": "error [%]", "_abs_err": "absolute error"}
#: the default cost axes: time and right-hand side evaluations
DEFAULT_COSTS = ("wall_median", "nfev")

#: how a cell that is not on the error scale is drawn (at the top edge of each panel, in its method's colour)
EDGE_MARKER = "x"
#: the share of a panel's height above the data where the edge markers sit
EDGE_BAND = 0.12
#: at most this many major ticks on a log axis
MAX_LOG_TICKS = 6
LABEL_FONT = 6.5
#: with more curves than this in a panel only the ends of each curve are labelled
MAX_CURVES_LABELLED_INSIDE = 6
#: inches of one panel and of the legend beside the panels
PANEL_WIDTH, LEGEND_WIDTH = 4.6, 2.4
#: characters of the title's font per inch (to wrap the title within the panels)
TITLE_CHARS_PER_INCH = 11
#: the longest parameter text in a title before it is cut with "…"
TITLE_PARAMS_LIMIT = 360
#: the longest other text from a row (a method's name, a status, a setting …) a figure writes, cut with "…"
FIGURE_TEXT_LIMIT = 120
#: the magnitudes a log axis places: a finite positive value beyond is drawn at the bound it passes
PLOT_RANGE = (1e-300, 1e300)
#: the widest limits of a log axis, as powers of ten: 10**±307 are normal floats, so no limit overflows
AXIS_EXPONENT_LIMIT = 307


def figure_text(text: object, limit: int | None = FIGURE_TEXT_LIMIT) -> str:
    """Row text as a figure draws it literally: one line for a reader (:func:`gear_harness.text.one_line`:
    clean, no bidirectional control), cut at ``limit`` characters (None: never) with "…", and each ``$``
    written ``\\$`` (:func:`literal`)."""
    text = one_line(text)
    if limit is not None and len(text) > limit:
        text = text[: limit - 1] + "…"
    return literal(text)


def literal(text: str) -> str:
    """``text`` that matplotlib draws as written: each ``$`` escaped as ``\\$``, so that no pair of dollars
    starts mathtext (matplotlib parses a text as mathtext only when it holds an even number, more than
    none, of unescaped ``$``, and shows ``\\$`` as ``$``)."""
    return text.replace("$", "\\$")


def error_column(frame: pd.DataFrame) -> str:
    """The error a problem's diagrams plot: the trajectory error where there is one, else err_final."""
    if "err_traj" in frame and frame["err_traj"].notna().any():
        return "err_traj"
    return "err_final"


def numeric(frame: pd.DataFrame, column: str) -> pd.Series:
    """``frame[column]`` as floats (NaN where not a number, all NaN when there is no such column)."""
    if column not in frame:
        return pd.Series(np.nan, index=frame.index)
    return pd.to_numeric(frame[column], errors="coerce").astype(float)


def save_png(fig, target: Path) -> None:
    """Save ``fig`` as PNG at ``target``."""
    fig.savefig(target, dpi=110, format="png")  # the format named: a temporary name ends in .tmp


@contextlib.contextmanager
def closing(fig):
    """Close the matplotlib figure ``fig`` on leaving the block (pyplot keeps every open figure)."""
    try:
        yield fig
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def error_columns(columns: Iterable[str]) -> list[str]:
    """The error columns a diagram may plot on its y axis, given a frame's ``columns``: err_final and
    err_traj (always: every row has them, possibly empty), then each ``<qoi>_pct_err`` and
    ``<qoi>_abs_err`` among ``columns`` (sorted)."""
    qoi = sorted(c for c in columns if any(c.endswith(s) and len(c) > len(s) for s in QOI_ERROR_SUFFIXES))
    return [*ERROR_LABELS, *qoi]


def axis_label(column: str) -> str:
    """The axis label of a cost or error column: what it is, with its unit or its column name."""
    if column in COST_LABELS:
        return COST_LABELS[column]
    if column in ERROR_LABELS:
        return ERROR_LABELS[column]
    for suffix, what in QOI_ERROR_SUFFIXES.items():
        if column.endswith(suffix):
            return f"{column[: -len(suffix)]} {what} ({column})"
    return column


def validate_axes(columns: Iterable[str], error: str | None = None,
                  costs: Sequence[str] = DEFAULT_COSTS) -> tuple[str | None, tuple[str, ...]]:
    """Check the axes of a work-precision diagram for a frame with ``columns``; returns ``(error, costs)``
    with ``costs`` a tuple (a single string is one name).

    ``error`` must be None (chosen per frame by :func:`error_column`) or one of :func:`error_columns`
    ``(columns)``; ``costs`` must be one or more distinct names of :data:`COST_LABELS` (a known column
    the frame lacks is plotted as missing everywhere: no point, a note in its panel). Otherwise
    ``ValueError`` naming the bad column and the allowed ones."""
    costs = (costs,) if isinstance(costs, str) else tuple(costs)
    if error is not None:
        allowed = error_columns(columns)
        if error not in allowed:
            raise ValueError(f"error column {error!r} is not allowed here; allowed: {', '.join(allowed)}")
    allowed_costs = ", ".join(COST_LABELS)
    if not costs:
        raise ValueError(f"no cost column given; allowed: {allowed_costs}")
    for cost in costs:
        if cost not in COST_LABELS:
            raise ValueError(f"cost column {cost!r} is not allowed; allowed: {allowed_costs}")
    repeated = sorted({c for c in costs if costs.count(c) > 1})
    if repeated:
        raise ValueError(f"cost column {repeated[0]!r} is given more than once; give each of {allowed_costs} "
                         "at most once")
    return error, costs


def short_number(value: float) -> str:
    """``value`` in at most three significant digits, exponent form without padding: ``1e-6``, ``2.5e-3``."""
    mantissa, exponent = f"{value:.2e}".split("e")
    mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}e{int(exponent)}"


def setting_label(row: pd.Series) -> str:
    """The short label of a row's setting: its rtol (``1e-6``), its step (``h=1e-3``), else its setting text."""
    rtol, h = _float(row.get("rtol")), _float(row.get("h"))
    if math.isfinite(rtol):
        return short_number(rtol)
    if math.isfinite(h):
        return f"h={short_number(h)}"
    return figure_text(row.get("setting"))


def _float(value: object) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def figure_title(frame: pd.DataFrame, problem: str, width: int = 100, group: str | None = None) -> str:
    """The default title: the problem, the ``group`` of methods shown when given (``"gear-pair: work-precision
    of the adaptive implicit methods"``), and, when ``frame`` has one parameter set, its ``key=value`` pairs
    (numbers in 4 significant digits; wrapped at ``width`` characters, and cut with "…" past
    :data:`TITLE_PARAMS_LIMIT`); with several sets, how many. Drawn literally (:func:`figure_text`)."""
    of = f" of {figure_text(group)}" if group else ""
    head = f"{figure_text(problem)}: work-precision{of} (lower left is better)"
    values = frame["params"].dropna().unique() if "params" in frame else []
    if len(values) > 1:
        return f"{head}\n{len(values)} parameter sets"
    if len(values) == 0:
        return head
    try:
        params = json.loads(values[0])
    except (TypeError, ValueError):
        params = None
    if not isinstance(params, dict):
        text = one_line(values[0])
    else:
        text = ", ".join(f"{one_line(k)}={_param_text(v)}" for k, v in sorted(params.items()))
    if not text:
        return head
    if len(text) > TITLE_PARAMS_LIMIT:
        text = text[: TITLE_PARAMS_LIMIT - 1] + "…"
    return head + "\n" + "\n".join(literal(line) for line in textwrap.wrap(text, width))


def _param_text(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return one_line(value if not isinstance(value, (list, dict)) else json.dumps(value))


def _edge_reason(row: pd.Series, error: float) -> str:
    """Why a row is not on the error scale (its status; for an ok row what is wrong with its error)."""
    status = figure_text(row.get("status")) or "no status"
    if status != "ok":
        return status
    if math.isnan(error):
        return "error not measured"
    return "error 0" if error == 0 else f"error {error:g}"


def work_precision_plot(frame: pd.DataFrame, problem: str, *, error: str | None = None,
                        costs: Sequence[str] = DEFAULT_COSTS, title: str | None = None, group: str | None = None):
    """The work-precision diagram of one problem's rows ``frame`` (a matplotlib Figure), or None.

    1. Axes: ``error`` on a shared log y axis (None: :func:`error_column` of ``frame``), one log-log
       panel per column of ``costs``, labelled by :func:`axis_label`; bad choices raise ``ValueError``
       (:func:`validate_axes`).
    2. Points: each ok row with a positive finite error and a positive finite cost, one curve per method
       from the loosest setting to the tightest, in :func:`method_style`; points are labelled with
       :func:`setting_label` (see :func:`_label_points`: the ends of each curve first, and a label that
       would overlap a marker or a label already written is left out).
    3. Rows that are not on the error scale (status not ok, or an error that is NaN, infinite or not
       positive) are never dropped: each is an ``x`` in its method's colour at the top edge of each panel
       where its cost is known, in a grey band above the data, with its status (see :func:`_edge_reason`)
       and setting written beside it; a note in a panel says how many rows
       (and of which methods) it could not place because their cost is missing or not positive.
    4. One legend for all panels, to the right of the last panel (outside every axes): the methods in
       ``frame`` (sorted) and, when there are edge markers, what they mean.
    5. Title: ``title`` when given (as one line of clean text), else :func:`figure_title` (naming ``group``,
       the methods shown, when given: e.g. ``gear_harness.styles.FAMILIES["implicit"]``); centred over the panels.
    6. Log axes: at most about :data:`MAX_LOG_TICKS` labelled major ticks (see :func:`_fix_log_ticks`),
       no label on a minor tick.
    7. Row text is drawn literally (:func:`figure_text`: never mathtext) and values are clamped to
       :data:`PLOT_RANGE` on the axes, whose limits stay within 10**±:data:`AXIS_EXPONENT_LIMIT`.

    None when no row has a point on the error scale in any panel (edge markers alone have no scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    error, costs = validate_axes(frame.columns, error, costs)
    error = error or error_column(frame)
    rows = frame.copy()
    rows["_err"] = numeric(rows, error)
    rows["_order_rtol"] = numeric(rows, "rtol")
    rows["_order_h"] = numeric(rows, "h")
    rows = rows.sort_values(["method", "_order_rtol", "_order_h"], ascending=[True, False, False],
                            na_position="last", kind="stable")
    on_scale = (rows["status"].astype(object) == "ok") & np.isfinite(rows["_err"]) & (rows["_err"] > 0)
    rows["_err"] = _clamped(rows["_err"])
    costs_of = {cost: _clamped(numeric(rows, cost)) for cost in costs}
    placeable = [on_scale & np.isfinite(c) & (c > 0) for c in costs_of.values()]
    if not any(p.any() for p in placeable):
        return None

    fig, axes = plt.subplots(1, len(costs), figsize=(PANEL_WIDTH * len(costs) + LEGEND_WIDTH, 5.2),
                             sharey=True, squeeze=False, layout="constrained")
    axes = list(axes[0])
    errors = rows.loc[on_scale, "_err"]
    has_edge = any(not _edge_rows(rows, on_scale, c).empty for c in costs_of.values())
    y_low, y_high = _error_limits(errors.to_numpy(), has_edge)
    methods = sorted(rows["method"].astype(str).unique())
    for ax, cost in zip(axes, costs):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(y_low, y_high)
        ax.set_xlabel(axis_label(cost))
        ax.grid(True, which="major", alpha=0.35)
        ax.grid(True, which="minor", alpha=0.12)
        limits = _cost_limits(costs_of[cost])
        if limits is not None:  # before the curves: autoscaling data near 1e300 would overflow its margins
            ax.set_xlim(*limits)
            _fix_log_ticks(ax.xaxis, *limits)  # before the first draw: matplotlib's own ticks may overflow
        _draw_curves(ax, rows, on_scale, costs_of[cost])
        _draw_edge_markers(ax, rows, on_scale, costs_of[cost])
        _fix_log_ticks(ax.yaxis, y_low, y_high)
    axes[0].set_ylabel(axis_label(error))
    handles = [Line2D([], [], linestyle="-", label=figure_text(m), **method_style(m)) for m in methods]
    if has_edge:
        handles.append(Line2D([], [], linestyle="none", marker=EDGE_MARKER, color="black",
                              label="not ok / no error (top edge,\nstatus beside it)"))
    fig.legend(handles=handles, loc="outside right upper", fontsize=8, frameon=False,
               ncols=1 if len(handles) <= 22 else 2)
    title_width = int(TITLE_CHARS_PER_INCH * (PANEL_WIDTH * len(costs) - 0.6))
    heading = fig.suptitle(figure_text(title, limit=None) if title is not None
                           else figure_title(frame, problem, title_width, group), fontsize=10)
    edge_top = math.log10(y_high) - EDGE_BAND * (math.log10(y_high) - math.log10(y_low))
    fig.draw_without_rendering()  # the layout and the limits fixed before labels are measured
    heading.set_x((axes[0].get_position().x0 + axes[-1].get_position().x1) / 2)  # over the panels
    for ax in axes:
        ax.set_xlim(*ax.get_xlim())  # no more autoscaling: the labels are placed in these limits
        _fix_log_ticks(ax.xaxis, *ax.get_xlim())
        _fix_log_ticks(ax.yaxis, y_low, y_high)
        if has_edge:
            ax.axhspan(10**edge_top, y_high, color="0.92", zorder=0, linewidth=0)
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    for ax, cost in zip(axes, costs):
        placed = _marker_boxes(ax, renderer)
        _label_edge_rows(ax, rows, on_scale, costs_of[cost], renderer, placed)
        _label_points(ax, rows, on_scale, costs_of[cost], renderer, placed)
        _note_unplaced(ax, rows, costs_of[cost], cost)
    return fig


def _clamped(values: pd.Series) -> pd.Series:
    """``values`` with each finite positive value clamped to :data:`PLOT_RANGE` (the others as they are)."""
    plotted = np.isfinite(values) & (values > 0)
    return values.where(~plotted, values.clip(*PLOT_RANGE))


def _log_limits(low: float, high: float) -> tuple[float, float]:
    """``10**low, 10**high`` with both exponents within ±:data:`AXIS_EXPONENT_LIMIT` (never an overflow)."""
    bound = AXIS_EXPONENT_LIMIT
    return 10.0 ** min(max(low, -bound), bound), 10.0 ** min(max(high, -bound), bound)


def _cost_limits(cost: pd.Series) -> tuple[float, float] | None:
    """x limits holding every positive cost of the panel (points and edge markers alike) with a margin,
    at least one decade wide (a single point or a narrow curve is centred); None when there is no cost."""
    values = cost[np.isfinite(cost) & (cost > 0)].to_numpy(float)
    if values.size == 0:
        return None
    low, high = math.log10(values.min()), math.log10(values.max())
    margin = max(0.06 * (high - low), 0.1)
    low, high = low - margin, high + margin
    if high - low < 1.0:
        middle = (low + high) / 2
        low, high = middle - 0.5, middle + 0.5
    return _log_limits(low, high)


def _error_limits(errors: np.ndarray, edge_band: bool) -> tuple[float, float]:
    """The y limits: the errors (within :data:`PLOT_RANGE`) with a margin below and above, and (``edge_band``)
    a band on top for the edge markers, :data:`EDGE_BAND` of the height; within 10**±:data:`AXIS_EXPONENT_LIMIT`
    (the band is narrower where the errors reach so far)."""
    low, high = math.log10(errors.min()), math.log10(errors.max())
    margin = max(0.08 * (high - low), 0.25)
    low, high = low - margin, high + margin
    top = high + EDGE_BAND / (1 - EDGE_BAND) * (high - low) if edge_band else high
    return _log_limits(low, top)


def _draw_curves(ax, rows: pd.DataFrame, on_scale: pd.Series, cost: pd.Series) -> None:
    """One curve per method through its rows that have an error and a cost (loosest setting first)."""
    shown = on_scale & np.isfinite(cost) & (cost > 0)
    for method, group in rows[shown].groupby("method", sort=True):
        style = method_style(str(method))
        ax.plot(cost[group.index], group["_err"], linestyle="-" if len(group) > 1 else "none",
                markersize=5.5, linewidth=1.3, gid=f"curve:{method}", **style)


def _fix_log_ticks(axis, low: float, high: float) -> None:
    """At most :data:`MAX_LOG_TICKS` major ticks labelled as powers of ten, none on minor ticks; a span
    with fewer than two powers of ten gets ticks at 1, 2 and 5 per decade instead (labelled ``2×10³``)."""
    from matplotlib import ticker

    decades = math.floor(math.log10(high)) - math.ceil(math.log10(low)) + 1
    if decades >= 2:
        axis.set_major_locator(_finite_log_locator(numticks=MAX_LOG_TICKS))
        axis.set_major_formatter(ticker.LogFormatterSciNotation(labelOnlyBase=True))
    else:
        axis.set_major_locator(_finite_log_locator(subs=(1.0, 2.0, 5.0), numticks=MAX_LOG_TICKS))
        axis.set_major_formatter(ticker.FuncFormatter(_sub_decade_label))
    axis.set_minor_locator(_finite_log_locator(subs=tuple(range(2, 10)), numticks=12))
    axis.set_minor_formatter(ticker.NullFormatter())


def _finite_log_locator(**options):
    """A base-10 ``LogLocator(**options)`` whose ticks are all finite: matplotlib's puts a tick one stride
    beyond each limit, which near 1e308 is inf and breaks the tick formatter (``OverflowError``)."""
    from matplotlib import ticker

    class FiniteLogLocator(ticker.LogLocator):
        def tick_values(self, vmin, vmax):
            with np.errstate(over="ignore"):
                ticks = np.asarray(super().tick_values(vmin, vmax), dtype=float)
            return ticks[np.isfinite(ticks)]

    return FiniteLogLocator(base=10, **options)


def _sub_decade_label(value: float, _pos=None) -> str:
    if value <= 0:
        return ""
    exponent = math.floor(math.log10(value) + 1e-9)
    mantissa = round(value / 10**exponent, 3)
    power = f"10^{{{exponent}}}"
    return f"${power}$" if mantissa == 1 else f"${mantissa:g}\\times{power}$"


def _marker_boxes(ax, renderer) -> list:
    """The display boxes of the markers drawn in ``ax`` (curves and edge markers): labels avoid them."""
    from matplotlib.transforms import Bbox

    boxes = []
    for line in ax.get_lines():
        radius = line.get_markersize() / 2 * renderer.points_to_pixels(1.0)
        for x, y in line.get_transform().transform(line.get_xydata()):
            boxes.append(Bbox.from_extents(x - radius, y - radius, x + radius, y + radius))
    return boxes


def _overlaps(box, placed: list) -> bool:
    return any(box.overlaps(other) for other in placed)


def _place_text(ax, x: float, y: float, text: str, offsets, renderer, placed: list, transform=None,
                force: bool = False, **kwargs):
    """Write ``text`` near ``(x, y)`` at the first of ``offsets`` (points, alignment) where it stays inside
    the axes and overlaps no box in ``placed`` (its box is added); where none does, at the first offset
    with ``force``, else not at all. Returns the annotation or None."""
    inside = ax.get_window_extent(renderer)

    def write(dx, dy, ha, va):
        label = ax.annotate(text, (x, y), xycoords=transform or "data", xytext=(dx, dy),
                            textcoords="offset points", ha=ha, va=va, fontsize=LABEL_FONT,
                            annotation_clip=False, **kwargs)
        label.set_in_layout(False)  # the layout is fixed: labels must not move the panels
        return label, label.get_window_extent(renderer)

    for offset in offsets:
        label, box = write(*offset)
        if (box.x0 >= inside.x0 and box.x1 <= inside.x1 and box.y0 >= inside.y0 and box.y1 <= inside.y1
                and not _overlaps(box, placed)):
            placed.append(box)
            return label
        label.remove()
    if not force:
        return None
    label, box = write(*offsets[0])
    placed.append(box)
    return label


#: where a setting label may go, tried in order: (dx, dy) in points and the alignment
POINT_OFFSETS = ((4, 3, "left", "bottom"), (-4, -3, "right", "top"), (4, -3, "left", "top"),
                 (-4, 3, "right", "bottom"))
#: where a status label may go beside its edge marker: right of it, left of it, then lower rows
EDGE_OFFSETS = tuple((dx, dy, ha, "center") for dy in (0, -8, -16, -24, -32)
                     for dx, ha in ((5, "left"), (-5, "right")))


def _edge_rows(rows: pd.DataFrame, on_scale: pd.Series, cost: pd.Series) -> pd.DataFrame:
    """The rows that are not on the error scale but have a positive cost in this panel."""
    return rows[~on_scale & np.isfinite(cost) & (cost > 0)]


def _edge_transform(ax):
    """x in data, y in axes coordinates: a point at the top edge whatever the error limits."""
    from matplotlib.transforms import blended_transform_factory

    return blended_transform_factory(ax.transData, ax.transAxes)


def _draw_edge_markers(ax, rows: pd.DataFrame, on_scale: pd.Series, cost: pd.Series) -> None:
    """An ``x`` in the method's colour at the top edge, at its cost, for each row not on the error scale."""
    for index, row in _edge_rows(rows, on_scale, cost).iterrows():
        (line,) = ax.plot([cost[index]], [1 - EDGE_BAND / 2], transform=_edge_transform(ax), linestyle="none",
                          marker=EDGE_MARKER, color=method_style(str(row["method"]))["color"], markersize=7,
                          markeredgewidth=1.6, clip_on=False, gid=f"edge:{row['method']}")
        line.set_in_layout(False)  # unclipped: it must not take part in the layout (see _cost_limits)


def _label_edge_rows(ax, rows: pd.DataFrame, on_scale: pd.Series, cost: pd.Series, renderer,
                     placed: list) -> None:
    """Beside each edge marker its status (or what is wrong with its error) and its setting."""
    for index, row in _edge_rows(rows, on_scale, cost).iterrows():
        reason, setting = _edge_reason(row, row["_err"]), setting_label(row)
        _place_text(ax, cost[index], 1 - EDGE_BAND / 2, f"{reason} ({setting})" if setting else reason,
                    EDGE_OFFSETS, renderer, placed, transform=_edge_transform(ax), force=True,
                    color=method_style(str(row["method"]))["color"], gid=f"status:{row['method']}")


def _label_points(ax, rows: pd.DataFrame, on_scale: pd.Series, cost: pd.Series, renderer, placed: list) -> None:
    """Each point's setting beside it: the ends of every curve first, then (with at most
    :data:`MAX_CURVES_LABELLED_INSIDE` curves) the points between, each only where it overlaps no marker
    or label already written."""
    shown = rows[on_scale & np.isfinite(cost) & (cost > 0)]
    ends, middles = [], []
    groups = shown.groupby("method", sort=True)
    for _, group in groups:
        indices = list(group.index)
        ends += [indices[0]] + ([indices[-1]] if len(indices) > 1 else [])
        middles += indices[1:-1]
    for index in ends + (middles if len(groups) <= MAX_CURVES_LABELLED_INSIDE else []):
        row = shown.loc[index]
        color = method_style(str(row["method"]))["color"]
        _place_text(ax, cost[index], row["_err"], setting_label(row), POINT_OFFSETS, renderer, placed,
                    color=color, gid=f"setting:{row['method']}")


def _note_unplaced(ax, rows: pd.DataFrame, cost: pd.Series, column: str) -> None:
    """A note in the panel naming how many rows (of which methods) have no positive ``column`` to place."""
    missing = rows[~(np.isfinite(cost) & (cost > 0))]
    if missing.empty:
        return
    methods = ", ".join(sorted({one_line(m) for m in missing["method"]}))
    if len(methods) > 80:
        methods = methods[:79] + "…"
    plural = "s" if len(missing) != 1 else ""
    text = literal(f"not shown, no {column}: {len(missing)} row{plural} ({methods})")
    note = ax.text(0.01, 0.01, text, transform=ax.transAxes, fontsize=LABEL_FONT, ha="left", va="bottom",
                   color="0.3", gid="note:unplaced", wrap=True)
    note.set_in_layout(False)

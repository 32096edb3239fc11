"""The markdown sections of a report, each made from rows alone: the summary table, the cost to reach each
error target, the observed order of the fixed-step methods, the rows not timed and those whose errors were not
measured, the glossary of the columns, the headline and the provenance footer.

:func:`gear_harness.report.write_report` puts them together, one problem and parameter set at a time; a study's
report (:mod:`gear_harness.studies.paper`) uses them too. :class:`ReportOptions` says how a report shows its rows
(error column, cost columns, error targets, time unit). Every text from the store passes
:func:`gear_harness.markdown.escape` or :func:`~gear_harness.markdown.plain`; nothing here reads the store
(:func:`provenance_section` reads the runs' provenance through the store it is given) or writes a file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .figures import numeric, short_number
from .markdown import cell, escape, plain
from .store import Store
from .tables import (
    DEFAULT_COSTS,
    TIME_UNITS,
    cost_to_accuracy,
    default_targets,
    has_repeats,
    observed_orders,
)


@dataclass(frozen=True)
class ReportOptions:
    """How a report shows its rows: the ``error`` column (None: each problem's default), the ``cost``
    columns (the first ranks the cost-to-accuracy table), the error ``targets`` (None: each problem's
    default ones) and the time ``unit`` (name, seconds per unit)."""

    error: str | None = None
    cost: tuple[str, ...] = DEFAULT_COSTS
    targets: tuple[float, ...] | None = None
    unit: tuple[str, float] = TIME_UNITS[1]


SUMMARY_COLUMNS = (
    ("method", "method", None),
    ("setting", "setting", None),
    ("status", "status", None),
    ("scd", "scd", "f"),
    ("err_final", "err_final", "e"),
    ("err_traj", "err_traj", "e"),
    ("≤ ref. error", "at_ref", None),
    ("atol used", "atol_used", "g"),
    ("nfev", "nfev", None),
    ("njev", "njev", None),
    ("nlu", "nlu", None),
    ("nsteps", "nsteps", None),
    ("nreject", "nreject", None),
    ("wall_median [{unit}]", "wall_median_unit", "g"),
    ("IQR [{unit}]", "wall_iqr_unit", "g"),
    ("repeats", "repeats", None),
)


#: the error columns that need the reference: "n/a" in the summary of a row whose errors were not measured
REFERENCE_ERROR_COLUMNS = ("scd", "err_final", "err_traj")
#: the status shown for a row that solved but whose errors against the reference were not measured
UNMEASURED_STATUS = "ok, errors not measured"
#: the status shown for a cell whose accuracy run solved but whose timing runs did not
UNTIMED_STATUS = "ok, not timed"


def not_timed(frame: pd.DataFrame) -> pd.Series:
    """Per row, why it has no wall time although it solved (its ``timing_message``: a timing run, which has
    no output grid, failed or stopped), or ``""``."""
    if "timing_message" not in frame:
        return pd.Series("", index=frame.index)
    solved = frame["status"].astype(object) == "ok"
    missing = numeric(frame, "wall_median").isna()
    messages = frame["timing_message"].astype(object)
    has = messages.map(lambda m: isinstance(m, str) and m != "")
    return messages.where(solved & missing & has, "").map(lambda m: m if isinstance(m, str) else "")


def errors_not_measured(frame: pd.DataFrame) -> pd.Series:
    """For each row, why its errors against the reference were not measured although it solved, or ``""``.

    A row counts when its status is ok and either its ``reference_status`` is set to something other
    than ``"ok"`` (the reference could not be computed: the reason is ``reference_message``) or it has a
    ``metrics_message`` (the reference was there but the metrics raised, e.g. a wrong-shaped reference).
    A row that did not solve gets ``""``: its own status and message say what happened."""
    return pd.Series([_unmeasured_reason(row) for _, row in frame.iterrows()], index=frame.index, dtype=object)


def _unmeasured_reason(row: pd.Series) -> str:
    if row.get("status") != "ok":
        return ""
    status = stored_text(row, "reference_status")
    if status and status != "ok":
        message = stored_text(row, "reference_message")
        return f"reference {status}" + (f": {message}" if message else "")
    return stored_text(row, "metrics_message") or ""


def summary_table(frame: pd.DataFrame, unit: tuple[str, float] = TIME_UNITS[1]) -> str:
    """The summary table of one problem as markdown (``DataFrame.to_markdown``), times in ``unit`` (its name
    and seconds per unit; see :func:`gear_harness.tables.time_unit`). A row whose errors were not measured
    (:func:`errors_not_measured`) has the status "ok, errors not measured" and "n/a" in the error columns
    that need the reference. The IQR column is there only when some row was timed more than once, and is
    empty in a row timed once."""
    frame = frame.copy()
    untimed = not_timed(frame) != ""
    unmeasured = errors_not_measured(frame) != ""
    if untimed.any():
        frame["status"] = frame["status"].where(~untimed, UNTIMED_STATUS)
    if unmeasured.any():
        frame["status"] = frame["status"].where(~unmeasured, UNMEASURED_STATUS)
        for column in REFERENCE_ERROR_COLUMNS:
            values = frame[column].astype(object) if column in frame else pd.Series(None, index=frame.index)
            frame[column] = values.where(~unmeasured, "n/a")
    unit_name, seconds = unit
    frame["wall_median_unit"] = numeric(frame, "wall_median") / seconds
    # the IQR of a single timing run is 0 by construction, not a spread: left empty
    frame["wall_iqr_unit"] = (numeric(frame, "wall_iqr") / seconds).where(numeric(frame, "repeats") > 1)
    # a computed or published reference has an error of its own: an error below it is not "exact"
    flags = frame["at_reference_accuracy"] if "at_reference_accuracy" in frame else [None] * len(frame)
    frame["at_ref"] = ["yes" if isinstance(v, (bool, np.bool_)) and v else "" for v in flags]
    columns = [c for c in SUMMARY_COLUMNS if (c[1] != "at_ref" or (frame["at_ref"] == "yes").any())
               and (c[1] != "wall_iqr_unit" or has_repeats(frame))]
    qois = sorted(c[: -len("_pct_err")] for c in frame.columns if c.endswith("_pct_err") and frame[c].notna().any())
    at = next(i for i, c in enumerate(columns) if c[1] == "err_traj") + 1
    for q in qois:
        columns.insert(at, (f"{escape(q)} error [%]", f"{q}_pct_err", "e"))
        columns.insert(at, (escape(q), f"{q}_value", "full"))
    table = {}
    for title, column, kind in columns:
        title = title.format(unit=unit_name)
        values = frame[column] if column in frame else pd.Series([None] * len(frame), index=frame.index)
        if kind == "full":
            table[title] = [f"{v:.13f}" if isinstance(v, float) and math.isfinite(v) else "" for v in values]
        elif column == "atol_used":
            table[title] = [_atol_text(v) for v in values]
        elif kind is None and column in ("nfev", "njev", "nlu", "nsteps", "nreject", "repeats"):
            table[title] = [cell(int(v)) if isinstance(v, (int, float)) and math.isfinite(v) else "" for v in values]
        else:
            table[title] = [cell(v, kind or "g") for v in values]
    return pd.DataFrame(table).to_markdown(index=False, disable_numparse=True)


def _atol_text(value: object) -> str:
    """The stored ``atol_used`` (JSON: a number, or one per component) as a short cell: the number, or
    "lo…hi (n comp.)" when the components differ; ``""`` when there is none (a fixed-step row)."""
    if not isinstance(value, str):
        return ""
    try:
        atol = np.asarray(json.loads(value), dtype=float).ravel()
    except (ValueError, TypeError):
        return escape(value)
    if atol.size == 0:
        return ""
    if np.all(atol == atol[0]):
        return f"{atol[0]:.3g}"
    return f"{atol.min():.3g}…{atol.max():.3g} ({atol.size} comp.)"


def stored_text(row: pd.Series, column: str) -> str | None:
    """``row[column]`` when it is text, else None (a missing column, None or NaN)."""
    value = row.get(column)
    return value if isinstance(value, str) else None


def headline(frame: pd.DataFrame) -> str:
    """How many cells the report shows, how many solved (and of those, how many without measured errors)."""
    ok = int((frame["status"] == "ok").sum())
    unmeasured = int((errors_not_measured(frame) != "").sum())
    counts = f"{ok} ok" if not unmeasured else (
        f"{ok - unmeasured} ok, {unmeasured} ok but errors not measured (see \"Errors not measured\")")
    return (f"{len(frame)} cells: {counts}, {len(frame) - ok} not ok. Errors: see `harness/metrics.py` for the "
            "definitions (err_final and scd as in the IVP Test Set; err_traj on 101 equally spaced times).")


def glossary_section(options: ReportOptions) -> list[str]:
    """The section that explains, once, every column of the report's tables."""
    unit = options.unit[0]
    entries = (
        ("setting", "the point of the method's axis: rtol (and atol when given) of an adaptive method, the step h "
                    "of a fixed-step one"),
        ("atol used", "the absolute tolerance the method was given: the run's --atol, or the problem's suggestion "
                      "for that rtol (lo…hi when it differs per component)"),
        ("status", f"ok, or why the cell did not solve (failed, timeout, …); \"{UNMEASURED_STATUS}\" when it solved "
                   "but the reference or the metrics could not be computed (the error columns then say n/a; "
                   "\"Errors not measured\" gives the reason); \"" + UNTIMED_STATUS + "\" when the accuracy run "
                   "solved but a timing run did not (\"Not timed\" gives its message)"),
        ("scd", "significant correct digits, −log10(err_final)"),
        ("err_final", "max-norm relative error at the end of the span (components with |ref| < 1e-200 skipped)"),
        ("err_traj", "the largest error on 101 equally spaced times, relative per component to its largest |ref|"),
        ("≤ ref. error", "yes when err_final is at or below the reference's own error: the error is then not "
                         "measured more finely than the reference allows"),
        ("<qoi>, <qoi> error [%]", "a quantity of interest (e.g. the pendulum's peak angle) and its error in "
                                   "percent of the exact value; <qoi>_abs_err is its absolute error"),
        ("nfev, njev, nlu", "right-hand side evaluations (counted by the harness), Jacobian evaluations, LU "
                            "factorizations; empty where the backend does not report one"),
        ("nsteps, nreject", "accepted and rejected steps"),
        (f"wall_median [{unit}]", "median wall time of one solve over the timing runs, after one warm-up; the "
                                  "runs of a study are taken in rounds, each round timing every cell once before "
                                  "the next begins, so that a change of load falls on all cells alike, with the "
                                  "BLAS/OpenMP pools at one thread"),
        (f"IQR [{unit}]", "interquartile range of those wall times (shown only when some cell was timed more "
                          "than once)"),
        ("repeats", "the number of timing runs, over all rounds (the rows keep every wall time in wall_samples)"),
        ("cost to reach", "the least cost at which a method's work-precision curve reaches an error target: "
                          "interpolated linearly in log10(cost) against log10(error) between the two neighbouring "
                          "settings whose errors lie on both sides of the target, or a measured setting already at "
                          "or below it (the least of these); never extrapolated (\"not reached\"); ranked by the "
                          f"first cost ({options.cost[0]})"),
        ("observed order", "least-squares slope of log10(error) against log10(h) of a fixed-step method, from the "
                           "largest h down to the last step before the error stops decreasing (later steps, on the "
                           "round-off floor, and cells not ok are left out); nominal: the method's stated order"),
    )
    error = options.error or "err_traj where the problem has it, else err_final"
    return (["## Columns", "", f"Error column of the diagrams and of the cost and order tables: {plain(error)}; "
             f"cost columns: {', '.join(options.cost)}.", ""]
            + [f"- **{name}**: {text}" for name, text in entries] + [""])


def cost_section(sub: pd.DataFrame, error: str, options: ReportOptions, level: str) -> list[str]:
    """The cost-to-accuracy table of one parameter set (nothing when it has no error to reach)."""
    targets = options.targets or default_targets(sub, error)
    costs = [c for c in options.cost if numeric(sub, c).notna().any()]
    if not targets or not costs:
        return []
    table = cost_to_accuracy(sub, error, costs, targets)
    untimed = set(sub.loc[not_timed(sub) != "", "method"])  # methods with a row in "Not timed"
    unit_name, seconds = options.unit
    titles = [f"{c} [{unit_name}]" if c == "wall_median" else c for c in costs]
    lines = [f"{level}# Cost to reach an error target", "",
             f"The least {', '.join(costs)} at which each method reaches {escape(error)} ≤ target, interpolated "
             f"log-log between neighbouring settings (see \"Columns\"), ranked by {costs[0]}"
             + (" (default targets: 1e-3, 1e-6, 1e-9 inside the measured errors)" if not options.targets else "")
             + ".", "",
             "| target | rank | method | " + " | ".join(titles) + f" | how ({costs[0]}) |",
             "|---|---|---|" + "---|" * len(costs) + "---|"]
    for r in table.itertuples(index=False):
        values = r._asdict()
        cells = []
        for c in costs:
            v = values[c]
            if math.isnan(v):
                cells.append(_missing_cost_cell(c, r.unknown, r.unrecorded, r.method in untimed))
            else:  # a count interpolated is still a count: shown whole
                cells.append(cell(v / seconds, "g") if c == "wall_median" else str(round(v)))
        rank = "" if r.rank is None or (isinstance(r.rank, float) and math.isnan(r.rank)) else str(int(r.rank))
        lines.append(f"| {short_number(r.target)} | {rank} | {escape(r.method)} | " + " | ".join(cells) +
                     f" | {escape(r.how)} |")
    return lines + [""]


def _missing_cost_cell(cost: str, unknown: list[str], unrecorded: list[str], in_not_timed: bool) -> str:
    """The cell of a cost a method has no value of: "n/a (no nfev)" when it records none at all; "untimed"
    (pointing at "Not timed" when a row of it is there) or "n/a (no nfev where reached)" when it reaches the
    target only at settings without that cost (the "how" column names them); else "not reached"."""
    if cost in unknown:
        return f"n/a (no {cost})"
    if cost in unrecorded:
        if cost == "wall_median":
            return 'untimed (see "Not timed")' if in_not_timed else "untimed"
        return f"n/a (no {cost} where reached)"
    return "not reached"


def _nominal_order(method: str) -> str:
    """The order a method states (its ``order`` trait, or "≤ max_order"), from the registry; "" when not
    known (a method not registered here, or no order stated)."""
    from .registry import get_method

    try:
        capabilities = get_method(method).capabilities
        order, max_order = getattr(capabilities, "order", None), getattr(capabilities, "max_order", None)
    except Exception:  # noqa: BLE001 - an unregistered, unavailable or broken method: no stated order
        return ""
    if isinstance(order, int) and order > 0:
        return str(order)
    return f"≤ {max_order}" if isinstance(max_order, int) and max_order > 0 else ""


def order_section(sub: pd.DataFrame, error: str, level: str) -> list[str]:
    """The observed-order table of the fixed-step methods of one parameter set (nothing when none)."""
    orders = observed_orders(sub, error)
    if not orders:
        return []
    lines = [f"{level}# Observed convergence order (fixed-step methods)", "",
             f"Slope of log10({escape(error)}) against log10(h), least squares; the fit runs from the largest h "
             "down to the last step before the error stops decreasing (see \"Columns\").", "",
             "| method | observed order | nominal order | fitted h from | to | points | left out |",
             "|---|---|---|---|---|---|---|"]
    for method, o in orders.items():
        slope = f"{o.order:.2f}" if math.isfinite(o.order) else "n/a (fewer than 2 points)"
        lines.append(f"| {escape(method)} | {slope} | {escape(_nominal_order(method))} | {cell(o.h_from)} | "
                     f"{cell(o.h_to)} | {o.points} | {o.left_out} |")
    return lines + [""]


def untimed_section(sub: pd.DataFrame, level: str) -> list[str]:
    """The table of the rows that solved in the accuracy run but have no wall time, with the timing run's
    message (nothing when none). Their costs other than time (nfev, nsteps …) are the accuracy run's."""
    reasons = not_timed(sub)
    rows = sub[reasons != ""]
    if rows.empty:
        return []
    parts = [f"{level}# Not timed", "",
             "These cells solved in the accuracy run (with the output grid), but a timing run (without it) did "
             "not finish, so they have no wall time; they are left out of the time axis and of the time ranking:",
             "", "| method | setting | timing run |", "|---|---|---|"]
    for index, row in rows.iterrows():
        parts.append(f"| {escape(row['method'])} | {escape(row['setting'])} | {escape(reasons[index])} |")
    return parts + [""]


def unmeasured_section(sub: pd.DataFrame, level: str) -> list[str]:
    """The table of the rows that solved but whose errors were not measured, with why (nothing when none)."""
    reasons = errors_not_measured(sub)
    rows = sub[reasons != ""]
    if rows.empty:
        return []
    parts = [f"{level}# Errors not measured", "",
             "These cells solved, but their errors against the reference could not be measured:", "",
             "| method | setting | reason |", "|---|---|---|"]
    for index, row in rows.iterrows():
        parts.append(f"| {escape(row['method'])} | {escape(row['setting'])} | {escape(reasons[index])} |")
    return parts + [""]


#: the row columns naming the distribution (name and version) a method or problem was registered from
DISTRIBUTION_COLUMNS = (("method_distribution", "method"), ("problem_distribution", "problem"))
#: what the distribution table says for entries registered at run time (or rows from before it was recorded)
NO_DISTRIBUTION = "none recorded (registered at run time)"


def distribution_table(frame: pd.DataFrame) -> list[str]:
    """The lines of a table of the distributions (``"name version"`` as the rows record them) whose
    methods and problems the rows used, naming those methods and problems ("methods a, b; problems c");
    entries without one are listed as registered at run time. ``[]`` when the rows have neither
    distribution column."""
    used: dict[str | None, tuple[set, set]] = {}
    for i, (column, entry) in enumerate(DISTRIBUTION_COLUMNS):
        if column in frame:
            for dist, name in zip(frame[column], frame[entry]):
                key = dist if isinstance(dist, str) and dist else None
                used.setdefault(key, (set(), set()))[i].add(str(name))
    if not used:
        return []
    lines = ["", "The distributions that registered the methods and problems of these rows:", "",
             "| distribution | used for |", "|---|---|"]
    for dist in sorted(used, key=lambda d: (d is None, d or "")):
        uses = "; ".join(f"{kind} {', '.join(sorted(names))}" for kind, names in zip(("methods", "problems"),
                                                                                   used[dist]) if names)
        lines.append(f"| {escape(dist) if dist else NO_DISTRIBUTION} | {escape(uses, limit=None)} |")
    return lines


def lock_text(lock: dict | None) -> str | None:
    """A run's lock (:func:`gear_harness.provenance.lock_state`) as the report prints it: the first 12 hex digits
    of the main lock file's sha256, and how many of its pins the environment did not hold; None when the run
    recorded none (older rows, or an install away from the checkout)."""
    if not lock or not lock.get("files"):
        return None
    digest = lock["files"].get("requirements/lock.txt") or next(iter(lock["files"].values()))
    differs = lock.get("differs") or []
    return digest[:12] + (f" ({len(differs)} pin{'s' if len(differs) != 1 else ''} differ)" if differs else "")


def _finite(values: pd.Series) -> pd.Series:
    """The finite numbers of ``values`` (text that is no number, lists, inf and NaN left out)."""
    numbers = pd.to_numeric(values.map(lambda v: v if isinstance(v, (int, float, str)) else None), errors="coerce")
    return numbers[np.isfinite(numbers.astype(float))]


def _timing_conditions(frame: pd.DataFrame) -> str:
    """How the rows of ``frame`` were timed, as a clause of the footer: their rounds and BLAS threads (empty for
    rows from before these columns)."""
    parts = []
    if "rounds" in frame:
        rounds = sorted({int(r) for r in _finite(frame["rounds"])})
        if rounds and rounds != [1]:
            parts.append(f"taken in {'/'.join(map(str, rounds))} interleaved rounds (each round times every cell "
                         "once)")
    if "blas_threads" in frame:
        threads = sorted({int(t) for t in _finite(frame["blas_threads"])})
        if threads:
            parts.append(f"BLAS/OpenMP pools at {'/'.join(map(str, threads))} thread{'s' if threads != [1] else ''}")
    return "".join(f", {p}" for p in parts)


def kernel_text(kernel: str | None) -> str | None:
    """The provenance's ``gear_kernel`` for a table cell: ``compiled`` with the first 12 digits of its source's
    sha256, or ``python`` with the reason; None for runs recorded before it was (older stores)."""
    if not kernel:
        return None
    kind, _, rest = kernel.partition(" ")
    return f"compiled {rest[:12]}" if kind == "compiled" else kernel


def provenance_section(frame: pd.DataFrame, store: Store) -> str:
    """The "Provenance" section closing a report, as one text: per run of ``frame``'s rows the harness, commit,
    library versions, the Gear kernel, CPU and lock (read from ``store``), the distributions that registered the
    methods and problems used, how the rows were timed, and a warning when they come from several hosts."""
    prov = store.provenance()
    runs = sorted({int(r) for r in frame["run_id"].dropna()})
    lines = ["## Provenance", "", "| run | started rows | harness | git commit | Python | NumPy | SciPy | "
             "scikits.odes | SUNDIALS | Gear kernel | CPU | lock |", "|" + "---|" * 12]
    for rid in runs:
        p = prov.get(rid, {})
        n = int((frame["run_id"] == rid).sum())
        cells = [p.get(k) for k in ("harness_version", "git_commit", "python", "numpy", "scipy", "scikits_odes",
                                    "sundials")] + [kernel_text(p.get("gear_kernel")), p.get("cpu")]
        lines.append(f"| {rid} | {n} | " + " | ".join(escape(c) for c in [*cells, lock_text(p.get("lock"))]) + " |")
    lines += distribution_table(frame)
    lines += ["", "Timings: wall time by `time.perf_counter`, median of the repeats after one warm-up, "
              "garbage collector off while timed" + _timing_conditions(frame) + "; errors from a separate accuracy "
              "run."]
    hosts = frame["host"].dropna().value_counts() if "host" in frame else pd.Series(dtype=int)
    if len(hosts) > 1:  # rows run on several machines (a Dask cluster): their times are not comparable
        listed = ", ".join(f"{escape(host)} ({count} row{'s' if count != 1 else ''})"
                           for host, count in sorted(hosts.items(), key=lambda item: str(item[0])))
        lines += ["", f"**Timings from {len(hosts)} hosts**: {listed}; compare times within one host."]
    return "\n".join(lines)


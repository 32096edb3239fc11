"""Markdown reports from the results store: tables, work-precision diagrams, failures, provenance.

A report reads stored rows only; it never runs a solver, and it opens the store read-only (a missing
database is an error, never created). ``write_report(name)`` writes ``results/<name>/report.md``, the
PNG figures beside it, and ``report.json``: the query that made it (problems, methods, title, database,
error column, cost columns, error targets), the harness version, the files written and the SHA-256 of each.
The query, and the rule that a report never silently replaces another (``replace=True``, ``--replace``, to do
so), are :mod:`gear_harness.report_query`'s; replacing removes the files the old ``report.json`` lists and the
new report does not write, and only those the old report provably wrote (their recorded SHA-256 unchanged):
any other listed file is kept and said so (:class:`KeptFileWarning`), and no unlisted file is touched.

What a report shows: first the summary across problems (:mod:`gear_harness.report_summary`: per error target and
per rtol the fastest method on each problem, the ranking, the recommendation and its rule); then, per problem and
parameter set, the work-precision figure (the chosen error against each chosen cost; one per family of methods,
and an overview of each family's best, when more than :data:`~gear_harness.styles.MAX_METHODS_PER_DIAGRAM`
methods share it), the summary table (one time unit for the whole report, chosen by its median time; the IQR only
when some cell was timed more than once; the status says when errors could not be measured), the cost to reach
each error target and the observed order of the fixed-step methods (:mod:`gear_harness.tables` computes both and
documents the interpolation and the fit), whatever extra sections the caller passes (``sections``:
:data:`Section` callables, e.g. a paper's table beside the rows of its problem; the report does not know what
they hold), and, once, a glossary of every column. The sections themselves are
:mod:`gear_harness.report_sections`'; this module selects the rows (current and stale: what changed, and the
commands that compute the stale ones again), puts the sections together and writes the files.

Safety of what it writes:

- no single row can break a report: row text reaches a figure literally (never as mathtext), extreme values
  are clamped onto its axes (:mod:`gear_harness.figures`), and a figure that still cannot be drawn is left out
  with its reason, in the report and as a :class:`FigureWarning`;
- a bad place to write (``results/<name>`` a file, ``report.md`` or a figure's name a folder) is a
  :class:`TargetError` (a ``ValueError``) naming it, found before any file is put in place;
- every file is written under a temporary name in its own folder and put in place by ``os.replace``
  once the whole report is made, figures first, then report.md, report.json last: a report that fails
  part-way leaves the previous one whole, and leaves no temporary file behind;
- all text that comes from the store (a method's message, a plugin's description …) passes
  :func:`~gear_harness.markdown.escape` or :func:`~gear_harness.markdown.plain`
  (:mod:`gear_harness.markdown`): :func:`gear_harness.text.one_line` (no lone surrogate, NUL, control or
  bidirectional control character), no HTML, no markdown link or image, no live ``javascript:``/``vbscript:``/
  ``data:`` scheme, and each bare URL a code span (shown, never a link).
"""

from __future__ import annotations

import json
import math
import re
import shlex
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import pandas as pd

from .atomic import Staged, check_file_target, check_folder_target, write_atomic
from .atomic import TargetError as TargetError  # re-exported: the CLI catches it from here
from .export import select
from .figures import closing, error_column, numeric, save_png, work_precision_plot
from .fingerprint import CurrentFingerprints, Fingerprints, changed
from .markdown import code_span, escape, plain
from .report_query import (
    QUERY_FILE,
    RESULTS_DIR,
    check_columns,
    check_name,
    check_options,
    check_replace,
    kept_text,
    orphaned_files,
    previous_report,
    report_command,
    resolve_query,
)
from .report_query import FigureWarning as FigureWarning  # re-exported, as the other warnings and errors
from .report_query import KeptFileWarning as KeptFileWarning
from .report_query import ReportOptionError as ReportOptionError  # re-exported: the CLI catches it from here
from .report_query import ReportWarning as ReportWarning
from .report_sections import (
    ReportOptions,
    cost_section,
    glossary_section,
    headline,
    order_section,
    provenance_section,
    stored_text,
    summary_table,
    unmeasured_section,
    untimed_section,
)
from .report_sections import lock_text as lock_text  # re-exported: tests and callers read it from here
from .report_summary import summary_section
from .store import DEFAULT_DB, Store
from .styles import FAMILIES, MAX_METHODS_PER_DIAGRAM, diagram_groups, figure_name
from .tables import DEFAULT_COSTS, cost_to_accuracy, default_targets, time_unit
from .text import clean_text, display_text

#: an extra section of a report: ``section(problem, rows, options, level) -> lines`` gets a problem's name,
#: the current rows of one of its parameter sets, the report's :class:`~gear_harness.report_sections.ReportOptions`
#: and the heading level of that set (``"##"`` or ``"###"``: its own headings start one ``#`` deeper), and
#: returns markdown lines (``[]``: nothing for these rows). Each text from the rows must pass
#: :func:`~gear_harness.markdown.escape` or :func:`~gear_harness.markdown.plain`.
Section = Callable[[str, pd.DataFrame, ReportOptions, str], list[str]]


def work_precision_figure(frame: pd.DataFrame, problem: str, path: Path, **options) -> Path | None:
    """The work-precision figure of ``frame`` (:func:`gear_harness.figures.work_precision_plot`, which
    takes ``options``) saved as PNG at ``path`` atomically (see :func:`write_atomic`); None, writing
    nothing, when it has no point to plot."""
    fig = work_precision_plot(frame, problem, **options)
    if fig is None:
        return None
    with closing(fig):
        return write_atomic(path, lambda target: save_png(fig, target))


def stale_reasons(frame: pd.DataFrame) -> pd.Series:
    """For each row, what changed since it was computed (``"method"``, ``"problem, reference"`` …), or ``""``
    when it is current: the runner's rule (:func:`gear_harness.fingerprint.changed`), so a resumed run computes
    every row named here again. A part that cannot be judged here (a problem or method not registered, a
    computed reference not in the cache) is not held against a row. Nothing is solved."""
    current = CurrentFingerprints()
    reasons = []
    for _, row in frame.iterrows():
        stored = Fingerprints(stored_text(row, "problem_hash"), stored_text(row, "method_hash"),
                              stored_text(row, "reference_hash"))
        reasons.append(", ".join(changed(stored, current(row["problem"], json.loads(row["params"]), row["method"]))))
    return pd.Series(reasons, index=frame.index, dtype=object)


def _spec_text(problem: str, params: str) -> str:
    """The problem spec (``name:key=value,…``) of a row's problem and parameters, as the command line takes it."""
    items = [f"{k}={_value_text(v)}" for k, v in sorted(json.loads(params).items())]
    return problem + (":" + ",".join(items) if items else "")


def _value_text(value: object) -> str:
    """A parameter value as :meth:`gear_harness.core.Parameter.coerce` reads it back exactly."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def _numbers(values: pd.Series) -> list[float]:
    return sorted({float(v) for v in pd.to_numeric(values, errors="coerce") if math.isfinite(v)}, reverse=True)


def rerun_commands(rows: pd.DataFrame, db: str | Path | None = None) -> list[str]:
    """``gear-harness run`` commands that compute ``rows`` (stale ones) again: one per problem with its
    parameters, atol, tolerances and steps, naming the methods that share them."""
    groups: dict[tuple, list[str]] = {}
    rows = rows.assign(_atol=numeric(rows, "atol"))
    for (problem, params, atol, method), cells in rows.groupby(["problem", "params", "_atol", "method"], sort=True,
                                                               dropna=False):
        atol = float(atol) if math.isfinite(atol) else None  # NaN: the problem's suggestion (NaN != NaN as a key)
        key = (_spec_text(problem, params), atol, tuple(_numbers(cells["rtol"])), tuple(_numbers(cells["h"])))
        groups.setdefault(key, []).append(method)
    commands = []
    for (spec, atol, rtols, steps), methods in groups.items():
        words = ["gear-harness", "run", "-p", spec]
        for method in methods:
            words += ["-m", method]
        if rtols:
            words += ["--rtol", ",".join(map(repr, rtols))]
        if steps:
            words += ["--h", ",".join(map(repr, steps))]
        if atol is not None:
            words += ["--atol", repr(atol)]
        if db is not None:
            words += ["--db", str(db)]
        commands.append(re.sub(r"\s+", " ", shlex.join(words)))
    return commands


def write_report(
    name: str,
    db: str | Path | None = None,
    problems: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    title: str | None = None,
    results_dir: str | Path = RESULTS_DIR,
    replace: bool = False,
    *,
    error: str | None = None,
    cost: Sequence[str] | None = None,
    targets: Sequence[float] | None = None,
    sections: Sequence[Section] = (),
) -> Path:
    """Write ``<results_dir>/<name>/report.md``, its figures and ``report.json`` (the query) from the rows
    in the store; returns the path of the markdown file. ``problems``/``methods`` restrict the rows used;
    when neither is given and the folder's ``report.json`` records a query, that query is made again
    (see :func:`resolve_query`); with no ``report.json``, every row is used.

    ``error``: the error column of the work-precision diagrams, the cost-to-accuracy and the order tables
    (None: err_traj where a problem has it, else err_final); ``cost``: the cost columns of the diagrams
    and the cost-to-accuracy table, the first ranks (None: wall_median, nfev); ``targets``: the error
    targets of that table (None: 1e-3, 1e-6, 1e-9 where inside each problem's measured errors).
    :class:`ReportOptionError` (a ``ValueError``) for a column that is not allowed or that the selected
    rows do not hold, naming the allowed ones.

    ``sections``: extra sections (:data:`Section`), each called on the rows of every problem and parameter
    set after its cost and order tables; what they show is theirs (e.g.
    :data:`gear_harness.studies.table1.REPORT_SECTIONS`, the paper's Table 1 beside the pendulum's rows, which
    ``gear-harness report`` and :func:`gear_harness.write_report` pass). None by default (an empty sequence).

    ``ValueError`` when the folder holds a report made by another query (problems, methods, database,
    error, cost or targets; or an unknown one: a report.md with no ``report.json``), unless ``replace``:
    then the files the old ``report.json`` lists that this report does not write are removed when it
    recorded their SHA-256 and they still have it (:func:`~gear_harness.report_query.orphaned_files`); every
    other one is kept, and one :class:`KeptFileWarning` names them and why.

    :class:`TargetError` (a ``ValueError``), writing nothing, when ``<results_dir>/<name>`` or a file of the
    report cannot be put there (a file where a folder is wanted, a folder where a file is); an ``OSError``
    when the system refuses the files (permissions, a full disk), the previous report left whole. A figure
    that cannot be drawn is left out, said in the report and as a :class:`FigureWarning`, and a row that
    cannot be read is left out with a :class:`ReportWarning` (:func:`readable_rows`): no single row fails the
    report."""
    from .provenance import distribution_version

    check_name(name)
    check_options(error, cost, targets)
    out_dir = Path(results_dir) / name
    check_output_folder(out_dir)
    query, _ = resolve_query(name, db, problems, methods, title, error, cost, targets, results_dir)
    check_options(query["error"], query["cost"], query["targets"])
    previous, exists = previous_report(out_dir)
    check_replace(out_dir, name, query, previous, exists, replace)
    options = ReportOptions(query["error"], tuple(query["cost"] or DEFAULT_COSTS),
                            tuple(query["targets"]) if query["targets"] else None)
    with Store(db or DEFAULT_DB, readonly=True) as store:
        frame, old, reasons = _rows(store, db, query["problems"], query["methods"])
        check_columns(frame, options.error, options.cost)
        options = ReportOptions(options.error, options.cost, options.targets, time_unit(frame))
        out_dir.mkdir(parents=True, exist_ok=True)
        with Staged(out_dir) as staged:
            parts = [f"# {plain(query['title'] or 'gear-harness report: ' + name)}", "",
                     f"Made by: {code_span(report_command(query))}", "", headline(frame), "",
                     f"Times are in {options.unit[0]} throughout this report's tables (the figures' axes say "
                     "their own unit).", ""]
            parts += summary_section(frame, options)  # the answer first: [] when fewer than two methods compare
            parts += glossary_section(options)
            if not old.empty:
                parts += _stale_section(old, reasons, db)
            for problem, group in frame.groupby("problem", sort=True):
                parts += _problem_section(problem, group, staged, options, sections)
            parts.append(provenance_section(frame, store))
            text = display_text("\n".join(parts) + "\n")  # a last guard: every part is clean already
            staged.write("report.md", lambda target: target.write_text(text, encoding="utf-8"))
            written = [*staged.names, QUERY_FILE]
            record = {"query": query, "harness_version": distribution_version("gear-harness"), "files": written,
                      "sha256": dict(staged.sha256)}
            record_text = json.dumps(record, indent=2) + "\n"  # ASCII: a lone surrogate is escaped, not an error
            staged.write(QUERY_FILE, lambda target: target.write_text(record_text, encoding="utf-8"))
            staged.commit()  # the figures, then report.md, then report.json
    removable, kept = orphaned_files(out_dir, previous, written)
    for orphan in removable:
        try:
            (out_dir / orphan).unlink(missing_ok=True)
        except OSError as exc:
            kept[orphan] = f"cannot be removed ({exc.strerror or exc})"
    if kept:
        warnings.warn(kept_text(out_dir, kept), KeptFileWarning, stacklevel=2)
    return out_dir / "report.md"


def check_output_folder(out_dir: str | Path) -> Path:
    """``out_dir`` when a report can be written there: a folder, or absent under folders (made when the report
    is), and its ``report.md`` and ``report.json`` absent or plain files. :class:`TargetError` naming the path
    that is in the way otherwise; nothing is written. :func:`write_report` checks this first; the command line
    calls it before it reads the store."""
    out_dir = check_folder_target(out_dir, "the report folder")
    for name in ("report.md", QUERY_FILE):
        check_file_target(out_dir / name, f"the report's {name}")
    return out_dir


def _rows(store: Store, db: str | Path | None, problems: Sequence[str] | None,
          methods: Sequence[str] | None) -> tuple[pd.DataFrame, pd.DataFrame, pd.Series]:
    """The store's rows for ``problems``/``methods``: ``(current, stale, why the stale ones are)``;
    ``ValueError`` when there are none, or none current."""
    frame = store.frame()
    if frame.empty:
        raise ValueError(f"the store {Path(db or DEFAULT_DB)} holds no results; run `gear-harness run` first")
    frame = readable_rows(frame)
    frame = select(frame, problems, methods)
    if frame.empty:
        raise ValueError(f"no stored results for problems={problems!r}, methods={methods!r}")
    reasons = stale_reasons(frame)
    stale = reasons != ""
    if stale.all():
        raise ValueError(f"all {int(stale.sum())} matching rows are stale (their problem, method or reference "
                         "has changed since); these commands compute them again: "
                         + "; ".join(rerun_commands(frame[stale], db)))
    return frame[~stale], frame[stale], reasons[stale]


#: the text columns a report groups, sorts and labels by: each holds text in every row it reports
TEXT_COLUMNS = ("problem", "method", "setting", "status")
#: what such a column shows for a row that holds no text there (a damaged or hand-edited row)
MISSING_TEXT = "(none)"


def _json_object(text: object) -> bool:
    if not isinstance(text, str):
        return False
    try:
        return isinstance(json.loads(text), dict)
    except ValueError:
        return False


def readable_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` (stored rows) with every row a report can show: a value of :data:`TEXT_COLUMNS` (or
    ``host``) that is not text written as text (:data:`MISSING_TEXT` for none), ``rtol`` and ``h`` numbers or
    NaN; a row whose ``params`` is not a JSON object's text (no problem spec can be made of it) is left out,
    and a :class:`ReportWarning` says how many and which. No single damaged row fails the report."""
    frame = frame.copy()

    def as_text(value: object, missing: object) -> object:
        if isinstance(value, str):
            return value
        if value is None or (isinstance(value, float) and value != value):
            return missing
        return json.dumps(value, default=str) if isinstance(value, (list, dict)) else str(value)

    for column in TEXT_COLUMNS:
        if column in frame:
            frame[column] = [as_text(v, MISSING_TEXT) for v in frame[column]]
    if "host" in frame:
        frame["host"] = [as_text(v, None) for v in frame["host"]]
    for column in ("rtol", "h"):
        if column in frame:
            frame[column] = pd.to_numeric(frame[column].map(lambda v: v if isinstance(v, (int, float)) else None),
                                          errors="coerce")
    if "params" in frame:
        good = frame["params"].map(_json_object)
        if not good.all():
            left = frame[~good]
            warnings.warn(f"left out {len(left)} stored row{'s' if len(left) != 1 else ''} whose parameters are not "
                          "a JSON object (" + ", ".join(sorted({f"{p} / {m}" for p, m in zip(left["problem"],
                                                                                            left["method"])})[:5])
                          + "): the store was changed by hand or damaged", ReportWarning, stacklevel=3)
            frame = frame[good]
    return frame


def _stale_section(old: pd.DataFrame, reasons: pd.Series, db: str | Path | None) -> list[str]:
    """What is left out as stale, why, and the commands that compute it again."""
    table = (old.assign(changed=reasons).groupby(["problem", "method", "changed"], sort=True).size()
             .reset_index(name="rows"))
    parts = [f"{len(old)} stored rows are left out as stale: their problem, method or reference changed after "
             "they were computed (see `harness/fingerprint.py`). These commands compute them again, and the "
             "next report shows them (from Python, `gear_harness.run` with the same problems, methods, tolerances "
             "and steps does the same):", ""]
    parts += [f"    {clean_text(command)}" for command in rerun_commands(old, db)]
    parts += [""] + [f"- {plain(r.problem)} / {plain(r.method)}: {r.rows} row{'s' if r.rows != 1 else ''}, "
                     f"changed: {plain(r.changed)}" for r in table.itertuples()]
    return parts + [""]


def _varying(group: pd.DataFrame) -> tuple[dict[str, dict], list[str]]:
    """A problem's parameter sets (``params`` text -> its values) and the keys in which they differ, sorted."""
    sets = {text: json.loads(text) for text in group["params"].unique()}
    keys = sorted({k for values in sets.values() for k in values})
    return sets, [k for k in keys if len({json.dumps(v.get(k), sort_keys=True) for v in sets.values()}) > 1]


def _differing_params(group: pd.DataFrame) -> dict[str, str]:
    """For each parameter set of a problem's rows, the parameters in which the sets differ (``key=value``)."""
    sets, varying = _varying(group)
    return {text: ", ".join(f"{k}={values.get(k)}" for k in varying) for text, values in sets.items()}


def _name_params(group: pd.DataFrame) -> dict[str, str]:
    """For each parameter set of a problem's rows, the text its figures' names carry: the parameters in which
    the sets differ, ``key=value`` with numbers in 4 significant digits (``""`` with one set)."""
    sets, varying = _varying(group)

    def value(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else json.dumps(v) if isinstance(v, (list, dict)) else str(v)

    return {text: " ".join(f"{k}={value(values.get(k))}" for k in varying) for text, values in sets.items()}


def _problem_section(problem: str, group: pd.DataFrame, staged: Staged,
                     options: ReportOptions = ReportOptions(), sections: Sequence[Section] = ()) -> list[str]:
    """The markdown of one problem: per parameter set its description, work-precision diagrams (written to
    ``staged``, see :func:`_diagrams`), summary table, cost-to-accuracy and observed-order tables, the extra
    ``sections`` (each called on the set's rows, in order), warnings, rows whose errors were not measured, and
    rows that are not ok."""
    first = group.iloc[0]
    parts = [f"## {plain(problem)}", ""]
    if isinstance(first.get("problem_citation"), str):
        parts += [f"- **Citation**: {plain(first['problem_citation'])}", ""]
    several = group["params"].nunique() > 1
    labels, name_params = _differing_params(group), _name_params(group)
    taken = set(staged.names)  # the names of this report's files so far, and (below) those this problem takes
    level = "###" if several else "##"
    for params, sub in group.groupby("params", sort=True):
        if several:
            parts += [f"### {plain(problem)}: {plain(labels[params])}", ""]
        row = sub.iloc[0]
        for label, column in (("Problem", "problem_description"), ("Reference", "ref_source"),
                              ("Parameters", "params")):
            if isinstance(row.get(column), str) and row.get(column):
                parts.append(f"- **{label}**: {plain(row[column])}")
        parts.append("")
        error = options.error or error_column(sub)
        measured = numeric(sub, error).notna().any()
        if not measured:
            parts += [f"No {escape(error)} was measured for these cells: no diagram, cost or order table.", ""]
        parts += _diagrams(sub, problem, params, name_params[params], staged, taken, error, options)
        parts += [summary_table(sub.sort_values(["method", "rtol", "h"], na_position="last"), options.unit), ""]
        if measured:
            parts += cost_section(sub, error, options, level)
            parts += order_section(sub, error, level)
        for section in sections:
            parts += section(problem, sub, options, level)
        if "warnings" in sub and sub["warnings"].notna().any():
            parts += [f"{level}# Warnings raised during the accuracy runs", "", "| method | setting | warnings |",
                      "|---|---|---|"]
            for _, w in sub[sub["warnings"].notna()].iterrows():
                parts.append(f"| {escape(w['method'])} | {escape(w['setting'])} | {escape(w['warnings'])} |")
            parts.append("")
        parts += unmeasured_section(sub, level)
        parts += untimed_section(sub, level)
        bad = sub[sub["status"] != "ok"]
        if not bad.empty:
            parts += [f"{level}# Not ok", "", "| method | setting | status | message |", "|---|---|---|---|"]
            for _, b in bad.iterrows():
                parts.append(f"| {escape(b['method'])} | {escape(b['setting'])} | {escape(b['status'])} | "
                             f"{escape(b.get('message'))} |")
            parts.append("")
    return parts


def _diagrams(sub: pd.DataFrame, problem: str, params: str, name_params: str, staged: Staged, taken: set[str],
              error: str, options: ReportOptions) -> list[str]:
    """The work-precision diagrams of one parameter set's rows ``sub`` and the markdown showing them.

    With at most :data:`~gear_harness.styles.MAX_METHODS_PER_DIAGRAM` methods, one diagram of them all,
    ``wp-<problem>[-<params>].png``. With more, one per family of methods present
    (:func:`~gear_harness.styles.diagram_groups`, :func:`~gear_harness.styles.method_family`: the paper's
    Table 1 methods, adaptive implicit, adaptive explicit, other fixed-step), ``wp-<problem>[-<params>]-<family>.png``,
    each titled by its family, after an overview of each family's best (:func:`_family_bests`),
    ``…-best.png``. Names by :func:`~gear_harness.styles.figure_name`, unique among ``taken`` (the report's
    names so far, to which each name is added); ``name_params`` is the set's part of them (``""``: the only set)."""
    groups = diagram_groups(sub["method"])
    if list(groups) == [None]:
        return _figure(sub, problem, _take(problem, name_params, None, taken, params), staged, error=error,
                       costs=options.cost)
    count = sum(len(members) for members in groups.values())
    counts = ", ".join(f"{FAMILIES.get(f, f)}: {len(m)}" for f, m in groups.items())
    parts = [f"{count} methods, too many for one diagram (at most {MAX_METHODS_PER_DIAGRAM}): one diagram per "
             f"family, by the methods' traits ({counts}). Each method has the same colour and marker in every "
             "figure.", ""]
    bests = _family_bests(sub, groups, error, options)
    if len(bests) > 1:
        parts += [f"Overview: each family's best, {_BEST_RULE.format(cost=options.cost[0])}: "
                  + ", ".join(f"{escape(m)} ({FAMILIES.get(f, f)})" for f, m in bests.items()) + ".", ""]
        parts += _figure(sub[sub["method"].isin(list(bests.values()))], problem,
                         _take(problem, name_params, "best", taken, params), staged, error=error, costs=options.cost,
                         group="each family's best")
    for family, members in groups.items():
        parts += _figure(sub[sub["method"].isin(members)], problem, _take(problem, name_params, family, taken, params),
                         staged, error=error, costs=options.cost, group=FAMILIES.get(family, family))
    return parts


#: how :func:`_family_bests` picks a family's best (``cost``: the first cost column)
_BEST_RULE = "the cheapest by {cost} at the tightest error target it reaches"


def _family_bests(sub: pd.DataFrame, groups: dict, error: str, options: ReportOptions) -> dict[str, str]:
    """Each family's best method on ``error``: of the family's methods, the cheapest by the first cost at the
    tightest error target any of them reaches (the report's targets, else the problem's default ones:
    :func:`~gear_harness.tables.default_targets`; the cost interpolated as in the cost-to-accuracy table,
    :func:`~gear_harness.tables.cost_to_accuracy`). A family none of whose methods reaches a target has none."""
    targets = sorted(options.targets or default_targets(sub, error))
    bests = {}
    for family, members in groups.items():
        rows = sub[sub["method"].isin(members)]
        reach = cost_to_accuracy(rows, error, options.cost[:1], targets)
        reached = reach[reach["rank"] == 1]
        if not reached.empty:
            bests[family] = str(reached.sort_values("target").iloc[0]["method"])
    return bests


def _take(problem: str, name_params: str, family: str | None, taken: set[str], key: str) -> str:
    """:func:`~gear_harness.styles.figure_name` of a diagram, unique among ``taken``, to which it is added."""
    name = figure_name(problem, name_params, family, taken, key)
    taken.add(name)
    return name


def _figure(sub: pd.DataFrame, problem: str, name: str, staged: Staged, *, error: str | None = None,
            costs: Sequence[str] = DEFAULT_COSTS, group: str | None = None) -> list[str]:
    """The work-precision figure of ``sub`` on ``error`` against ``costs`` written to ``staged`` as
    ``name``, and the markdown showing it (nothing when it has no point to plot); ``group`` names the methods
    it shows, in its title and its alternative text (None: all of the problem's)."""
    of = f" ({escape(group)})" if group else ""
    try:
        fig = work_precision_plot(sub, problem, error=error, costs=tuple(costs), group=group)
        if fig is None:
            return []
        with closing(fig):
            staged.write(name, lambda target: save_png(fig, target))
    except OSError:
        raise  # the folder refuses the file: the report cannot be written (a TargetError)
    except Exception as exc:  # noqa: BLE001 - one row's value must not fail the report: said, not raised
        reason = f"{type(exc).__name__}: {clean_text(str(exc))}"
        shown = f" ({group})" if group else ""
        warnings.warn(f"the work-precision figure of {problem}{shown} ({name}) could not be drawn and is left out "
                      f"of the report: {reason}", FigureWarning, stacklevel=2)
        return [f"The work-precision diagram{of} could not be drawn ({escape(reason)}); the tables below hold "
                "every row.", ""]
    return [f"![work-precision diagram of {escape(problem)}{of}]({name})", ""]

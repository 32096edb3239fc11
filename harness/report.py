"""Markdown reports from the results store: tables, work-precision diagrams, failures, provenance.

A report reads stored rows only; it never runs a solver, and it opens the store read-only (a missing
database is an error, never created). ``write_report(name)`` writes ``results/<name>/report.md``, the
PNG figures beside it, and ``report.json``: the query that made it (problems, methods, title, database,
error column, cost columns, error targets), the harness version and the files written. With neither
problems nor methods given, a folder whose ``report.json`` records a query makes that query again
(:func:`resolve_query`). A report never silently replaces another: a folder whose ``report.json``
records another query (problems, methods, database, error, cost or targets), or that holds a report.md
and no ``report.json`` (made by an unknown query), is refused unless ``replace=True`` (``--replace``);
the same query regenerates it. Replacing removes the figures the old ``report.json`` lists and the new
report does not write, and no other file.

What a report shows, per problem and parameter set: the work-precision figure (the chosen error against
each chosen cost), the summary table (one time unit for the whole report, chosen by its median time; the
IQR only when some cell was timed more than once; the status says when errors could not be measured),
the cost to reach each error target and the observed order of the fixed-step methods
(:mod:`gear_harness.tables` computes both and documents the interpolation and the fit), and, once, a
glossary of every column.

Safety of what it writes:

- every file is written under a temporary name in its own folder and put in place by ``os.replace``
  once the whole report is made, figures first, then report.md, report.json last: a report that fails
  part-way leaves the previous one whole, and leaves no temporary file behind;
- all text that comes from the store (a method's message, a plugin's description …) passes
  :func:`escape` or :func:`plain`: :func:`gear_harness.text.clean_text` (no lone surrogate, NUL or control
  character), no HTML, no markdown link or image, no live ``javascript:``/``vbscript:``/``data:`` scheme.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import Staged, write_atomic
from .export import select
from .figures import closing, error_column, numeric, save_png, short_number, work_precision_plot
from .fingerprint import CurrentFingerprints, Fingerprints, changed
from .registry import NAME_PATTERN
from .store import DEFAULT_DB, Store
from .tables import (
    COST_COLUMNS,
    DEFAULT_COSTS,
    TIME_UNITS,
    cost_columns,
    cost_to_accuracy,
    default_targets,
    error_columns,
    has_repeats,
    observed_orders,
    time_unit,
)
from .text import clean_text, one_line

RESULTS_DIR = Path("results")

#: the paper's Table 1 (Wang & Wen 2006), as printed: method, step (s), time (s), maximum angle, error (%)
PAPER_TABLE_1 = (
    ("Instantaneous linear algorithm", 0.001, 171.8, 0.0958681920, 0.00000095),
    ("Taylor method", 0.001, 85.5, 0.0958681920, 0.00000094),
    ("State space method", 0.001, 21.4, 0.0958681922, 0.00000073),
    ("GEAR method", 0.001, 6.2, 0.0958681928, 0.00000001),
)


def check_name(name: str) -> str:
    """``name`` if it is a safe folder name under ``results/`` (the registry's name rule, and no "..");
    ``ValueError`` naming it otherwise."""
    if not isinstance(name, str) or not NAME_PATTERN.match(name) or name in {".", ".."} or ".." in name:
        raise ValueError(
            f"report name {name!r} is not allowed: use 1-80 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit (it becomes a folder under results/)"
        )
    return name


#: the longest text kept in a table cell (longer text ends in "…")
CELL_LIMIT = 300
#: URL schemes that run code or embed content when a renderer makes a link of them
_ACTIVE_SCHEME = re.compile(r"(javascript|vbscript|data):", re.IGNORECASE)


def _inert(s: str) -> str:
    """Clean one-line text as markdown that renders as that text: backslashes, pipes, backticks and
    square brackets backslash-escaped (so no link, image or code span forms, and no ``](``), ``& < >`` as
    HTML entities (no HTML, no ``<scheme:…>`` autolink), and the colon of a ``javascript:``,
    ``vbscript:`` or ``data:`` scheme written ``&#58;`` (shown as a colon, never a live scheme)."""
    s = s.replace("\\", "\\\\")
    for char in "|`[]":
        s = s.replace(char, "\\" + char)
    s = s.replace("](", "]\\(")
    s = s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _ACTIVE_SCHEME.sub(lambda m: m.group(1) + "&#58;", s)


def escape(text: object, limit: int | None = CELL_LIMIT) -> str:
    """Foreign text safe inside a markdown table cell: one line, clean (see :func:`gear_harness.text.one_line`), with no
    pipe, HTML, code span, link, image or live scheme (see :func:`_inert`); cut at ``limit`` characters
    of the text (None: never) with "…". ``""`` for None or NaN."""
    s = one_line(text)
    cut = limit is not None and len(s) > limit
    return _inert(s[:limit] if cut else s) + ("…" if cut else "")


def plain(text: object) -> str:
    """Foreign text safe as a markdown heading or list item: what :func:`escape` makes of it, uncut."""
    return escape(text, limit=None)


def _fmt(value: object, kind: str = "g") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, (float, np.floating)):
        if math.isinf(value):
            return "inf"
        return f"{value:.3e}" if kind == "e" else f"{value:.3g}" if kind == "g" else f"{value:.2f}"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return escape(value)


def work_precision_figure(frame: pd.DataFrame, problem: str, path: Path, **options) -> Path | None:
    """The work-precision figure of ``frame`` (:func:`gear_harness.figures.work_precision_plot`, which
    takes ``options``) saved as PNG at ``path`` atomically (see :func:`write_atomic`); None, writing
    nothing, when it has no point to plot."""
    fig = work_precision_plot(frame, problem, **options)
    if fig is None:
        return None
    with closing(fig):
        return write_atomic(path, lambda target: save_png(fig, target))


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
    status = _stored(row, "reference_status")
    if status and status != "ok":
        message = _stored(row, "reference_message")
        return f"reference {status}" + (f": {message}" if message else "")
    return _stored(row, "metrics_message") or ""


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
            table[title] = [_fmt(int(v)) if isinstance(v, (int, float)) and math.isfinite(v) else "" for v in values]
        else:
            table[title] = [_fmt(v, kind or "g") for v in values]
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


def paper_table(frame: pd.DataFrame, unit: tuple[str, float] = TIME_UNITS[2]) -> str:
    """The paper's Table 1 beside our measurement of the pendulum at the paper's step 0.001 s (and the
    adaptive methods at their tightest tolerance); times, the paper's too, in ``unit`` (name, seconds)."""
    unit_name, seconds = unit
    lines = [f"| source | method | step / tolerance | time [{unit_name}] | maximum angle [rad] | error [%] |",
             "|---|---|---|---|---|---|"]
    for method, step, paper_seconds, angle, pct in PAPER_TABLE_1:
        lines.append(f"| paper (as printed) | {method} | h={step:g} | {paper_seconds / seconds:.4g} | {angle:.10f} | "
                     f"{pct:.2e} |")
    ok = frame[frame["status"] == "ok"]
    fixed = ok[numeric(ok, "h").sub(0.001).abs() < 1e-12]
    adaptive = ok[numeric(ok, "rtol").notna()]
    if not adaptive.empty:
        tightest = numeric(adaptive, "rtol").min()
        adaptive = adaptive[numeric(adaptive, "rtol") == tightest]
    for _, row in pd.concat([fixed, adaptive]).iterrows():
        wall = pd.to_numeric(row.get("wall_median"), errors="coerce")
        lines.append(
            f"| measured | {escape(row['method'])} | {escape(row['setting'])} | {_fmt(wall / seconds, 'g')} | "
            f"{row.get('peak_angle_value', math.nan):.13f} | {row.get('peak_angle_pct_err', math.nan):.2e} |"
        )
    return "\n".join(lines)


def _stored(row: pd.Series, column: str) -> str | None:
    value = row.get(column)
    return value if isinstance(value, str) else None


def stale_reasons(frame: pd.DataFrame) -> pd.Series:
    """For each row, what changed since it was computed (``"method"``, ``"problem, reference"`` …), or ``""``
    when it is current: the runner's rule (:func:`gear_harness.fingerprint.changed`), so a resumed run computes
    every row named here again. A part that cannot be judged here (a problem or method not registered, a
    computed reference not in the cache) is not held against a row. Nothing is solved."""
    current = CurrentFingerprints()
    reasons = []
    for _, row in frame.iterrows():
        stored = Fingerprints(_stored(row, "problem_hash"), _stored(row, "method_hash"),
                              _stored(row, "reference_hash"))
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


def _timing_conditions(frame: pd.DataFrame) -> str:
    """How the rows of ``frame`` were timed, as a clause of the footer: their rounds and BLAS threads (empty for
    rows from before these columns)."""
    parts = []
    if "rounds" in frame:
        rounds = sorted({int(r) for r in pd.to_numeric(frame["rounds"], errors="coerce").dropna()})
        if rounds and rounds != [1]:
            parts.append(f"taken in {'/'.join(map(str, rounds))} interleaved rounds (each round times every cell "
                         "once)")
    if "blas_threads" in frame:
        threads = sorted({int(t) for t in pd.to_numeric(frame["blas_threads"], errors="coerce").dropna()})
        if threads:
            parts.append(f"BLAS/OpenMP pools at {'/'.join(map(str, threads))} thread{'s' if threads != [1] else ''}")
    return "".join(f", {p}" for p in parts)


def _provenance_footer(frame: pd.DataFrame, store: Store) -> str:
    prov = store.provenance()
    runs = sorted({int(r) for r in frame["run_id"].dropna()})
    lines = ["## Provenance", "", "| run | started rows | harness | git commit | Python | NumPy | SciPy | "
             "scikits.odes | SUNDIALS | CPU | lock |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for rid in runs:
        p = prov.get(rid, {})
        n = int((frame["run_id"] == rid).sum())
        cells = [p.get(k) for k in ("harness_version", "git_commit", "python", "numpy", "scipy", "scikits_odes",
                                    "sundials", "cpu")]
        lines.append(f"| {rid} | {n} | " + " | ".join(escape(c) for c in [*cells, lock_text(p.get("lock"))]) + " |")
    lines += distribution_table(frame)
    lines += ["", "Timings: wall time by `time.perf_counter`, median of the repeats after one warm-up, "
              "garbage collector off while timed" + _timing_conditions(frame) + "; errors from a separate accuracy "
              "run."]
    hosts = frame["host"].dropna().value_counts() if "host" in frame else pd.Series(dtype=int)
    if len(hosts) > 1:  # rows run on several machines (a Dask cluster): their times are not comparable
        listed = ", ".join(f"{escape(host)} ({count} row{'s' if count != 1 else ''})"
                           for host, count in sorted(hosts.items()))
        lines += ["", f"**Timings from {len(hosts)} hosts**: {listed}; compare times within one host."]
    return "\n".join(lines)


#: the file beside report.md that records the query that made the report
QUERY_FILE = "report.json"
#: the parts of a query that decide whether a report may regenerate another (the title may change)
QUERY_KEYS = ("problems", "methods", "db", "error", "cost", "targets")


class ReportOptionError(ValueError):
    """An error column, cost column or error target a report cannot use (bad input: the CLI's exit 2)."""


def check_options(error: str | None, cost: Sequence[str] | None, targets: Sequence[float] | None) -> None:
    """``ReportOptionError`` naming an ``error`` or ``cost`` that is no error or cost column at all, or a
    target that is not a finite number > 0. (Whether the rows hold the column is checked on the rows.)"""
    if error is not None and not (error in ("err_final", "err_traj") or
                                  re.fullmatch(r"[A-Za-z0-9_.-]+_(abs|pct)_err", str(error))):
        raise ReportOptionError(f"error={error!r} is not an error column; allowed: err_final, err_traj, or a "
                                "quantity of interest's <qoi>_abs_err or <qoi>_pct_err")
    for column in cost or ():
        if column not in COST_COLUMNS:
            raise ReportOptionError(f"cost={column!r} is not a cost column; allowed: {', '.join(COST_COLUMNS)}")
    repeated = sorted({c for c in cost or () if list(cost).count(c) > 1})
    if repeated:
        raise ReportOptionError(f"cost={','.join(cost)!r} names {', '.join(repeated)} more than once; allowed: "
                                f"each of {', '.join(COST_COLUMNS)} at most once")
    if cost is not None and not list(cost):
        raise ReportOptionError(f"cost={cost!r} is empty; allowed: one or more of {', '.join(COST_COLUMNS)}")
    for target in targets or ():
        if not (isinstance(target, (int, float)) and math.isfinite(target) and target > 0):
            raise ReportOptionError(f"targets={target!r} is not allowed; allowed: error targets, finite numbers > 0")
    if targets is not None and not list(targets):
        raise ReportOptionError("targets=[] is empty; give one or more error targets > 0 (or none: the default)")


def _check_columns(frame: pd.DataFrame, error: str | None, cost: Sequence[str]) -> None:
    """``ReportOptionError`` when the selected rows hold no number in the ``error`` or a ``cost`` column,
    naming the columns they do hold."""
    errors, costs = error_columns(frame), cost_columns(frame)
    if error is not None and error not in errors:
        raise ReportOptionError(f"error={error!r} is not a column of the selected rows; allowed here: "
                                f"{', '.join(errors) or 'none'}")
    for column in cost:
        if column not in costs:
            raise ReportOptionError(f"cost={column!r} is not a column of the selected rows; allowed here: "
                                    f"{', '.join(costs) or 'none'}")


def report_query(name: str, db: str | Path | None = None, problems: Sequence[str] | None = None,
                 methods: Sequence[str] | None = None, title: str | None = None, error: str | None = None,
                 cost: Sequence[str] | None = None, targets: Sequence[float] | None = None) -> dict:
    """The query of a report as ``report.json`` records it: problems as given and methods, each sorted
    (None: all), the title, the database as given (or the default), the error column (None: each
    problem's default), the cost columns (None: the default wall_median, nfev) and the error targets
    (None: the default ones), as floats."""
    cost = list(cost) if cost is not None and tuple(cost) != DEFAULT_COSTS else None
    return {"name": name, "problems": sorted(problems) if problems else None,
            "methods": sorted(methods) if methods else None, "title": title,
            "db": str(db) if db else str(DEFAULT_DB), "error": error, "cost": cost,
            "targets": [float(t) for t in targets] if targets else None}


def report_command(query: dict) -> str:
    """The ``gear-harness report`` command that makes the report of ``query`` again (one line)."""
    words = ["gear-harness", "report", "--name", query["name"]]
    for spec in query.get("problems") or ():
        words += ["-p", spec]
    for method in query.get("methods") or ():
        words += ["-m", method]
    if query.get("title"):
        words += ["--title", query["title"]]
    if query.get("db") and query["db"] != str(DEFAULT_DB):
        words += ["--db", query["db"]]
    if query.get("error"):
        words += ["--error", query["error"]]
    if query.get("cost"):
        words += ["--cost", ",".join(query["cost"])]
    if query.get("targets"):
        words += ["--targets", ",".join(repr(float(t)) for t in query["targets"])]
    return one_line(shlex.join(words))


def resolve_query(name: str, db: str | Path | None = None, problems: Sequence[str] | None = None,
                  methods: Sequence[str] | None = None, title: str | None = None, error: str | None = None,
                  cost: Sequence[str] | None = None, targets: Sequence[float] | None = None,
                  results_dir: str | Path = RESULTS_DIR) -> tuple[dict, bool]:
    """The query a report of these arguments makes, and whether it is the one recorded in
    ``<results_dir>/<name>/report.json``: when neither ``problems`` nor ``methods`` is given and that file
    records a query, its problems and methods are used, and its title, error, cost and targets where these
    are not given (the database is the one given, or the default: another one is another query)."""
    query = report_query(name, db, problems, methods, title, error, cost, targets)
    if problems or methods:
        return query, False
    previous, _ = _previous_report(Path(results_dir) / name)
    if previous is None:
        return query, False
    old = previous["query"]
    for key in ("problems", "methods", "cost"):
        value = old.get(key)
        if key in ("problems", "methods") or cost is None:
            query[key] = value if isinstance(value, list) and all(isinstance(v, str) for v in value) else None
    if title is None and isinstance(old.get("title"), str):
        query["title"] = old["title"]
    if error is None and isinstance(old.get("error"), str):
        query["error"] = old["error"]
    value = old.get("targets")
    if targets is None and isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        query["targets"] = [float(v) for v in value]
    return query, True


def _code_span(text: str) -> str:
    """``text`` (one clean line) as a markdown code span, fenced by more backticks than any run in it:
    shown literally, no link, HTML or emphasis."""
    longest = max((len(run) for run in re.findall(r"`+", text)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def _previous_report(out_dir: Path) -> tuple[dict | None, bool]:
    """The ``report.json`` of the report in ``out_dir`` (None when there is none or it cannot be read),
    and whether there is a report there at all (a report.md or a report.json)."""
    record_path, markdown = out_dir / QUERY_FILE, out_dir / "report.md"
    exists = record_path.exists() or markdown.exists()
    try:
        record = json.loads(record_path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None, exists
    return (record if isinstance(record, dict) and isinstance(record.get("query"), dict) else None), exists


def _query_text(query: dict | None) -> str:
    if query is None:
        return "an unknown query (no readable report.json: made before reports recorded their query)"
    return f"`{report_command(query)}` (database {query.get('db')})"


def _check_replace(out_dir: Path, name: str, query: dict, previous: dict | None, exists: bool,
                   replace: bool) -> None:
    """``ValueError`` when ``out_dir`` holds a report of another query (or an unknown one) and not ``replace``."""
    if replace or not exists:
        return
    old = previous["query"] if previous else None
    if old is not None and all(old.get(k) == query[k] for k in QUERY_KEYS):
        return  # the same query: the report is made again
    raise ValueError(
        f"results folder {out_dir} holds a report made by {_query_text(old)}, not by this query "
        f"{_query_text(query)}; to replace it pass --replace (write_report(..., replace=True)), "
        f"or write this report under another --name than {name!r}"
    )


def _listed_files(previous: dict | None) -> list[str]:
    """The plain file names (no folder, not hidden) the previous ``report.json`` lists."""
    files = previous.get("files") if previous else None
    if not isinstance(files, list):
        return []
    return [f for f in files if isinstance(f, str) and f and Path(f).name == f and not f.startswith(".")
            and f not in {".", ".."}]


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

    ``ValueError`` when the folder holds a report made by another query (problems, methods, database,
    error, cost or targets; or an unknown one: a report.md with no ``report.json``), unless ``replace``:
    then the figures the old ``report.json`` lists that this report does not write are removed."""
    from .provenance import distribution_version

    check_name(name)
    check_options(error, cost, targets)
    out_dir = Path(results_dir) / name
    query, _ = resolve_query(name, db, problems, methods, title, error, cost, targets, results_dir)
    check_options(query["error"], query["cost"], query["targets"])
    previous, exists = _previous_report(out_dir)
    _check_replace(out_dir, name, query, previous, exists, replace)
    options = ReportOptions(query["error"], tuple(query["cost"] or DEFAULT_COSTS),
                            tuple(query["targets"]) if query["targets"] else None)
    with Store(db or DEFAULT_DB, readonly=True) as store:
        frame, old, reasons = _rows(store, db, query["problems"], query["methods"])
        _check_columns(frame, options.error, options.cost)
        options = ReportOptions(options.error, options.cost, options.targets, time_unit(frame))
        out_dir.mkdir(parents=True, exist_ok=True)
        with Staged(out_dir) as staged:
            parts = [f"# {plain(query['title'] or 'gear-harness report: ' + name)}", "",
                     f"Made by: {_code_span(report_command(query))}", "", _headline(frame), "",
                     f"Times are in {options.unit[0]} throughout this report's tables (the figures' axes say "
                     "their own unit).", ""]
            parts += _glossary(options)
            if not old.empty:
                parts += _stale_section(old, reasons, db)
            for problem, group in frame.groupby("problem", sort=True):
                parts += _problem_section(problem, group, staged, options)
            parts.append(_provenance_footer(frame, store))
            text = clean_text("\n".join(parts) + "\n")  # a last guard: every part is clean already
            staged.write("report.md", lambda target: target.write_text(text, encoding="utf-8"))
            written = [*staged.names, QUERY_FILE]
            record = {"query": query, "harness_version": distribution_version("gear-harness"), "files": written}
            record_text = json.dumps(record, indent=2) + "\n"  # ASCII: a lone surrogate is escaped, not an error
            staged.write(QUERY_FILE, lambda target: target.write_text(record_text, encoding="utf-8"))
            staged.commit()  # the figures, then report.md, then report.json
    for orphan in _listed_files(previous):
        if orphan not in written:
            (out_dir / orphan).unlink(missing_ok=True)
    return out_dir / "report.md"


@dataclass(frozen=True)
class ReportOptions:
    """How a report shows its rows: the ``error`` column (None: each problem's default), the ``cost``
    columns (the first ranks the cost-to-accuracy table), the error ``targets`` (None: each problem's
    default ones) and the time ``unit`` (name, seconds per unit)."""

    error: str | None = None
    cost: tuple[str, ...] = DEFAULT_COSTS
    targets: tuple[float, ...] | None = None
    unit: tuple[str, float] = TIME_UNITS[1]


def _rows(store: Store, db: str | Path | None, problems: Sequence[str] | None,
          methods: Sequence[str] | None) -> tuple[pd.DataFrame, pd.DataFrame, pd.Series]:
    """The store's rows for ``problems``/``methods``: ``(current, stale, why the stale ones are)``;
    ``ValueError`` when there are none, or none current."""
    frame = store.frame()
    if frame.empty:
        raise ValueError(f"the store {Path(db or DEFAULT_DB)} holds no results; run `gear-harness run` first")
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


def _headline(frame: pd.DataFrame) -> str:
    """How many cells the report shows, how many solved (and of those, how many without measured errors)."""
    ok = int((frame["status"] == "ok").sum())
    unmeasured = int((errors_not_measured(frame) != "").sum())
    counts = f"{ok} ok" if not unmeasured else (
        f"{ok - unmeasured} ok, {unmeasured} ok but errors not measured (see \"Errors not measured\")")
    return (f"{len(frame)} cells: {counts}, {len(frame) - ok} not ok. Errors: see `harness/metrics.py` for the "
            "definitions (err_final and scd as in the IVP Test Set; err_traj on 101 equally spaced times).")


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


def _differing_params(group: pd.DataFrame) -> dict[str, str]:
    """For each parameter set of a problem's rows, the parameters in which the sets differ (``key=value``)."""
    sets = {text: json.loads(text) for text in group["params"].unique()}
    keys = sorted({k for values in sets.values() for k in values})
    varying = [k for k in keys if len({json.dumps(v.get(k), sort_keys=True) for v in sets.values()}) > 1]
    return {text: ", ".join(f"{k}={values.get(k)}" for k in varying) for text, values in sets.items()}


def _glossary(options: ReportOptions) -> list[str]:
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


def _problem_section(problem: str, group: pd.DataFrame, staged: Staged,
                     options: ReportOptions = ReportOptions()) -> list[str]:
    """The markdown of one problem: per parameter set its description, work-precision figure (written to
    ``staged``), summary table, cost-to-accuracy and observed-order tables, the paper's table (the
    pendulum), warnings, rows whose errors were not measured, and rows that are not ok."""
    first = group.iloc[0]
    parts = [f"## {plain(problem)}", ""]
    if isinstance(first.get("problem_citation"), str):
        parts += [f"- **Citation**: {plain(first['problem_citation'])}", ""]
    several = group["params"].nunique() > 1
    labels = _differing_params(group)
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
        slug = problem  # a registry name: already safe in a file name, and unique
        if several:
            slug += "-" + hashlib.sha256(params.encode()).hexdigest()[:8]
        error = options.error or error_column(sub)
        measured = numeric(sub, error).notna().any()
        if not measured:
            parts += [f"No {escape(error)} was measured for these cells: no diagram, cost or order table.", ""]
        parts += _figure(sub, problem, f"wp-{slug}.png", staged, error=error, costs=options.cost)
        parts += [summary_table(sub.sort_values(["method", "rtol", "h"], na_position="last"), options.unit), ""]
        if measured:
            parts += _cost_part(sub, error, options, level)
            parts += _order_part(sub, error, level)
        if problem == "pendulum" and "peak_angle_value" in sub:
            parts += [f"{level}# The paper's Table 1 beside our measurement", "",
                      "The paper's times are from its own (unnamed) 2006 machine; ours are medians on this one. "
                      "Error [%] is |θmax − exact| / exact × 100 with the exact θmax = 2 arcsin(θ'(0)/(2ω0)).", "",
                      paper_table(sub, options.unit), ""]
        if "warnings" in sub and sub["warnings"].notna().any():
            parts += [f"{level}# Warnings raised during the accuracy runs", "", "| method | setting | warnings |",
                      "|---|---|---|"]
            for _, w in sub[sub["warnings"].notna()].iterrows():
                parts.append(f"| {escape(w['method'])} | {escape(w['setting'])} | {escape(w['warnings'])} |")
            parts.append("")
        parts += _unmeasured_part(sub, level)
        parts += _untimed_part(sub, level)
        bad = sub[sub["status"] != "ok"]
        if not bad.empty:
            parts += [f"{level}# Not ok", "", "| method | setting | status | message |", "|---|---|---|---|"]
            for _, b in bad.iterrows():
                parts.append(f"| {escape(b['method'])} | {escape(b['setting'])} | {escape(b['status'])} | "
                             f"{escape(b.get('message'))} |")
            parts.append("")
    return parts


def _cost_part(sub: pd.DataFrame, error: str, options: ReportOptions, level: str) -> list[str]:
    """The cost-to-accuracy table of one parameter set (nothing when it has no error to reach)."""
    targets = options.targets or default_targets(sub, error)
    costs = [c for c in options.cost if numeric(sub, c).notna().any()]
    if not targets or not costs:
        return []
    table = cost_to_accuracy(sub, error, costs, targets)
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
                cells.append(f"n/a (no {c})" if c in r.unknown else "not reached")
            else:  # a count interpolated is still a count: shown whole
                cells.append(_fmt(v / seconds, "g") if c == "wall_median" else str(round(v)))
        rank = "" if r.rank is None or (isinstance(r.rank, float) and math.isnan(r.rank)) else str(int(r.rank))
        lines.append(f"| {short_number(r.target)} | {rank} | {escape(r.method)} | " + " | ".join(cells) +
                     f" | {escape(r.how)} |")
    return lines + [""]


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


def _order_part(sub: pd.DataFrame, error: str, level: str) -> list[str]:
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
        lines.append(f"| {escape(method)} | {slope} | {escape(_nominal_order(method))} | {_fmt(o.h_from)} | "
                     f"{_fmt(o.h_to)} | {o.points} | {o.left_out} |")
    return lines + [""]


def _figure(sub: pd.DataFrame, problem: str, name: str, staged: Staged, *, error: str | None = None,
            costs: Sequence[str] = DEFAULT_COSTS) -> list[str]:
    """The work-precision figure of ``sub`` on ``error`` against ``costs`` written to ``staged`` as
    ``name``, and the markdown showing it (nothing when it has no point to plot)."""
    fig = work_precision_plot(sub, problem, error=error, costs=tuple(costs))
    if fig is None:
        return []
    with closing(fig):
        staged.write(name, lambda target: save_png(fig, target))
    return [f"![work-precision diagram of {escape(problem)}]({name})", ""]


def _untimed_part(sub: pd.DataFrame, level: str) -> list[str]:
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


def _unmeasured_part(sub: pd.DataFrame, level: str) -> list[str]:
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

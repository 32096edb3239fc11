"""The query of a report and whether it may replace another: the names, columns and targets a report
accepts, the query ``report.json`` records, the command that makes it again, and the rule that a report never
silently replaces another.

A query is its problems, methods, title, database, error column, cost columns and error targets
(:func:`report_query`). With neither problems nor methods given, a folder whose ``report.json`` records a query
makes that query again (:func:`resolve_query`). A folder whose ``report.json`` records another query (problems,
methods, database, error, cost or targets), or that holds a report.md and no ``report.json`` (made by an
unknown query), is refused unless the caller replaces it (:func:`check_replace`); the same query regenerates
it. Replacing removes only the files the old report provably wrote (:func:`orphaned_files`: listed in its
``report.json`` with a SHA-256 they still have); the others are kept and named (:class:`KeptFileWarning`).
:func:`gear_harness.report.write_report` applies these; nothing here reads the store.
"""

from __future__ import annotations

import json
import math
import re
import shlex
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from .registry import NAME_PATTERN
from .store import DEFAULT_DB
from .tables import COST_COLUMNS, DEFAULT_COSTS, cost_columns, error_columns
from .text import one_line

RESULTS_DIR = Path("results")


def check_name(name: str) -> str:
    """``name`` if it is a safe folder name under ``results/`` (the registry's name rule, and no "..");
    ``ValueError`` naming it otherwise."""
    if not isinstance(name, str) or not NAME_PATTERN.match(name) or name in {".", ".."} or ".." in name:
        raise ValueError(
            f"report name {name!r} is not allowed: use 1-80 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit (it becomes a folder under results/)"
        )
    return name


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


def check_columns(frame: pd.DataFrame, error: str | None, cost: Sequence[str]) -> None:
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
    previous, _ = previous_report(Path(results_dir) / name)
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


def previous_report(out_dir: Path) -> tuple[dict | None, bool]:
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


def check_replace(out_dir: Path, name: str, query: dict, previous: dict | None, exists: bool,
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


def listed_files(previous: dict | None) -> list[str]:
    """The plain file names (no folder, not hidden) the previous ``report.json`` lists."""
    files = previous.get("files") if previous else None
    if not isinstance(files, list):
        return []
    return [f for f in files if isinstance(f, str) and f and Path(f).name == f and not f.startswith(".")
            and f not in {".", ".."}]


class ReportWarning(UserWarning):
    """Something a report did not do and says so (the command line prints it as one ``note:`` line)."""


class KeptFileWarning(ReportWarning):
    """``--replace`` kept files the previous ``report.json`` lists, naming each and why."""


class FigureWarning(ReportWarning):
    """A figure could not be drawn: the report is written without it, and says why."""


#: why a listed file is kept: its report.json records no hashes at all / none of it / another content
NO_HASHES = "no hash recorded (a report.json from before reports recorded the hashes of their files)"
NOT_WRITTEN = "not written by the report (no hash of it recorded)"
CHANGED = "changed since the report wrote it"
NOT_PLAIN = "not a plain file"


def recorded_hashes(previous: dict | None) -> dict[str, str] | None:
    """The SHA-256 of each file the previous ``report.json`` records (``"sha256"``: name → hex digits);
    None when it records none (a report from before reports recorded them, or an unreadable record)."""
    hashes = previous.get("sha256") if previous else None
    if not isinstance(hashes, dict):
        return None
    return {k: v for k, v in hashes.items() if isinstance(k, str) and isinstance(v, str)}


def orphaned_files(out_dir: Path, previous: dict | None, written: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """The files of the previous report in ``out_dir`` that a new report writing ``written`` leaves behind:
    ``(removable, kept)``. A file is removable only when the report provably wrote it: the previous
    ``report.json`` lists it (:func:`listed_files`) with a SHA-256 (:func:`recorded_hashes`) that the plain
    file there still has. ``kept`` maps each other listed file that exists to why it is kept (a file listed
    without a hash, or with no hashes recorded at all, may be anyone's; a changed one is someone's edit)."""
    from .atomic import file_sha256

    hashes = recorded_hashes(previous)
    removable, kept = [], {}
    for name in listed_files(previous):
        if name in written or name == QUERY_FILE:
            continue
        path = out_dir / name
        if not path.exists() and not path.is_symlink():
            continue
        if path.is_symlink() or not path.is_file():
            kept[name] = NOT_PLAIN
        elif hashes is None:
            kept[name] = NO_HASHES
        elif name not in hashes:
            kept[name] = NOT_WRITTEN
        else:
            try:
                same = file_sha256(path) == hashes[name]
            except OSError as exc:
                kept[name] = f"cannot be read ({exc.strerror or exc})"
                continue
            if same:
                removable.append(name)
            else:
                kept[name] = CHANGED
    return removable, kept


def kept_text(out_dir: Path, kept: dict[str, str]) -> str:
    """One line saying which listed files ``--replace`` kept in ``out_dir`` and why (grouped by reason)."""
    by_reason: dict[str, list[str]] = {}
    for name, reason in sorted(kept.items()):
        by_reason.setdefault(reason, []).append(name)
    reasons = "; ".join(f"{', '.join(one_line(n) for n in names)}: {reason}" for reason, names in by_reason.items())
    plural = "s" if len(kept) != 1 else ""
    return (f"--replace kept {len(kept)} file{plural} in {out_dir} that the old {QUERY_FILE} lists and this report "
            f"does not write ({reasons}); remove {'them' if plural else 'it'} by hand if not needed")

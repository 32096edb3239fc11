"""Markdown reports from the results store: tables, work-precision diagrams, failures, provenance.

A report reads stored rows only; it never runs a solver, and it opens the store read-only (a missing
database is an error, never created). ``write_report(name)`` writes ``results/<name>/report.md``, the
PNG figures beside it, and ``report.json``: the query that made it (problems, methods, title, database),
the harness version and the files written. A report never silently replaces another: a folder whose
``report.json`` records another query (problems, methods or database), or that holds a report.md and no
``report.json`` (made by an unknown query), is refused unless ``replace=True`` (``--replace``); the same
query regenerates it. Replacing removes the figures the old ``report.json`` lists and the new report
does not write, and no other file.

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
import os
import re
import secrets
import shlex
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .export import select
from .figures import closing, numeric, save_png, work_precision_plot
from .fingerprint import CurrentFingerprints, Fingerprints, changed
from .registry import NAME_PATTERN
from .store import DEFAULT_DB, Store
from .text import clean_text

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


def _one_line(text: object) -> str:
    """``text`` as one line of clean text: ``""`` for None or NaN, each run of whitespace (newlines,
    tabs …) one space, then :func:`gear_harness.text.clean_text` (no lone surrogate, NUL or control character)."""
    if text is None or text is pd.NA or (isinstance(text, float) and math.isnan(text)):
        return ""
    return clean_text(re.sub(r"\s+", " ", str(text))).strip()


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
    """Foreign text safe inside a markdown table cell: one line, clean (see :func:`_one_line`), with no
    pipe, HTML, code span, link, image or live scheme (see :func:`_inert`); cut at ``limit`` characters
    of the text (None: never) with "…". ``""`` for None or NaN."""
    s = _one_line(text)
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


class _Staged:
    """Files written under temporary names in one folder, put in place together.

    :meth:`write` writes one file to a new temporary name beside its own (``.<name>.<random>.tmp``,
    created with the usual permissions); :meth:`commit` puts each onto its name with ``os.replace``, in
    the order written. Leaving the ``with`` block removes every temporary file not yet put in place: a
    failure before or during the commit leaves the folder's other files as they were, and no temporary
    file."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._pending: list[tuple[Path, Path]] = []
        #: the names of the files written so far, in order
        self.names: list[str] = []

    def __enter__(self) -> _Staged:
        return self

    def __exit__(self, *exc: object) -> None:
        for temp, _ in self._pending:
            temp.unlink(missing_ok=True)
        self._pending = []

    def write(self, name: str, write: Callable[[Path], object]) -> None:
        """Call ``write(temporary_path)`` to make the file ``name`` (flushed to disk afterwards)."""
        temp = self._new_temp(name)
        self._pending.append((temp, self.folder / name))
        self.names.append(name)
        write(temp)
        fd = os.open(temp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def commit(self) -> None:
        """Put every file written in place, in the order written."""
        while self._pending:
            temp, final = self._pending[0]
            os.replace(temp, final)
            self._pending.pop(0)

    def _new_temp(self, name: str) -> Path:
        while True:
            temp = self.folder / f".{name}.{secrets.token_hex(4)}.tmp"
            try:
                os.close(os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            except FileExistsError:
                continue
            return temp


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Make the file ``path`` with ``write(temporary_path)``, then put it in place with ``os.replace``: a
    failure leaves an older file at ``path`` untouched, and no temporary file. Returns ``path``."""
    path = Path(path)
    with _Staged(path.parent) as staged:
        staged.write(path.name, write)
        staged.commit()
    return path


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
    ("nfev", "nfev", None),
    ("njev", "njev", None),
    ("nlu", "nlu", None),
    ("nsteps", "nsteps", None),
    ("nreject", "nreject", None),
    ("wall_median [ms]", "wall_median_ms", "g"),
    ("IQR [ms]", "wall_iqr_ms", "g"),
    ("repeats", "repeats", None),
)


#: the error columns that need the reference: "n/a" in the summary of a row whose errors were not measured
REFERENCE_ERROR_COLUMNS = ("scd", "err_final", "err_traj")
#: the status shown for a row that solved but whose errors against the reference were not measured
UNMEASURED_STATUS = "ok, errors not measured"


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


def summary_table(frame: pd.DataFrame) -> str:
    """The summary table of one problem as markdown (``DataFrame.to_markdown``). A row whose errors were
    not measured (:func:`errors_not_measured`) has the status "ok, errors not measured" and "n/a" in the
    error columns that need the reference."""
    frame = frame.copy()
    unmeasured = errors_not_measured(frame) != ""
    if unmeasured.any():
        frame["status"] = frame["status"].where(~unmeasured, UNMEASURED_STATUS)
        for column in REFERENCE_ERROR_COLUMNS:
            values = frame[column].astype(object) if column in frame else pd.Series(None, index=frame.index)
            frame[column] = values.where(~unmeasured, "n/a")
    frame["wall_median_ms"] = numeric(frame, "wall_median") * 1e3
    frame["wall_iqr_ms"] = numeric(frame, "wall_iqr") * 1e3
    # a computed or published reference has an error of its own: an error below it is not "exact"
    flags = frame["at_reference_accuracy"] if "at_reference_accuracy" in frame else [None] * len(frame)
    frame["at_ref"] = ["yes" if isinstance(v, (bool, np.bool_)) and v else "" for v in flags]
    columns = [c for c in SUMMARY_COLUMNS if c[1] != "at_ref" or (frame["at_ref"] == "yes").any()]
    qois = sorted(c[: -len("_pct_err")] for c in frame.columns if c.endswith("_pct_err") and frame[c].notna().any())
    for q in qois:
        columns.insert(6, (f"{escape(q)} error [%]", f"{q}_pct_err", "e"))
        columns.insert(6, (escape(q), f"{q}_value", "full"))
    table = {}
    for title, column, kind in columns:
        values = frame[column] if column in frame else pd.Series([None] * len(frame), index=frame.index)
        if kind == "full":
            table[title] = [f"{v:.13f}" if isinstance(v, float) and math.isfinite(v) else "" for v in values]
        elif kind is None and column in ("nfev", "njev", "nlu", "nsteps", "nreject", "repeats"):
            table[title] = [_fmt(int(v)) if isinstance(v, (int, float)) and math.isfinite(v) else "" for v in values]
        else:
            table[title] = [_fmt(v, kind or "g") for v in values]
    return pd.DataFrame(table).to_markdown(index=False, disable_numparse=True)


def paper_table(frame: pd.DataFrame) -> str:
    """The paper's Table 1 beside our measurement of the pendulum at the paper's step 0.001 s (and the
    adaptive methods at their tightest tolerance)."""
    lines = ["| source | method | step / tolerance | time [s] | maximum angle [rad] | error [%] |",
             "|---|---|---|---|---|---|"]
    for method, step, seconds, angle, pct in PAPER_TABLE_1:
        lines.append(f"| paper (as printed) | {method} | h={step:g} | {seconds:g} | {angle:.10f} | {pct:.2e} |")
    ok = frame[frame["status"] == "ok"]
    fixed = ok[numeric(ok, "h").sub(0.001).abs() < 1e-12]
    adaptive = ok[numeric(ok, "rtol").notna()]
    if not adaptive.empty:
        tightest = numeric(adaptive, "rtol").min()
        adaptive = adaptive[numeric(adaptive, "rtol") == tightest]
    for _, row in pd.concat([fixed, adaptive]).iterrows():
        lines.append(
            f"| measured | {escape(row['method'])} | {escape(row['setting'])} | {_fmt(row.get('wall_median'), 'e')} | "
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
    return sorted({float(v) for v in pd.tonumeric(values, errors="coerce") if math.isfinite(v)}, reverse=True)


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


def _provenance_footer(frame: pd.DataFrame, store: Store) -> str:
    prov = store.provenance()
    runs = sorted({int(r) for r in frame["run_id"].dropna()})
    lines = ["## Provenance", "", "| run | started rows | harness | git commit | Python | NumPy | SciPy | "
             "scikits.odes | SUNDIALS | CPU |", "|---|---|---|---|---|---|---|---|---|---|"]
    for rid in runs:
        p = prov.get(rid, {})
        n = int((frame["run_id"] == rid).sum())
        cells = [p.get(k) for k in ("harness_version", "git_commit", "python", "numpy", "scipy", "scikits_odes",
                                    "sundials", "cpu")]
        lines.append(f"| {rid} | {n} | " + " | ".join(escape(c) for c in cells) + " |")
    lines += distribution_table(frame)
    lines += ["", "Timings: wall time by `time.perf_counter`, median of the repeats after one warm-up, "
              "garbage collector off while timed; errors from a separate accuracy run."]
    return "\n".join(lines)


#: the file beside report.md that records the query that made the report
QUERY_FILE = "report.json"
#: the parts of a query that decide whether a report may regenerate another (the title may change)
QUERY_KEYS = ("problems", "methods", "db")


def report_query(name: str, db: str | Path | None = None, problems: Sequence[str] | None = None,
                 methods: Sequence[str] | None = None, title: str | None = None) -> dict:
    """The query of a report as ``report.json`` records it: problems as given and methods, each sorted
    (None: all), the title, and the database as given (or the default)."""
    return {"name": name, "problems": sorted(problems) if problems else None,
            "methods": sorted(methods) if methods else None, "title": title,
            "db": str(db) if db else str(DEFAULT_DB)}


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
    return _one_line(shlex.join(words))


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
) -> Path:
    """Write ``<results_dir>/<name>/report.md``, its figures and ``report.json`` (the query) from the rows
    in the store; returns the path of the markdown file. ``problems``/``methods`` restrict the rows used.

    ``ValueError`` when the folder holds a report made by another query (problems, methods or database;
    or an unknown one: a report.md with no ``report.json``), unless ``replace``: then the figures the
    old ``report.json`` lists that this report does not write are removed."""
    from .provenance import _version

    check_name(name)
    out_dir = Path(results_dir) / name
    query = report_query(name, db, problems, methods, title)
    previous, exists = _previous_report(out_dir)
    _check_replace(out_dir, name, query, previous, exists, replace)
    with Store(db or DEFAULT_DB, readonly=True) as store:
        frame, old, reasons = _rows(store, db, problems, methods)
        out_dir.mkdir(parents=True, exist_ok=True)
        with _Staged(out_dir) as staged:
            parts = [f"# {plain(title or 'gear-harness report: ' + name)}", "",
                     f"Made by: {_code_span(report_command(query))}", "", _headline(frame), ""]
            if not old.empty:
                parts += _stale_section(old, reasons, db)
            for problem, group in frame.groupby("problem", sort=True):
                parts += _problem_section(problem, group, staged)
            parts.append(_provenance_footer(frame, store))
            text = clean_text("\n".join(parts) + "\n")  # a last guard: every part is clean already
            staged.write("report.md", lambda target: target.write_text(text, encoding="utf-8"))
            written = [*staged.names, QUERY_FILE]
            record = {"query": query, "harness_version": _version("gear-harness"), "files": written}
            record_text = json.dumps(record, indent=2) + "\n"  # ASCII: a lone surrogate is escaped, not an error
            staged.write(QUERY_FILE, lambda target: target.write_text(record_text, encoding="utf-8"))
            staged.commit()  # the figures, then report.md, then report.json
    for orphan in _listed_files(previous):
        if orphan not in written:
            (out_dir / orphan).unlink(missing_ok=True)
    return out_dir / "report.md"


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


def _problem_section(problem: str, group: pd.DataFrame, staged: _Staged) -> list[str]:
    """The markdown of one problem: per parameter set its description, work-precision figure (written to
    ``staged``), summary table, the paper's table (the pendulum), warnings, rows whose errors were not
    measured, and rows that are not ok."""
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
        parts += _figure(sub, problem, f"wp-{slug}.png", staged)
        parts += [summary_table(sub.sort_values(["method", "rtol", "h"], na_position="last")), ""]
        if problem == "pendulum" and "peak_angle_value" in sub:
            parts += [f"{level}# The paper's Table 1 beside our measurement", "",
                      "The paper's times are from its own (unnamed) 2006 machine; ours are medians on this one. "
                      "Error [%] is |θmax − exact| / exact × 100 with the exact θmax = 2 arcsin(θ'(0)/(2ω0)).", "",
                      paper_table(sub), ""]
        if "warnings" in sub and sub["warnings"].notna().any():
            parts += [f"{level}# Warnings raised during the accuracy runs", "", "| method | setting | warnings |",
                      "|---|---|---|"]
            for _, w in sub[sub["warnings"].notna()].iterrows():
                parts.append(f"| {escape(w['method'])} | {escape(w['setting'])} | {escape(w['warnings'])} |")
            parts.append("")
        parts += _unmeasured_part(sub, level)
        bad = sub[sub["status"] != "ok"]
        if not bad.empty:
            parts += [f"{level}# Not ok", "", "| method | setting | status | message |", "|---|---|---|---|"]
            for _, b in bad.iterrows():
                parts.append(f"| {escape(b['method'])} | {escape(b['setting'])} | {escape(b['status'])} | "
                             f"{escape(b.get('message'))} |")
            parts.append("")
    return parts


def _figure(sub: pd.DataFrame, problem: str, name: str, staged: _Staged) -> list[str]:
    """The work-precision figure of ``sub`` written to ``staged`` as ``name``, and the markdown showing it
    (nothing when it has no point to plot)."""
    fig = work_precision_plot(sub, problem)
    if fig is None:
        return []
    with closing(fig):
        staged.write(name, lambda target: save_png(fig, target))
    return [f"![work-precision diagram of {escape(problem)}]({name})", ""]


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

"""The commands that read the stored rows and write files: ``gear-harness report`` (results/<name>/report.md,
:mod:`gear_harness.report`) and ``gear-harness export`` (CSV, JSON or Parquet, :mod:`gear_harness.export`).

A place these cannot write to (``--out ''``, a folder where a file is wanted, ``results/<name>`` a file, a folder
the system refuses files in) is bad input: one line naming it, exit 2, checked before the store is read and
nothing written (:func:`check_out`, :func:`gear_harness.report.check_output_folder`). What a report leaves
undone and says (:class:`gear_harness.report.ReportWarning`: files ``--replace`` kept, a figure left out) is one
``gear-harness: note:`` line each on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from .checks import EXIT_FAILED, PROG, BadInput, check_db, check_names, error, one_line

if TYPE_CHECKING:
    import pandas as pd


def _check_selection(args: argparse.Namespace) -> None:
    """``--db`` and the ``-p``/``-m`` names of a command that reads stored rows (report, export)."""
    check_db(args.db)
    check_names(args.problem or (), args.method or ())


def check_out(out: str) -> Path:
    """``--out`` as a path a file can be written to (:func:`gear_harness.atomic.check_file_target`);
    :class:`BadInput` naming it otherwise."""
    from ..atomic import TargetError, check_file_target

    try:
        return check_file_target(out, "--out")
    except TargetError as exc:
        raise BadInput(str(exc)) from None


def note(message: str) -> None:
    """Print ``gear-harness: note: <message>`` (one line) on stderr."""
    print(f"{PROG}: note: {one_line(message)}", file=sys.stderr)


@contextlib.contextmanager
def report_notes():
    """A context in which each :class:`gear_harness.report.ReportWarning` is printed as a :func:`note` when
    it ends, however it ends (every other warning shown as it would have been)."""
    from ..report import ReportWarning

    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ReportWarning)
            yield
    finally:  # a report that fails after a note still prints it
        for w in caught:
            if issubclass(w.category, ReportWarning):
                note(str(w.message))
            else:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)


#: how a query part the query leaves at its default reads in a refusal
_DEFAULT_TEXT = {"problems": "all", "methods": "all", "error": "each problem's default",
                 "cost": "the default (wall_median, nfev)", "targets": "the default"}


def query_differences(old: dict, query: dict) -> list[str]:
    """What ``query`` asks that differs from the recorded query ``old`` (``report.json``'s), one text per part
    of :data:`~gear_harness.report_query.QUERY_KEYS`: ``"error err_final here, each problem's default in the
    recorded report"``."""
    from ..report_query import QUERY_KEYS

    def shown(key: str, value: object) -> str:
        if value is None:
            return _DEFAULT_TEXT.get(key, "none")
        return ", ".join(map(str, value)) if isinstance(value, list) else str(value)

    return [f"{key} {shown(key, query[key])} here, {shown(key, old.get(key))} in the recorded report"
            for key in QUERY_KEYS if old.get(key) != query[key]]


def replace_refusal(name: str, query: dict, replace: bool) -> str | None:
    """Why ``gear-harness report`` refuses to write ``query`` into results/<name>/ (a report of another query
    is there and not ``replace``: :func:`gear_harness.report_query.check_replace`), starting with what differs
    (:func:`query_differences`); None when it may write there. Checked before the command says anything
    else, so that a refusal is never preceded by an announcement of the report it will not make."""
    from ..report import RESULTS_DIR
    from ..report_query import QUERY_FILE, check_replace, previous_report

    folder = RESULTS_DIR / name
    previous, exists = previous_report(folder)
    try:
        check_replace(folder, name, query, previous, exists, replace)
    except ValueError as exc:
        if previous is None:  # an unknown query: the message says so, there is nothing to compare
            return str(exc)
        differs = "; ".join(query_differences(previous["query"], query))
        return f"this query differs from the one recorded in {folder / QUERY_FILE}: {differs}. {exc}"
    return None


def report_command(args: argparse.Namespace) -> int:
    """``gear-harness report``: the report of the query (the one recorded in results/<name>/report.json when
    neither -p nor -m is given); bad options exit 2, a report that cannot be made (no rows, another query's
    folder) exits 1; a folder that cannot take the report (see :func:`gear_harness.report.check_output_folder`)
    exits 2 with one line naming it, before the store is read, and so does one the system refuses the files
    in (permissions, a full disk)."""
    from .. import report
    from ..studies.table1 import REPORT_SECTIONS

    try:
        report.check_name(args.name)
        report.check_options(args.error, args.cost, args.targets)
        report.check_output_folder(report.RESULTS_DIR / args.name)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    _check_selection(args)
    options = {"error": args.error, "cost": args.cost, "targets": args.targets}
    query, recorded = report.resolve_query(args.name, args.db, args.problem, args.method, args.title, **options)
    refusal = replace_refusal(args.name, query, getattr(args, "replace", False))
    if refusal is not None:  # said before anything else, the announcement below included
        return error(refusal, EXIT_FAILED)
    if recorded:
        print(f"no -p/-m given: making the query recorded in {report.RESULTS_DIR / args.name / report.QUERY_FILE} "
              f"again ({one_line(report.report_command(query))}); give -p or -m to choose other rows")
    try:
        with report_notes():
            path = report.write_report(args.name, db=args.db, problems=args.problem, methods=args.method,
                                       title=args.title, replace=getattr(args, "replace", False),
                                       sections=REPORT_SECTIONS, **options)
    except (report.ReportOptionError, report.TargetError) as exc:  # a column the rows lack, a bad folder
        raise BadInput(str(exc)) from None
    except OSError as exc:  # the system refuses the files (permissions, a full disk): the old report is whole
        folder = report.RESULTS_DIR / args.name
        if exc.filename is not None and Path(str(exc.filename)).resolve().parent != folder.resolve():
            raise  # not a file of the report: the command line's last resort says what it is
        raise BadInput(f"cannot write the report to {str(folder)!r}: {exc.strerror or type(exc).__name__}; the "
                       "previous report there is unchanged") from None
    except ValueError as exc:  # no rows (an empty store, a filter that matches none, all stale), another report
        return error(str(exc), EXIT_FAILED)
    print(f"wrote {path}")
    return 0


def export_command(args: argparse.Namespace) -> int:
    """``gear-harness export``: the stored rows of the selection to ``--out`` (:func:`load_table`:
    a results database's cells, or a sweep store's points, one row each with its sweep's spec); exit 1 when there
    are none, 2 (one line naming it, nothing written) when ``--out`` cannot take a file (:func:`check_out`) or the
    system refuses to write it."""
    from .. import export

    out = check_out(args.out)
    _check_selection(args)
    if args.format == "parquet":
        try:
            export.parquet_engine()
        except export.ExportUnavailable as exc:
            raise BadInput(str(exc)) from None
    frame = load_table(args.db, problems=args.problem, methods=args.method)
    sweeps = frame.attrs.get("kind") == "sweep store"
    if frame.empty:
        return error(f"no stored {'points' if sweeps else 'results'} in {args.db or 'results/harness.sqlite'} for "
                     f"problems={args.problem!r}, methods={args.method!r}; nothing written", EXIT_FAILED)
    try:
        check_out(args.out)  # again: the folders may have changed while the rows were read
        path = export.export(frame, out, args.format)
    except OSError as exc:  # a folder that cannot be made, or refuses the file (permissions, a full disk)
        raise BadInput(f"--out {args.out!r} cannot be written: {exc.strerror or type(exc).__name__}") from None
    if sweeps:
        count = frame["sweep_id"].nunique()
        print(f"wrote {len(frame)} rows (points of {count} sweep{'s' if count != 1 else ''}) to {path}")
    else:
        print(f"wrote {len(frame)} rows to {path}")
    return 0


def load_table(db: str | os.PathLike | None = None, problems: Sequence[str] | None = None,
               methods: Sequence[str] | None = None) -> pd.DataFrame:
    """What ``gear-harness export`` writes: :func:`gear_harness.export.load` of a results database (default
    ``results/harness.sqlite``), :func:`gear_harness.studies.sweep_store.load_sweep_points` of a sweep store,
    whichever ``db`` is; the frame's
    ``attrs["kind"]`` names which (``"results database"`` or ``"sweep store"``). A missing file is a
    :class:`gear_harness.sqlite_file.StoreError` naming it as a sweep store when it is called ``sweeps.sqlite``, as
    a results database otherwise."""
    from ..export import select
    from ..sqlite_file import open_readonly
    from ..store import DEFAULT_DB, Store
    from ..studies.sweep_store import SweepStore

    path = Path(DEFAULT_DB if db is None else db)
    # a file of either kind opens as what it is; a missing one is named as the kind its name says
    kinds = (SweepStore, Store) if path.name == SweepStore.KIND.file_name else (Store, SweepStore)
    with open_readonly(path, kinds) as store:
        kind = store.KIND.name
        frame = store.points_frame() if isinstance(store, SweepStore) else store.frame()
    frame = select(frame, problems, methods).reset_index(drop=True)
    frame.attrs["kind"] = kind
    return frame

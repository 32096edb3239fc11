"""The commands that read the stored rows and write files: ``gear-harness report`` (results/<name>/report.md,
:mod:`gear_harness.report`) and ``gear-harness export`` (CSV, JSON or Parquet, :mod:`gear_harness.export`)."""

from __future__ import annotations

import argparse

from .checks import EXIT_FAILED, BadInput, check_db, check_names, error, one_line


def _check_selection(args: argparse.Namespace) -> None:
    """``--db`` and the ``-p``/``-m`` names of a command that reads stored rows (report, export)."""
    check_db(args.db)
    check_names(args.problem or (), args.method or ())


def report_command(args: argparse.Namespace) -> int:
    """``gear-harness report``: the report of the query (the one recorded in results/<name>/report.json when
    neither -p nor -m is given); bad options exit 2, a report that cannot be made (no rows, another query's
    folder) exits 1."""
    from .. import report
    from ..studies.table1 import REPORT_SECTIONS

    try:
        report.check_name(args.name)
        report.check_options(args.error, args.cost, args.targets)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    _check_selection(args)
    options = {"error": args.error, "cost": args.cost, "targets": args.targets}
    query, recorded = report.resolve_query(args.name, args.db, args.problem, args.method, args.title, **options)
    if recorded:
        print(f"no -p/-m given: making the query recorded in {report.RESULTS_DIR / args.name / report.QUERY_FILE} "
              f"again ({one_line(report.report_command(query))}); give -p or -m to choose other rows")
    try:
        path = report.write_report(args.name, db=args.db, problems=args.problem, methods=args.method,
                                   title=args.title, replace=getattr(args, "replace", False),
                                   sections=REPORT_SECTIONS, **options)
    except report.ReportOptionError as exc:  # a column the selected rows do not hold
        raise BadInput(str(exc)) from None
    except ValueError as exc:  # no rows (an empty store, a filter that matches none, all stale), another report
        return error(str(exc), EXIT_FAILED)
    print(f"wrote {path}")
    return 0


def export_command(args: argparse.Namespace) -> int:
    """``gear-harness export``: the stored rows of the selection to ``--out``; exit 1 when there are none."""
    from .. import export

    _check_selection(args)
    if args.format == "parquet":
        try:
            export.parquet_engine()
        except export.ExportUnavailable as exc:
            raise BadInput(str(exc)) from None
    frame = export.load(args.db, problems=args.problem, methods=args.method)
    if frame.empty:
        return error(f"no stored results in {args.db or 'results/harness.sqlite'} for problems={args.problem!r}, "
                     f"methods={args.method!r}; nothing written", EXIT_FAILED)
    path = export.export(frame, args.out, args.format)
    print(f"wrote {len(frame)} rows to {path}")
    return 0

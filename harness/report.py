"""Markdown reports from the results store: tables, work-precision diagrams, failures, provenance.

A report reads stored rows only; it never runs a solver. ``write_report(name)`` writes
``results/<name>/report.md`` and the PNG figures beside it.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import shlex
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .fingerprint import CurrentFingerprints, Fingerprints, changed
from .registry import NAME_PATTERN, parse_spec
from .store import DEFAULT_DB, Store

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


def escape(text: object) -> str:
    """Text safe inside a markdown table cell: no pipes, newlines, HTML or backtick runs."""
    s = "" if text is None or (isinstance(text, float) and math.isnan(text)) else str(text)
    s = s.replace("\\", "\\\\").replace("|", "\\|").replace("`", "\\`")
    s = s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    s = re.sub(r"[\r\n\t]+", " ", s).strip()
    return s[:300] + ("…" if len(s) > 300 else "")


def plain(text: object) -> str:
    """Text safe as a markdown heading or list item: one line, no HTML."""
    s = "" if text is None else str(text)
    s = s.replace("<", "&lt;").replace(">", "&gt;")
    return re.sub(r"\s+", " ", s).strip()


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


def error_column(frame: pd.DataFrame) -> str:
    """The error a problem's diagrams plot: the trajectory error where there is one, else err_final."""
    if "err_traj" in frame and frame["err_traj"].notna().any():
        return "err_traj"
    return "err_final"


def _numeric(frame: pd.DataFrame, column: str) -> pd.Series:
    if column not in frame:
        return pd.Series(np.nan, index=frame.index)
    return pd.to_numeric(frame[column], errors="coerce")


def work_precision_figure(frame: pd.DataFrame, problem: str, path: Path) -> Path | None:
    """Error vs median wall time and error vs nfev, log-log, one line per method, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = frame[frame["status"] == "ok"].copy()
    err = error_column(ok) if not ok.empty else "err_final"
    ok["_err"] = _numeric(ok, err)
    ok["_wall"] = _numeric(ok, "wall_median")
    ok["_nfev"] = _numeric(ok, "nfev")
    ok = ok[(ok["_err"] > 0) & np.isfinite(ok["_err"])]
    if ok.empty:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    markers = "os^vD<>pPX*h"
    colors = plt.cm.tab20.colors[::2] + plt.cm.tab20.colors[1::2]  # 10 strong colours, then 10 light ones
    for i, (method, group) in enumerate(sorted(ok.groupby("method"), key=lambda kv: kv[0])):
        group = group.sort_values(["rtol", "h"], ascending=False)  # along the tolerance or step axis
        style = dict(marker=markers[i % len(markers)], color=colors[i % len(colors)], label=method,
                     linestyle="-" if len(group) > 1 else "none")
        axes[0].loglog(group["_wall"], group["_err"], **style)
        axes[1].loglog(group["_nfev"], group["_err"], **style)
    axes[0].set_xlabel("median wall time per solve [s]")
    axes[1].set_xlabel("right-hand side evaluations (nfev)")
    for ax in axes:
        ax.set_ylabel(f"error ({err})")
        ax.grid(True, which="both", alpha=0.3)
    axes[1].legend(fontsize=8, loc="best")
    fig.suptitle(f"{problem}: work-precision (lower left is better)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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


def summary_table(frame: pd.DataFrame) -> str:
    """The summary table of one problem as markdown (``DataFrame.to_markdown``)."""
    frame = frame.copy()
    frame["wall_median_ms"] = _numeric(frame, "wall_median") * 1e3
    frame["wall_iqr_ms"] = _numeric(frame, "wall_iqr") * 1e3
    # a computed or published reference has an error of its own: an error below it is not "exact"
    flags = frame["at_reference_accuracy"] if "at_reference_accuracy" in frame else [None] * len(frame)
    frame["at_ref"] = ["yes" if isinstance(v, (bool, np.bool_)) and v else "" for v in flags]
    columns = [c for c in SUMMARY_COLUMNS if c[1] != "at_ref" or (frame["at_ref"] == "yes").any()]
    qois = sorted(c[: -len("_pct_err")] for c in frame.columns if c.endswith("_pct_err") and frame[c].notna().any())
    for q in qois:
        columns.insert(6, (f"{q} error [%]", f"{q}_pct_err", "e"))
        columns.insert(6, (q, f"{q}_value", "full"))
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
    fixed = ok[_numeric(ok, "h").sub(0.001).abs() < 1e-12]
    adaptive = ok[_numeric(ok, "rtol").notna()]
    if not adaptive.empty:
        tightest = _numeric(adaptive, "rtol").min()
        adaptive = adaptive[_numeric(adaptive, "rtol") == tightest]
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
    when it is current: the runner's rule (:func:`harness.fingerprint.changed`), so a resumed run computes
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
    """A parameter value as :meth:`harness.core.Parameter.coerce` reads it back exactly."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def _numbers(values: pd.Series) -> list[float]:
    return sorted({float(v) for v in pd.to_numeric(values, errors="coerce") if math.isfinite(v)}, reverse=True)


def rerun_commands(rows: pd.DataFrame, db: str | Path | None = None) -> list[str]:
    """``gear-harness run`` commands that compute ``rows`` (stale ones) again: one per problem with its
    parameters, atol, tolerances and steps, naming the methods that share them."""
    groups: dict[tuple, list[str]] = {}
    rows = rows.assign(_atol=_numeric(rows, "atol"))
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
    lines += ["", "Timings: wall time by `time.perf_counter`, median of the repeats after one warm-up, "
              "garbage collector off while timed; errors from a separate accuracy run."]
    return "\n".join(lines)


def write_report(
    name: str,
    db: str | Path | None = None,
    problems: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    title: str | None = None,
    results_dir: str | Path = RESULTS_DIR,
) -> Path:
    """Write ``<results_dir>/<name>/report.md`` and its figures from the rows in the store; returns the
    path of the markdown file. ``problems``/``methods`` restrict the rows used."""
    check_name(name)
    out_dir = Path(results_dir) / name
    with Store(db or DEFAULT_DB) as store:
        frame = store.frame()
        if frame.empty:
            raise ValueError(f"the store {Path(db or DEFAULT_DB)} holds no results; run `gear-harness run` first")
        if problems:
            frame = frame[frame["problem"].isin([parse_spec(spec)[0] for spec in problems])]
        if methods:
            frame = frame[frame["method"].isin(methods)]
        if frame.empty:
            raise ValueError(f"no stored results for problems={problems!r}, methods={methods!r}")
        reasons = stale_reasons(frame)
        stale = reasons != ""
        old, frame = frame[stale], frame[~stale]
        if frame.empty:
            raise ValueError(f"all {len(old)} matching rows are stale (their problem, method or reference has "
                             "changed since); these commands compute them again: "
                             + "; ".join(rerun_commands(old, db)))
        out_dir.mkdir(parents=True, exist_ok=True)
        parts = [f"# {plain(title or 'gear-harness report: ' + name)}", ""]
        parts += [f"{len(frame)} cells: {int((frame['status'] == 'ok').sum())} ok, "
                  f"{int((frame['status'] != 'ok').sum())} not ok. Errors: see `harness/metrics.py` for the "
                  "definitions (err_final and scd as in the IVP Test Set; err_traj on 101 equally spaced times).", ""]
        if not old.empty:
            parts += _stale_section(old, reasons[stale], db)
        for problem, group in frame.groupby("problem", sort=True):
            parts += _problem_section(problem, group, out_dir)
        parts.append(_provenance_footer(frame, store))
    path = out_dir / "report.md"
    path.write_text("\n".join(parts) + "\n")
    return path


def _stale_section(old: pd.DataFrame, reasons: pd.Series, db: str | Path | None) -> list[str]:
    """What is left out as stale, why, and the commands that compute it again."""
    table = (old.assign(changed=reasons).groupby(["problem", "method", "changed"], sort=True).size()
             .reset_index(name="rows"))
    parts = [f"{len(old)} stored rows are left out as stale: their problem, method or reference changed after "
             "they were computed (see `harness/fingerprint.py`). These commands compute them again, and the "
             "next report shows them (from Python, `harness.run` with the same problems, methods, tolerances "
             "and steps does the same):", ""]
    parts += [f"    {command}" for command in rerun_commands(old, db)]
    parts += [""] + [f"- {plain(r.problem)} / {plain(r.method)}: {r.rows} row{'s' if r.rows != 1 else ''}, "
                     f"changed: {plain(r.changed)}" for r in table.itertuples()]
    return parts + [""]


def _differing_params(group: pd.DataFrame) -> dict[str, str]:
    """For each parameter set of a problem's rows, the parameters in which the sets differ (``key=value``)."""
    sets = {text: json.loads(text) for text in group["params"].unique()}
    keys = sorted({k for values in sets.values() for k in values})
    varying = [k for k in keys if len({json.dumps(v.get(k), sort_keys=True) for v in sets.values()}) > 1]
    return {text: ", ".join(f"{k}={values.get(k)}" for k in varying) for text, values in sets.items()}


def _problem_section(problem: str, group: pd.DataFrame, out_dir: Path) -> list[str]:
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
        figure = work_precision_figure(sub, problem, out_dir / f"wp-{slug}.png")
        if figure is not None:
            parts += [f"![work-precision diagram of {escape(problem)}]({figure.name})", ""]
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
        bad = sub[sub["status"] != "ok"]
        if not bad.empty:
            parts += [f"{level}# Not ok", "", "| method | setting | status | message |", "|---|---|---|---|"]
            for _, b in bad.iterrows():
                parts.append(f"| {escape(b['method'])} | {escape(b['setting'])} | {escape(b['status'])} | "
                             f"{escape(b.get('message'))} |")
            parts.append("")
    return parts

"""Figures of a report: work-precision diagrams (matplotlib, Agg backend, PNG).

A figure is a matplotlib Figure made from stored rows only; :mod:`gear_harness.report` writes it
(atomically) beside the report. Nothing here reads the store or the registry.
"""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import numpy as np
import pandas as pd

from .text import clean_text


def _one_line(text: object) -> str:
    """``text`` as one line of clean text (a label): each run of whitespace one space."""
    if text is None or (isinstance(text, float) and np.isnan(text)):
        return ""
    return clean_text(re.sub(r"\s+", " ", str(text))).strip()


def error_column(frame: pd.DataFrame) -> str:
    """The error a problem's diagrams plot: the trajectory error where there is one, else err_final."""
    if "err_traj" in frame and frame["err_traj"].notna().any():
        return "err_traj"
    return "err_final"


def numeric(frame: pd.DataFrame, column: str) -> pd.Series:
    """``frame[column]`` as floats (NaN where not a number, all NaN when there is no such column)."""
    if column not in frame:
        return pd.Series(np.nan, index=frame.index)
    return pd.to_numeric(frame[column], errors="coerce")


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


def work_precision_plot(frame: pd.DataFrame, problem: str):
    """The work-precision figure of ``frame`` (a matplotlib Figure), or None when no ok row has a
    positive error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = frame[frame["status"] == "ok"].copy()
    err = error_column(ok) if not ok.empty else "err_final"
    ok["_err"] = numeric(ok, err)
    ok["_wall"] = numeric(ok, "wall_median")
    ok["_nfev"] = numeric(ok, "nfev")
    ok = ok[(ok["_err"] > 0) & np.isfinite(ok["_err"])]
    if ok.empty:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    markers = "os^vD<>pPX*h"
    colors = plt.cm.tab20.colors[::2] + plt.cm.tab20.colors[1::2]  # 10 strong colours, then 10 light ones
    for i, (method, group) in enumerate(sorted(ok.groupby("method"), key=lambda kv: kv[0])):
        group = group.sort_values(["rtol", "h"], ascending=False)  # along the tolerance or step axis
        style = dict(marker=markers[i % len(markers)], color=colors[i % len(colors)], label=_one_line(method),
                     linestyle="-" if len(group) > 1 else "none")
        axes[0].loglog(group["_wall"], group["_err"], **style)
        axes[1].loglog(group["_nfev"], group["_err"], **style)
    axes[0].set_xlabel("median wall time per solve [s]")
    axes[1].set_xlabel("right-hand side evaluations (nfev)")
    for ax in axes:
        ax.set_ylabel(f"error ({err})")
        ax.grid(True, which="both", alpha=0.3)
    axes[1].legend(fontsize=8, loc="best")
    fig.suptitle(f"{_one_line(problem)}: work-precision (lower left is better)")
    return fig

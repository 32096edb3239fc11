"""The study ``wang-wen-2006``: Wang & Wen (2006) reproduced whole, and each of its claims put to the test.

Y. X. Wang, J. M. Wen, "Gear method for solving differential equations of gear systems", J. Phys.: Conf.
Ser. 48 (2006) 143–148. The paper compares four methods on a nonlinear pendulum (its Table 1, sec. 4.1),
shows the steady state of a spur gear pair (its eq. 9, Figure 3, sec. 4.2) and claims that Gear's method
(BDF) is more precise and more efficient than the others, solves stiff equations they cannot, changes step
and order automatically and suits large systems.

:data:`WANG_WEN_2006` runs five stages (:data:`STAGES`): the pendulum with every built-in method (the
paper's four rows among them, every k of the k-step Gear formula); the gear pair with both backlash
models; two stiff problems of the IVP Test Set; and a large sparse problem. :func:`write` turns their
stored rows into ``results/wang-wen-2006/report.md``, its findings first: the verdict table, Table 1 beside
ours, Figure 3 and a summary of each stage (the fastest method per problem at each error target and rtol, a
ranking over the stage's problems and a recommendation, :mod:`gear_harness.report_summary`); then the details
they rest on: what was run, the work-precision diagrams and cost-to-accuracy tables, the step and order of
Gear along two solutions, the large problem's time and memory, and every row. Every verdict is computed from
the rows by the rules of :mod:`gear_harness.studies.verdicts`, stated beside it, and those that rest on times
are recomputed on resampled timings; nothing in the report is written by hand, so another machine changes its
times, not its reasoning.
Table 1 itself, as printed and reproduced, is :mod:`gear_harness.studies.table1`'s; the sections shared with
the generic report (summary, cost to accuracy, glossary, provenance) are :mod:`gear_harness.report_sections`'.

Symbols: θ the pendulum's angle (rad), θmax its peak, h a fixed step (s of the problem's time), rtol a
relative tolerance, k the step number of eq. 18 (its order), q the current order of the variable-order
Gear method; "% error" is |value − exact| / exact × 100.
"""


from __future__ import annotations

import json
import math
import platform
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..atomic import Staged
from ..figures import closing, numeric, save_png, work_precision_plot
from ..markdown import escape, plain
from ..report_sections import ReportOptions, cost_section, glossary_section, provenance_section, summary_table
from ..report_summary import rule_text, summary_section
from ..tables import fmt, time_unit
from ..text import clean_text
from .comparison import GEAR_K, PEAK_TARGETS, READINGS, number, ok_rows, without_twins
from .reproduce import Stage, Study, stage_summary
from .table1 import ORDER_FLOOR, gear_k_table, paper_table_note, pendulum_text, table_1
from .verdicts import (
    by_kernel,
    verdict_adaptivity,
    verdict_efficiency,
    verdict_experiment,
    verdict_large,
    verdict_order,
    verdict_poly7,
    verdict_precision,
    verdict_stiff,
    verdict_table,
    verdict_universal,
    verdict_work_per_step,
)

# ---------------------------------------------------------------------------------------------
# The stages
# ---------------------------------------------------------------------------------------------

_OTHER_K = tuple(name for k, name in GEAR_K.items() if k != 4)
#: mesh periods of settling in the gear-pair stage (the problem's default is 40)
GEAR_PAIR_SETTLE = 10
#: the stiff stages' limits per solve: an explicit method stuck on the stability limit fails at the step limit
#: (or the time limit) instead of running for minutes; either is a row with its status
STIFF_MAX_STEPS = 20_000
STIFF_TIME_LIMIT = 10.0
#: the large stage's methods of other families than BDF ("suits large systems especially" is a comparison with
#: them): each solves n = 2048 within the stage's 30 s per solve here, or is a row with its status (LSODA, which
#: factors a dense 2048 × 2048 Jacobian, times out)
LARGE_OTHER_FAMILIES = ("scipy-radau", "scipy-lsoda", "scipy-rk45", "scipy-dop853")

STAGES = (
    Stage("pendulum", ("pendulum",), rtols=(1e-4, 1e-6, 1e-8, 1e-10, 1e-12), steps=(0.02, 0.01, 0.005, 0.002, 0.001),
          why="Table 1 (sec. 4.1): every built-in method, fixed-step ones over h, adaptive ones over rtol; every k "
              "of eq. 18", time_limit=60.0),
    Stage("gear-pair", (f"gear-pair:settle_periods={GEAR_PAIR_SETTLE}",
                        f"gear-pair:backlash=exact,settle_periods={GEAR_PAIR_SETTLE}"),
          rtols=(1e-4, 1e-6, 1e-8, 1e-10), steps=(0.2, 0.1, 0.05), exclude=_OTHER_K, repeats=3, time_budget=0.5,
          time_limit=60.0,
          why=f"eq. 9 with the paper's poly7 backlash and with the exact dead zone (sec. 2, 4.2), the paper's example "
              f"gear from rest over {GEAR_PAIR_SETTLE} + 4 mesh periods (fewer than Figure 3's settling, to keep the "
              "study within minutes: the comparison needs the transient as much as the steady state)"),
    Stage("rober", ("rober",), rtols=(1e-4, 1e-7, 1e-10), steps=(1e8, 1e7), exclude=_OTHER_K, repeats=3,
          time_budget=0.5, time_limit=STIFF_TIME_LIMIT, max_steps=STIFF_MAX_STEPS,
          why="stiff (sec. 1 and 5: \"can solve stiff differential equations\"): Robertson's reaction on [0, 1e11]"),
    Stage("vdpol", ("vdpol",), rtols=(1e-4, 1e-7, 1e-10), steps=(1e-3, 2e-4), exclude=_OTHER_K, repeats=3,
          time_budget=0.5, time_limit=STIFF_TIME_LIMIT, max_steps=STIFF_MAX_STEPS,
          why="stiff: van der Pol's oscillator with ε = 1e-6 on [0, 2]"),
    Stage("large", ("brusselator-2d:N=32",), rtols=(1e-6,), steps=(),
          methods=("gear", "gear-python", "scipy-bdf", "cvode-bdf", "cvode-bdf-spgmr", "cvode-bdf-spgmr-lu",
                   *LARGE_OTHER_FAMILIES),
          repeats=3, time_budget=2.0, time_limit=30.0,
          why="large (sec. 5: \"especially for large differential equations\"): the 2-D Brusselator, n = 2048, sparse; "
              "the BDF codes (gear on both of its step loops) and methods of other families that can take it: "
              "Radau IIA with the sparse Jacobian, "
              "LSODA (dense Jacobians only), two explicit Runge-Kutta pairs"),
)


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def _figure(staged: Staged, frame: pd.DataFrame, problem: str, name: str, *, error: str, title: str,
            costs: tuple[str, ...] = ("wall_median", "nfev")) -> list[str]:
    fig = work_precision_plot(frame, problem, error=error, costs=costs, title=title)
    if fig is None:
        return [f"(no {error} measured: no diagram)", ""]
    with closing(fig):
        staged.write(name, lambda target: save_png(fig, target))
    return [f"![{escape(title)}]({name})", ""]


def _methods_section(frames: dict[str, pd.DataFrame]) -> list[str]:
    from ..registry import get_method

    names = sorted({m for f in frames.values() for m in f["method"].unique()})
    lines = ["| method | what it is | source |", "|---|---|---|"]
    for name in names:
        try:
            method = get_method(name)
            lines.append(f"| `{name}` | {escape(method.description, None)} | {escape(method.citation, None)} |")
        except Exception:  # noqa: BLE001 - unavailable here: the rows still say what ran
            lines.append(f"| `{name}` | (not loadable here) | |")
    return lines


def _problem_part(staged: Staged, frame: pd.DataFrame, slug: str, title: str, unit, *, error: str = "err_traj",
                  targets: Sequence[float] | None = None) -> list[str]:
    """One problem setting: its work-precision diagram, cost-to-accuracy table, and rows that are not ok."""
    row = frame.iloc[0]
    parts = [f"- **Problem**: {plain(row.get('problem_description') or row['problem'])}",
             f"- **Reference**: {plain(row.get('ref_source') or 'none')}", ""]
    parts += _figure(staged, frame, row["problem"], f"wp-{slug}.png", error=error, title=title)
    parts += cost_section(frame, error, ReportOptions(error, ("wall_median", "nfev"),
                                                      tuple(targets) if targets else None, unit), "###")
    bad = frame[frame["status"] != "ok"]
    if not bad.empty:
        parts += ["Rows that did not solve (shown, not dropped; the diagram marks them with x at its top edge):", "",
                  "| method | setting | status | message |", "|---|---|---|---|"]
        for _, b in bad.sort_values(["method", "setting"]).iterrows():
            parts.append(f"| `{b['method']}` | {escape(b['setting'])} | {escape(b['status'])} | "
                         f"{escape(b.get('message'))} |")
        parts.append("")
    return parts


def write(study: Study, frames: dict[str, pd.DataFrame], out_dir: Path, db: str | Path | None = None) -> Path:
    """Write the study's report to ``out_dir/report.md`` with its figures (see the module docstring): the
    findings first (the verdict on each claim, Table 1, Figure 3 and a summary of each stage,
    :func:`_summaries_part`), then the details they rest on (what was run, the columns, the methods, each stage's
    diagrams and cost tables, the step and order traces, the large problem, every row, the provenance)."""
    from ..provenance import distribution_version
    from ..store import DEFAULT_DB, Store

    out_dir.mkdir(parents=True, exist_ok=True)
    everything = pd.concat(frames.values(), ignore_index=True)
    unit = time_unit(everything)
    uname, seconds = unit
    pendulum = frames["pendulum"]
    stiff = {name: frames[name] for name in ("rober", "vdpol") if name in frames}
    with Staged(out_dir) as staged:
        # --- what the findings rest on, computed before any of it is placed
        k_lines, orders = gear_k_table(pendulum, unit)
        figure3 = _figure3_part(staged)
        trace = _trace_part(staged)
        large = frames.get("large", pd.DataFrame())
        large_stage = next((s for s in study.stages if s.name == "large"), None)
        memory = _memory(large, large_stage.problems[0]) if large_stage and not large.empty else {}
        # the time verdicts for both of Gear's step loops (by_kernel); the others without the Python-loop twins,
        # whose steps and counts are gear's own
        single = {name: without_twins(frame) for name, frame in stiff.items()}
        verdicts = [
            *(verdict_precision(without_twins(pendulum), reading) for reading in READINGS),
            *by_kernel(verdict_efficiency, pendulum),
            verdict_stiff(single),
            verdict_order(orders),
            verdict_poly7(figure3.poly7_distance, figure3.poly7_evidence),
            *by_kernel(lambda rows: verdict_large(rows, memory), large),
            verdict_adaptivity(trace.summaries),
            verdict_work_per_step(single),
            verdict_experiment(),
            verdict_universal({name: without_twins(frame) for name, frame in frames.items()}),
        ]

        parts = [f"# {study.title}", "",
                 f"Made by: `gear-harness reproduce {study.name}` (`make reproduce`), from the rows of the results "
                 "database; nothing in it is written by hand. Times are medians on this machine (see "
                 "\"Provenance\"); the paper's are from its own 2006 machine, so only ratios compare.", "",
                 "**The question.** Wang & Wen (2006) solve a nonlinear pendulum (its Table 1) and a spur gear pair "
                 "with backlash (its eq. 9 and Figure 3) with Gear's method, and claim that it is more precise and "
                 "more efficient than the other methods, solves stiff equations they cannot, adapts its step and "
                 "order, and suits large systems. Each claim is tested on the paper's own examples and on stiff and "
                 "large ones; the verdicts are computed from the rows.", "",
                 "## Findings", "",
                 "First what was found: the verdict on each claim, Table 1 and Figure 3 reproduced, and a summary "
                 "of each stage (which method is fastest at each error target and rtol). The details they rest on "
                 "follow from \"What was run\" on: the settings, the columns, the methods, each stage's diagrams and "
                 "cost tables, every row and the provenance.", ""]

        # --- the findings: verdicts, Table 1, Figure 3, the summary of each stage
        parts += ["## Verdict on each claim", "", *verdict_table(verdicts), ""]
        parts += ["## Table 1, reproduced", "",
                  *pendulum_text(pendulum), "", *table_1(pendulum, unit), "", paper_table_note(), ""]
        parts += ["### Every k of eq. 18", "", *k_lines, "",
                  f"The order fits leave out errors below {ORDER_FLOOR:g} (relative; {100 * ORDER_FLOOR:g} % for the "
                  "peak angle): eq. 18's Newton corrector stops at corrections of 1e-12 relative and round-off is "
                  "near, so the error curve flattens there. A local error O(h^{k+1}) gives a global error O(h^k): the "
                  "observed global order should be k.", ""]
        parts += figure3.lines
        parts += _summaries_part(study, frames, unit)

        # --- the details
        parts += ["## What was run", "", *stage_summary(frames, study.stages), "",
                  *[f"- **{s.name}**: {plain(s.why)}" for s in study.stages], "",
                  f"Machine: {plain(platform.processor() or platform.machine())}, Python {platform.python_version()}; "
                  "the versions of every library, the commit and the CPU are in \"Provenance\".", ""]
        # each section names its own error column: the glossary's line on the default one is left out
        parts += [line for line in glossary_section(ReportOptions(None, ("wall_median", "nfev"), None, unit))
                  if not line.startswith("Error column")]
        parts += ["## The methods", "",
                  "The paper names its Table 1 methods but defines none of them. Each is implemented as the classic "
                  "method its name stands for; the descriptions below are the methods' own (their docstrings say "
                  "more):", "", *_methods_section(frames), ""]
        parts += _setup_part(everything, unit)

        # --- work-precision on the pendulum
        parts += ["## Which method reaches a given precision at the least cost?", "",
                  "Table 1 compares methods at one step; the question it is meant to answer is the cost of a given "
                  "precision. Every method on the pendulum: fixed-step ones over h, adaptive ones over rtol; cost "
                  "as wall time and as right-hand side calls.", "",
                  "### On the paper's metric: the peak-angle error", ""]
        parts += _figure(staged, pendulum, "pendulum", "wp-pendulum-peak.png", error="peak_angle_pct_err",
                         title="pendulum: peak-angle error [%] against cost")
        parts += cost_section(pendulum, "peak_angle_pct_err",
                              ReportOptions("peak_angle_pct_err", ("wall_median", "nfev"), PEAK_TARGETS, unit), "###")
        parts += ["### On the whole trajectory: err_traj", ""]
        parts += _figure(staged, pendulum, "pendulum", "wp-pendulum-traj.png", error="err_traj",
                         title="pendulum: err_traj against cost")
        parts += cost_section(pendulum, "err_traj", ReportOptions("err_traj", ("wall_median", "nfev"), None, unit),
                              "###")

        # --- gear pair, with Figure 3's assumptions
        gp = frames.get("gear-pair", pd.DataFrame())
        if not gp.empty or figure3.details:
            parts += ["## The gear pair (eq. 9), both backlash models", "",
                      "The poly7 coefficients are our least-squares fit of the dead zone on x = −3 … 3 (the paper "
                      "gives none). The exact dead zone has kinks at x = ±1: its reference is restarted there; the "
                      "methods step across them.", ""]
        for params, rows in (gp.groupby("params", sort=False) if not gp.empty else ()):
            model = json.loads(params).get("backlash", "?")
            parts += [f"### backlash = {model}", ""]
            parts += _problem_part(staged, rows, f"gear-pair-{model}", f"gear-pair, backlash={model}: err_traj "
                                   "against cost", unit)
        parts += figure3.details

        # --- stiff
        if stiff:
            parts += ["## Stiff problems", "",
                      "Stiff problems of the IVP Test Set against their published reference solutions. The explicit "
                      "and fixed-step methods run too, with a limit on steps and time per solve; their failures are "
                      "rows with a status.", ""]
        for name, rows in stiff.items():
            stage = study.stage(name)
            parts += [f"### {name}", "", f"{plain(stage.why)}; {stage.settings_text()}.", ""]
            parts += _problem_part(staged, rows, name, f"{name}: err_final against cost", unit, error="err_final")

        # --- traces, large
        parts += trace.lines
        if large_stage is not None:
            parts += _large_part(large, memory, large_stage.problems[0])

        parts += ["## All rows", "", "Every stored row this report uses, by stage (times in "
                  f"{uname}).", ""]
        for stage in study.stages:
            frame = frames.get(stage.name)
            if frame is None or frame.empty:
                continue
            for (problem, params), rows in frame.groupby(["problem", "params"], sort=True):
                parts += [f"### {stage.name}: {plain(problem)} {plain(params)}", "",
                          summary_table(rows.sort_values(["method", "rtol", "h"], na_position="last"), unit), ""]
        with Store(db or DEFAULT_DB, readonly=True) as store:
            parts.append(provenance_section(everything, store))
        text = clean_text("\n".join(parts) + "\n")
        staged.write("report.md", lambda target: target.write_text(text, encoding="utf-8"))
        record = {"study": study.name, "harness_version": distribution_version("gear-harness"),
                  "files": [*staged.names, "report.json"],
                  "verdicts": [v.record() for v in verdicts]}
        staged.write("report.json", lambda target: target.write_text(json.dumps(record, indent=2) + "\n"))
        staged.commit()
    return out_dir / "report.md"


#: the summaries of the findings: (title, the stages whose rows it compares, error column, error targets); the
#: pendulum on Table 1's metric and targets, the gear pair on err_traj (both backlash models, a problem each),
#: the stiff problems together on err_final (their published references give no trajectory)
SUMMARIES = (
    ("pendulum, on the peak-angle error (Table 1's metric)", ("pendulum",), "peak_angle_pct_err", PEAK_TARGETS),
    ("the gear pair, both backlash models", ("gear-pair",), "err_traj", None),
    ("the stiff problems", ("rober", "vdpol"), "err_final", None),
    ("the large problem", ("large",), None, None),
)


def _summaries_part(study: Study, frames: dict[str, pd.DataFrame], unit: tuple[str, float]) -> list[str]:
    """A summary of each stage (:func:`gear_harness.report_summary.summary_section`, its rule stated once): the
    fastest method per problem at each error target and rtol, the ranking over the stage's problems and the
    recommendation by that rule; without the Python-loop twins (their steps and counts are gear's own)."""
    names = {s.name for s in study.stages}
    sections = []
    for title, stages, error, targets in SUMMARIES:
        rows = [frames[s] for s in stages if s in names and s in frames and not frames[s].empty]
        if not rows:
            continue
        frame = without_twins(pd.concat(rows, ignore_index=True))
        if error is not None and (error not in frame or not numeric(frame, error).notna().any()):
            error = None  # a column these rows do not hold: each problem's default
        options = ReportOptions(error, ("wall_median", "nfev"), targets, unit)
        sections += summary_section(frame, options, level="###", title=f"Summary: {title}", rule=False)
    if not sections:
        return []
    return ["## Summary of each stage", "",
            "Which method is fastest on each stage's problems at each error target (the cost tables' least cost to "
            "reach it) and at each rtol, how the methods rank over the stage's problems, and a recommendation "
            "(the Python-loop twins of gear are left out: their steps are gear's).", "", rule_text(), "", *sections]


def _setup_part(frame: pd.DataFrame, unit: tuple[str, float]) -> list[str]:
    """The methods that compile before they integrate (heyoka): set-up time beside integration time."""
    if "setup_s" not in frame or not numeric(frame, "setup_s").notna().any():
        return []
    name, seconds = unit
    rows = frame[numeric(frame, "setup_s").notna()].sort_values(["method", "problem", "params", "rtol"])
    lines = ["### Compile time, reported apart", "",
             "A method that compiles the problem before integrating it (heyoka: its Taylor integrator, JIT-compiled "
             "by LLVM) pays that once per problem and tolerance, in the accuracy run; its warm-up and timed runs "
             "reuse what it built, so its wall_median is integration alone. Its rows store no nfev: it never "
             "calls the right-hand side while it steps. heyoka also keeps compiled code on disk (~/.cache/heyoka): "
             "a compile time of a few ms is a load from there, the first compile of a form takes tens to hundreds "
             "of ms.", "",
             f"| method | problem | setting | status | compile [{name}] | integration, wall_median [{name}] | nsteps |",
             "|---|---|---|---|---|---|---|"]
    for _, row in rows.iterrows():
        lines.append(f"| `{row['method']}` | {escape(row['problem'])} | {escape(row['setting'])} | "
                     f"{escape(row['status'])} | {fmt(number(row, 'setup_s') / seconds)} | "
                     f"{fmt(number(row, 'wall_median') / seconds)} | {fmt(number(row, 'nsteps'), '.0f')} |")
    return lines + [""]


@dataclass(frozen=True)
class _Part:
    lines: list
    poly7_distance: float | None = None
    poly7_evidence: str = ""
    summaries: tuple = ()
    details: list = field(default_factory=list)  # what the details of the report show of it (after the findings)


#: mesh periods of settling before Figure 3's four: more than the problem's default 40, since the exact dead
#: zone's transient decays only by about 0.81 a mesh period (the figure states the periodicity reached)
FIGURE3_SETTLE = 100
#: Figure 3 shows a steady state when its response repeats from period to period to this fraction of its
#: peak-to-peak (gear's solution and the reference's both)
FIGURE3_PERIODIC = 1e-6
#: Figure 3's method and tolerance (gear's error is then about 1e-7 of the peak-to-peak, far below a line)
FIGURE3_RTOL = 1e-8
#: the traces of step size and order: the gear pair and a stiff problem, at this tolerance
TRACE_PROBLEMS = ("gear-pair", "rober")
TRACE_RTOL = 1e-6


def assumptions_table() -> list[str]:
    """What the paper gives of its example gear and what we assumed for the rest, with sources (the values
    are read from :mod:`gear_harness.problems.gear_pair`, not copied)."""
    from gear_harness.problems import gear_pair as gp

    g, d = gp.PAPER_GEAR, gp.PAPER
    rows = [
        ("teeth", f"{g.teeth_pinion} (both gears: the paper names one count)", "paper, sec. 4.2 (one count)"),
        ("module", f"{g.module * 1e3:g} mm", "paper"),
        ("face width", f"{g.face_width * 1e3:g} mm", "paper"),
        ("speed", f"{g.speed:g} rpm (mesh period {d.mesh_period * 1e3:.4g} ms)", "paper"),
        ("pressure angle", f"{g.pressure_angle:g}°, standard full-depth teeth", "assumed (the usual standard)"),
        ("contact ratio ε", f"{d.contact_ratio:.4g}", "from the assumed geometry"),
        ("inertias", "solid steel discs of the pitch diameter and face width, ρ = "
                     f"{g.density:g} kg/m³; m_e = {d.equivalent_mass:.4g} kg", "assumed"),
        ("mean mesh stiffness k_m", f"{d.mesh_stiffness:.4g} N/m = c' (0.75 ε + 0.25) × face width, c' = 14 N/(mm µm)",
         "ISO 6336-1 rule of thumb"),
        ("stiffness wave", f"rectangular, double/single ratio r = {g.stiffness_ratio:g}, 5 harmonics",
         "assumed (r: ISO 6336-1's mean); the paper: 5 harmonics"),
        ("half backlash b", f"{g.half_backlash * 1e6:.4g} µm", "half of ISO/TR 10064-2's minimum backlash"),
        ("damping ratio ζ", f"{g.damping_ratio:g}", "Kahraman & Singh (1990) and the work that follows"),
        ("mean load F_m", f"{d.Fm:g} (torque {g.torque:.4g} N m)", "the same literature"),
        ("transmission error ẽ", f"{g.te_amplitude * 1e6:g} µm (F_ah = {d.Fah:.4g})",
         "assumed: ground gears, ISO 1328 grade 5–6"),
        ("external load F_aT, phases", "0", "assumed"),
        ("poly7 coefficients", "our least-squares fit of the dead zone on x = −3 … 3 (the paper gives none)",
         "ours"),
        ("natural frequency ω_n", f"{d.omega_n:.5g} rad/s; Ω = {d.Omega:.4g}", "from the above"),
    ]
    return ["| quantity | value | source |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]


def _figure3_part(staged: Staged) -> _Part:
    """Figure 3: the steady response of the paper's example gear, both backlash models, with the numbers
    that show it is steady and how close gear is to the reference."""
    from .steady_state import poly7_vs_exact, steady_response, steady_state_figure

    responses = {model: steady_response(model, rtol=FIGURE3_RTOL, settle_periods=FIGURE3_SETTLE)
                 for model in ("poly7", "exact")}
    staged.write("figure3.png", lambda target: steady_state_figure(list(responses.values()), target))
    compare = poly7_vs_exact(responses["poly7"], responses["exact"])
    first = responses["poly7"]
    from gear_harness.problems.gear_pair import PAPER

    expected_force = PAPER.mesh_stiffness * PAPER.half_backlash * float(first.params["Fm"])
    lines = ["## Figure 3, reproduced", "",
             f"The steady response of eq. 9 over {first.periods} mesh periods ({first.mesh_period_ms:.3g} ms each) of "
             f"the paper's example gear, after {first.settle_periods} mesh periods of settling from rest, computed "
             f"with `{first.method}` at rtol {first.rtol:g} (solid) over the reference (dashed: "
             f"{plain(first.reference_solver)}, restarted at the kinks x = ±1 for the exact dead zone). Computed by "
             "this report (`harness/studies/steady_state.py`); the paper's own figure is not in our copy of its text, "
             "so only what its text says is reproduced.", "", "![Figure 3: DTE and mesh force](figure3.png)", "",
             f"| backlash | status | DTE peak-to-peak [µm] | mean DTE [µm] | x min … max | mesh force min … max [N] | "
             f"mean force [N] (k_m b F_m = {expected_force:.5g}) | repeats per period: gear / reference (≤ "
             f"{FIGURE3_PERIODIC:g}?) | |gear − reference| [µm] | nfev | nsteps |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for model, r in responses.items():
        low, high = r.force_range_n
        steady = "yes" if max(r.periodicity, r.periodicity_ref) <= FIGURE3_PERIODIC else "**no**"
        lines.append(f"| {model} | {escape(r.status)} | {r.ptp_um:.4g} | {r.mean_um:.4g} | {np.nanmin(r.x):.3g} … "
                     f"{np.nanmax(r.x):.3g} | {low:.4g} … {high:.4g} | {r.force_mean_n:.5g} "
                     f"({r.force_mean_n / expected_force - 1:+.1e}) | {r.periodicity:.2g} / {r.periodicity_ref:.2g} "
                     f"({steady}) | {r.max_error_um:.2g} ({r.max_error_rel:.2g} of the peak-to-peak) | {r.nfev} | "
                     f"{r.nsteps} |")
    lines += ["", "\"Repeats per period\": the largest |x(τ + T) − x(τ)| over the four periods, relative to the "
              f"peak-to-peak: the transient has died out to that level (the report asks for {FIGURE3_PERIODIC:g}). "
              "The mean mesh force of a periodic response is k_m b F_m = torque / R_p whatever the backlash model; "
              "its relative difference is in brackets.", "", _poly7_paragraph(compare, responses), "",
              "The paper's example gear, as far as it gives it, and what we assumed for the rest: \"What the paper "
              "omits, and what we assumed\", under \"The gear pair\" below.", ""]
    details = ["### What the paper omits, and what we assumed", "",
               "Figure 3's gear (and the gear-pair stage's): what the paper gives and what we assumed, with sources.",
               "", *assumptions_table(), ""]
    evidence = (f"Figure 3: max |DTE_poly7 − DTE_exact| = {compare.max_difference_um:.3g} µm = "
                f"{compare.max_difference_rel:.3g} × the exact response's peak-to-peak ({compare.ptp_exact_um:.3g} µm)")
    return _Part(lines, compare.max_difference_rel, evidence, details=details)


def _poly7_paragraph(compare, responses) -> str:
    """What separates the poly7 response from the exact dead zone's, each statement decided by the data."""
    from ..registry import get_problem

    a1 = get_problem("gear-pair").poly7.a1
    exact_low, exact_high = compare.x_range_exact
    poly_low, poly_high = compare.x_range_poly7
    force_low = responses["poly7"].force_range_n[0]
    text = (f"**poly7 against the exact dead zone.** The largest difference between the two responses is "
            f"{compare.max_difference_um:.3g} µm, {compare.max_difference_rel:.3g} times the exact response's "
            f"peak-to-peak. With the exact dead zone x stays in {exact_low:.3g} … {exact_high:.3g}: ")
    text += ("the teeth never separate (x > 1 throughout), so the backlash is never crossed. " if exact_low > 1
             else "the teeth separate (x ≤ 1 at times). ")
    text += f"With poly7 x stays in {poly_low:.3g} … {poly_high:.3g}"
    if poly_low < 1 <= exact_low:
        text += ", inside the backlash at times, where the dead zone would give no force"
    text += (f"; the fit's slope at x = 0 is a1 = {a1:.3g}" + (" (negative: the polynomial pushes x away from the "
             "centre of the backlash)" if a1 < 0 else ""))
    if force_low < 0:
        text += f"; its mesh force goes down to {force_low:.3g} N, a pull the teeth cannot exert"
    return text + "."


def _trace_part(staged: Staged) -> _Part:
    """The step size h and order q of ``gear`` along a gear-pair and a stiff solution."""
    from .traces import step_trace, step_trace_figure

    traces = [step_trace(problem, rtol=TRACE_RTOL) for problem in TRACE_PROBLEMS]
    staged.write("step-order.png", lambda target: step_trace_figure(traces, target))
    lines = ["## Step size and order along a solution", "",
             f"`gear` (variable step, variable order BDF) at rtol {TRACE_RTOL:g}: the step h and the order q of every "
             "accepted step (computed by this report, `harness/studies/traces.py`).", "",
             "![step size and order of gear](step-order.png)", "",
             "| problem | steps | rejected | h min | h max | orders used (share of steps) | order changes |",
             "|---|---|---|---|---|---|---|"]
    for t in traces:
        shares = ", ".join(f"{q}: {f:.1%}" for q, f in t.order_fractions.items())
        lines.append(f"| {t.problem} | {t.nsteps} | {t.nreject} | {t.h_min:.2g} | {t.h_max:.2g} | {shares} | "
                     f"{t.order_changes} |")
    return _Part(lines + [""], summaries=tuple(traces))


def _memory(large: pd.DataFrame, spec: str) -> dict[str, dict]:
    """The peak memory of each method's ok solve of the large problem, one fresh interpreter each."""
    from ..memory import peak_memory

    readings = {}
    for _, row in ok_rows(large).iterrows():
        readings[row["method"]] = peak_memory(spec, row["method"], rtol=number(row, "rtol"))
    return readings


def _large_part(large: pd.DataFrame, memory: dict[str, dict], spec: str) -> list[str]:
    """The large sparse problem: time, work and memory of each method."""
    if large.empty:
        return []
    first = large.iloc[0]
    lines = ["## A large sparse problem", "",
             f"`{spec}`: {plain(first.get('problem_description') or '')} Reference: "
             f"{plain(first.get('ref_source') or 'none')}.", "",
             "Memory: the resident-memory high-water mark of a fresh interpreter that builds the problem (baseline) "
             "and then solves it once without an output grid (peak), measured by this report (`harness/memory.py`); "
             "the other columns are the stored rows'.", "",
             "| method | setting | status | wall [s] | nfev | njev | nlu | nsteps | err_final | err_traj | baseline "
             "[MB] | peak [MB] | added by the solve [MB] | memory run |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, row in large.sort_values("method").iterrows():
        m = memory.get(row["method"], {})
        lines.append(
            f"| `{row['method']}` | {escape(row['setting'])} | {escape(row['status'])} | "
            f"{fmt(number(row, 'wall_median'))} | {fmt(number(row, 'nfev'), '.0f')} | "
            f"{fmt(number(row, 'njev'), '.0f')} | {fmt(number(row, 'nlu'), '.0f')} | "
            f"{fmt(number(row, 'nsteps'), '.0f')} | "
            f"{fmt(number(row, 'err_final'), '.2e')} | "
            f"{fmt(number(row, 'err_traj'), '.2e')} | {fmt(m.get('baseline_mb', math.nan), '.0f')} | "
            f"{fmt(m.get('peak_mb', math.nan), '.0f')} | {fmt(m.get('added_mb', math.nan), '.0f')} | "
            f"{escape(m.get('status', ''))} |")
    errors = {k: v["error"] for k, v in memory.items() if "error" in v}
    if errors:
        lines += ["", "Memory not measured: " + "; ".join(f"`{k}`: {escape(v)}" for k, v in errors.items())]
    return lines + [""]


WANG_WEN_2006 = Study(
    name="wang-wen-2006",
    title="Wang & Wen (2006), \"Gear method for solving differential equations of gear systems\", reproduced",
    stages=STAGES,
    write=write,
    summary="the paper's Table 1, Figure 3 and claims, with every built-in method",
)

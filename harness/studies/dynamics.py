"""The gear pair's frequency response: the sweeps of ``gear-harness dynamics`` and their report (the commands
``gear-harness sweep`` and ``dynamics`` themselves are in :mod:`gear_harness.cli.studies`).

Kahraman & Singh (J. Sound Vib. 142 (1990) 49–75; 146 (1991) 135–156) describe what eq. 9's steady state does
as the mesh frequency ratio Ω changes: a softening resonance whose up- and down-sweep branches part (jumps
and a hysteresis interval), contact loss and impacts, sub-harmonic responses. :data:`DYNAMICS_SWEEPS` are
the sweeps (:mod:`gear_harness.studies.sweep`) that show it: both backlash models with the paper's example
gear, up and down, and the exact dead zone with constant stiffness at four transmission-error amplitudes F_ah.
:func:`write_dynamics_report` writes ``results/gear-dynamics/report.md`` from the stored points: the
frequency-response curves with the contact regimes marked, a bifurcation diagram (the Poincaré samples,
once per forcing period, against Ω), time series and phase portraits on both branches inside a hysteresis
interval, and the jumps, located to the sweep step (:func:`gear_harness.studies.sweep.detect_jumps`). Its
solver comparison (which method, at which setting, gets the response right, and how fast) is
:mod:`gear_harness.studies.ladder`'s.

Symbols: x the dynamic transmission error over the half backlash b (|x| ≤ 1 is inside the backlash), x' its
derivative in τ = ω_n t, Ω the mesh frequency over ω_n, T = 2π/Ω the forcing period, F_ah the
transmission-error amplitude over b, ζ the damping ratio, F_m the mean load.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from pathlib import Path

from ..figures import save_png
from ..options import resolve_atol
from .ladder import (
    LADDER_METHODS,
    REFERENCE_LABEL,
    comparison_part,
    comparison_window,
    reference_specs,
    run_ladder,
    stored_ladder,
)
from .sweep import (
    DEFAULT_SWEEP_DB,
    SweepPoint,
    SweepSpec,
    SweepStore,
    Unfinished,
    current_points,
    detect_jumps,
    output_grid,
    run_sweeps,
)

#: the sweep range and step of the report (the issue's default step is 0.002: `gear-harness sweep` runs it)
OMEGA_RANGE = (0.4, 1.2)
REPORT_STEP = 0.01
#: the solver of the report's sweeps (the issue's reference for speed) and its tolerance
METHOD, RTOL = "cvode-bdf", 1e-6
#: the transmission-error amplitudes of the constant-stiffness study
FAH_VALUES = (0.02, 0.05, 0.1, 0.2)
MODELS = ("exact", "poly7")


def _pair(fixed: dict, step: float = REPORT_STEP, method: str = METHOD, rtol: float = RTOL) -> tuple[SweepSpec, ...]:
    low, high = OMEGA_RANGE
    return (SweepSpec(low, high, step, "up", fixed=fixed, method=method, rtol=rtol),
            SweepSpec(high, low, step, "down", fixed=fixed, method=method, rtol=rtol))


#: (label, up spec, down spec) of every sweep pair of the report
DYNAMICS_SWEEPS: tuple[tuple[str, SweepSpec, SweepSpec], ...] = (
    *((f"backlash={m}", *_pair({"backlash": m})) for m in MODELS),
    *((f"exact, constant stiffness, F_ah={a:g}", *_pair({"backlash": "exact", "harmonics": 0, "Fah": a}))
      for a in FAH_VALUES),
)


def run_dynamics(db: str | Path = DEFAULT_SWEEP_DB,
                 on_point: Callable[[SweepSpec, SweepPoint], None] | None = None, *, jobs: int = 1,
                 executor: Executor | None = None,
                 on_unfinished: Callable[[Unfinished], None] | None = None,
                 on_round: Callable[[int, int], None] | None = None) -> dict[str, tuple[list, list]]:
    """Run (or resume) every sweep of :data:`DYNAMICS_SWEEPS` and the solver comparison into the sweep store ``db``,
    side by side when ``jobs > 1`` or on ``executor`` (:func:`gear_harness.studies.sweep.run_sweeps`, which gives
    ``on_unfinished`` each sweep that ended without all its points): the report's sweeps with the comparison's
    reference and the first rung of every ladder, then the rest of the comparison
    (:func:`gear_harness.studies.ladder.run_ladder`: the walk up the ladders and the interleaved timing of the
    picks, its progress to ``on_round(done, rounds)``), unless a sweep of the first ended unfinished. The points of
    each pair of :data:`DYNAMICS_SWEEPS` and of the reference by label, ``(up, down)``."""
    window = comparison_window()
    firsts = [m.spec(m.settings[0], window) for m in LADDER_METHODS]
    pairs = [*DYNAMICS_SWEEPS, (REFERENCE_LABEL, *reference_specs(window))]
    specs = [spec for _, up, down in pairs for spec in (up, down)] + [s for up in firsts for s in (up, up.reversed())]
    missed: list[Unfinished] = []

    def note(unfinished: Unfinished) -> None:
        missed.append(unfinished)
        if on_unfinished is not None:
            on_unfinished(unfinished)

    with SweepStore(db) as store:
        branches = run_sweeps(specs, db=store, on_point=on_point, jobs=jobs, executor=executor, on_unfinished=note)
    if not missed:
        run_ladder(db, jobs=jobs, executor=executor, on_point=on_point, on_unfinished=note, window=window,
                   on_round=on_round)
    return {label: (branches[2 * i], branches[2 * i + 1]) for i, (label, _, _) in enumerate(pairs)}


def stored_dynamics(db: str | Path = DEFAULT_SWEEP_DB) -> dict[str, tuple[list, list]]:
    """The stored, current points (:func:`gear_harness.studies.sweep.current_points`) of every pair of
    :data:`DYNAMICS_SWEEPS` (``ValueError`` when one is incomplete or stale)."""
    out = {}
    with SweepStore(db) as store:
        for label, up, down in DYNAMICS_SWEEPS:
            branches = []
            for spec in (up, down):
                points = current_points(spec, store.points(spec))
                expected = len(spec.values())
                if len(points) < expected:
                    raise ValueError(f"sweep {label} {spec.direction}: {len(points)} of {expected} points stored and "
                                     f"current in {db}; run `gear-harness dynamics` to finish it")
                branches.append([points[i] for i in sorted(points)])
            out[label] = tuple(branches)
    return out


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------

#: marker per contact regime
REGIME_MARKERS = {"no impact": "o", "single-sided impact": "^", "double-sided impact": "s"}
BRANCH_STYLE = {"up": {"color": "#1f77b4", "linestyle": "-"}, "down": {"color": "#d62728", "linestyle": "--"}}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def solved(points: Sequence[SweepPoint]) -> list[SweepPoint]:
    """The points with a steady response: status ok and a finite amplitude."""
    return [p for p in points if p.status == "ok" and math.isfinite(p.amplitude)]


def frequency_response_axes(ax, up: Sequence[SweepPoint], down: Sequence[SweepPoint], title: str) -> None:
    """Amplitude (half peak-to-peak of x) against Ω, both branches, the regime of each point as its marker,
    the hysteresis intervals shaded; failed points as x at the top edge."""
    for jump in detect_jumps(up, down):
        ax.axvspan(jump.low, jump.high, color="0.88", zorder=0)
    top = max([p.amplitude for p in solved(up) + solved(down)] or [1.0]) * 1.08
    for name, points in (("up", up), ("down", down)):
        ok = solved(points)
        style = BRANCH_STYLE[name]
        ax.plot([p.value for p in ok], [p.amplitude for p in ok], lw=1.2, label=f"{name}-sweep", **style)
        for regime, marker in REGIME_MARKERS.items():
            chosen = [p for p in ok if p.regime == regime]
            ax.plot([p.value for p in chosen], [p.amplitude for p in chosen], marker, ms=3.5, color=style["color"],
                    mfc="none" if name == "down" else style["color"], linestyle="none")
        bad = [p for p in points if p not in ok]
        ax.plot([p.value for p in bad], [top] * len(bad), "x", color=style["color"], linestyle="none")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("mesh frequency ratio Ω = ω_mesh / ω_n")
    ax.set_ylabel("amplitude of x (half peak-to-peak) [b]")
    ax.grid(True, alpha=0.3)


def _legend_handles():
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], label=f"{n}-sweep", **s) for n, s in BRANCH_STYLE.items()]
    handles += [Line2D([], [], marker=m, color="0.3", linestyle="none", label=r) for r, m in REGIME_MARKERS.items()]
    handles += [Line2D([], [], marker="x", color="0.3", linestyle="none", label="no steady response (failed)")]
    from matplotlib.patches import Patch

    handles.append(Patch(color="0.88", label="hysteresis: the branches part"))
    return handles


def frequency_response_figure(pairs: dict[str, tuple], labels: Sequence[str], target: Path, title: str) -> Path:
    """One panel per pair label: see :func:`frequency_response_axes`."""
    if not labels:
        raise ValueError("frequency_response_figure: no sweep pair to draw")
    plt = _plt()
    columns = min(len(labels), 2)
    rows = math.ceil(len(labels) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(6.2 * columns, 4.2 * rows), squeeze=False)
    for ax, label in zip(axes.flat, labels):
        frequency_response_axes(ax, *pairs[label], label)
    for ax in list(axes.flat)[len(labels):]:
        ax.set_visible(False)
    fig.legend(handles=_legend_handles(), loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 0.96))
    save_png(fig, target)
    plt.close(fig)
    return target


def bifurcation_figure(pairs: dict[str, tuple], labels: Sequence[str], target: Path) -> Path:
    """The Poincaré samples x(τ0 + jT) of each point against Ω, both branches: one dot per sample, so a
    period-1 response is one dot per Ω, a period-p one p dots, a non-periodic one a cloud."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(labels), figsize=(6.2 * len(labels), 4.2), squeeze=False)
    for ax, label in zip(axes.flat, labels):
        for name, points in zip(("up", "down"), pairs[label]):
            xs, ys = [], []
            for p in solved(points):
                xs += [p.value] * len(p.poincare_x)
                ys += list(p.poincare_x)
            ax.plot(xs, ys, ".", ms=2.0, color=BRANCH_STYLE[name]["color"], label=f"{name}-sweep", alpha=0.7)
        ax.axhline(1.0, color="0.5", lw=0.8, linestyle=":")
        ax.axhline(-1.0, color="0.5", lw=0.8, linestyle=":")
        ax.set_title(f"{label}: Poincaré samples (once per forcing period)", fontsize=9)
        ax.set_xlabel("mesh frequency ratio Ω")
        ax.set_ylabel("x at τ0 + jT (dotted: the backlash edges x = ±1)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, markerscale=4)
    fig.tight_layout()
    save_png(fig, target)
    plt.close(fig)
    return target


def branch_trajectory(spec: SweepSpec, point: SweepPoint, periods: int = 4):
    """Solve ``point`` again from its stored start state and return (τ − τ0, x, x') over its last ``periods``
    forcing periods (the steady state the point's numbers describe)."""
    from ..core import Request
    from ..registry import get_method, get_problem

    params = {**spec.fixed_params, spec.parameter: point.value, "settle_periods": spec.settle_periods,
              "periods": spec.measured_periods, "x0": point.start_state[0], "v0": point.start_state[1]}
    problem = get_problem(spec.problem, **params)
    period = 2.0 * math.pi / point.value
    start = problem.t_end - periods * period
    grid = output_grid(start, problem.t_end, periods, 100)
    atol = resolve_atol(problem, spec.rtol, spec.atol)
    solution = get_method(spec.method).solve(problem, Request(rtol=spec.rtol, atol=atol, t_eval=grid))
    return grid - start, solution.y_eval[:, 0], solution.y_eval[:, 1]


def branches_figure(spec_up: SweepSpec, spec_down: SweepSpec, up: SweepPoint, down: SweepPoint,
                    target: Path, label: str) -> Path:
    """Time series and phase portraits of the two branches at one Ω inside a hysteresis interval."""
    plt = _plt()
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2))
    for name, spec, point in (("up", spec_up, up), ("down", spec_down, down)):
        t, x, v = branch_trajectory(spec, point)
        style = BRANCH_STYLE[name]
        left.plot(t, x, lw=1.1, label=f"{name}-sweep branch (amplitude {point.amplitude:.3g}, {point.regime})", **style)
        right.plot(x, v, lw=1.1, **style)
    for ax in (left, right):
        ax.axvline(1.0, color="0.5", lw=0.8, linestyle=":") if ax is right else ax.axhline(1.0, color="0.5", lw=0.8,
                                                                                           linestyle=":")
        ax.grid(True, alpha=0.3)
    left.set_xlabel("τ − τ0 (last four forcing periods)")
    left.set_ylabel("x (dotted: the backlash edge x = 1)")
    left.legend(fontsize=8)
    right.set_xlabel("x")
    right.set_ylabel("x'")
    fig.suptitle(f"{label}, Ω = {up.value:g}: the two coexisting steady states", fontsize=10)
    fig.tight_layout()
    save_png(fig, target)
    plt.close(fig)
    return target


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def period_text(points: Sequence[SweepPoint]) -> str:
    """The solved points counted by period, ``"3 period 1, 1 not periodic"`` (not periodic last)."""
    counts: dict[int, int] = {}
    for p in solved(points):
        key = 0 if p.period is None else p.period  # 0: not periodic, listed last
        counts[key] = counts.get(key, 0) + 1
    return ", ".join(f"{counts[k]} {'not periodic' if k == 0 else f'period {k}'}"
                     for k in sorted(counts, key=lambda k: (k == 0, k)))


def regime_text(points: Sequence[SweepPoint]) -> str:
    """The solved points counted by contact regime, ``"2 no impact, 1 single-sided impact"``."""
    counts: dict[str, int] = {}
    for p in solved(points):
        counts[p.regime] = counts.get(p.regime, 0) + 1
    return ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))


#: the most kinds of failure :func:`failure_text` lists, and the characters of each message it shows
FAILURE_KINDS, FAILURE_CHARS = 3, 300


def failure_text(points: Sequence[SweepPoint], parameter: str = "Omega") -> str:
    """The points that are not solved (:func:`solved`), grouped by status and message in sweep order:
    ``"2 failed (Omega 0.7, 0.72): <message>"``, the groups joined by ``"; "``; at most :data:`FAILURE_KINDS`
    groups (then how many more), each message cut at :data:`FAILURE_CHARS` characters; ``""`` when every point
    is solved."""
    ok = {id(p) for p in solved(points)}
    groups: dict[tuple[str, str], list[SweepPoint]] = {}
    for p in points:
        if id(p) not in ok:
            groups.setdefault((p.status, p.message or "no message"), []).append(p)
    parts = []
    for (status, message), members in list(groups.items())[:FAILURE_KINDS]:
        values = [f"{p.value:g}" for p in members]
        shown = ", ".join(values) if len(values) <= 4 else f"{', '.join(values[:3])} … {values[-1]}"
        if len(message) > FAILURE_CHARS:
            message = message[:FAILURE_CHARS] + " …"
        parts.append(f"{len(members)} {status} ({parameter} {shown}): {message}")
    if len(groups) > FAILURE_KINDS:
        parts.append(f"and {len(groups) - FAILURE_KINDS} more kinds of failure (see the sweep store)")
    return "; ".join(parts)


def jump_table(pairs: dict[str, tuple]) -> list[str]:
    """Per sweep pair: the hysteresis intervals and the jumps on each branch, the regimes, periods, failures
    and the solve cost."""
    lines = ["| sweep pair | hysteresis interval(s) [Ω] | up-sweep jumps between | down-sweep jumps between | regimes "
             "(up / down) | periods (up / down) | not solved | solve time [s] | nfev |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, (up, down) in pairs.items():
        jumps = detect_jumps(up, down)
        intervals = "; ".join(f"{j.low:g} … {j.high:g}" for j in jumps) or "none"
        ups = "; ".join(f"{j.up_change.before:g} → {j.up_change.after:g}" for j in jumps if j.up_change) or "–"
        downs = "; ".join(f"{j.down_change.before:g} → {j.down_change.after:g}" for j in jumps if j.down_change) or "–"
        bad = sum(1 for p in (*up, *down) if p.status != "ok")
        wall = sum(p.wall_s for p in (*up, *down) if math.isfinite(p.wall_s))
        nfev = sum(p.nfev or 0 for p in (*up, *down))
        lines.append(f"| {label} | {intervals} | {ups} | {downs} | {regime_text(up)} / {regime_text(down)} | "
                     f"{period_text(up)} / {period_text(down)} | {bad} | {wall:.1f} | {nfev} |")
    return lines


def _coexisting(up: Sequence[SweepPoint], down: Sequence[SweepPoint]) -> tuple[SweepPoint, SweepPoint] | None:
    """The pair of points at the Ω, inside the widest hysteresis interval, where the branches differ most."""
    jumps = detect_jumps(up, down)
    if not jumps:
        return None
    widest = max(jumps, key=lambda j: j.high - j.low)
    by_value = {round(p.value, 9): p for p in solved(down)}
    best = None
    for p in solved(up):
        q = by_value.get(round(p.value, 9))
        if q is not None and widest.low <= p.value <= widest.high:
            if best is None or abs(p.amplitude - q.amplitude) > abs(best[0].amplitude - best[1].amplitude):
                best = (p, q)
    return best


def points_provenance(pairs: dict[str, tuple]) -> list[str]:
    """Where the report's points were computed: the commits and hosts they record, with the count of each,
    and a warning when they come from several hosts (their solve times then do not compare)."""
    from collections import Counter

    points = [p for branches in pairs.values() for branch in branches for p in branch]
    commits = Counter(p.commit or "not recorded" for p in points)
    hosts = Counter(p.host or "not recorded" for p in points)

    def listed(counter: Counter) -> str:
        return ", ".join(f"{name} ({count})" for name, count in counter.most_common())

    lines = [f"The {len(points)} points were computed on commit {listed(commits)} and on host {listed(hosts)}."]
    if len(hosts) > 1:
        lines.append("**The points come from more than one host: their solve times (the comparison's cost column) "
                     "were measured on different machines and do not compare.**")
    return lines


def write_dynamics_report(db: str | Path = DEFAULT_SWEEP_DB, results_dir: str | Path = "results") -> Path:
    """Write ``<results_dir>/gear-dynamics/report.md`` and its figures from the stored sweeps."""
    from gear_harness.problems.gear_pair import PAPER

    from ..atomic import write_atomic
    from ..provenance import provenance
    from ..text import clean_text

    pairs = stored_dynamics(db)
    reference, outcomes, timing = stored_ladder(db)
    out = Path(results_dir) / "gear-dynamics"
    out.mkdir(parents=True, exist_ok=True)
    main = [f"backlash={m}" for m in MODELS]
    fah = [label for label, *_ in DYNAMICS_SWEEPS if label not in main]
    write_atomic(out / "frequency-response.png", lambda t: frequency_response_figure(
        pairs, main, t, "The paper's example gear (ζ = 0.05, F_m = 0.1, F_ah = "
        f"{PAPER.Fah:.3g}, five stiffness harmonics): steady amplitude against Ω"))
    write_atomic(out / "bifurcation.png", lambda t: bifurcation_figure(pairs, main, t))
    write_atomic(out / "fah.png", lambda t: frequency_response_figure(
        pairs, fah, t, "The exact dead zone with constant mesh stiffness: four transmission-error amplitudes"))
    write_atomic(out / "bifurcation-fah.png", lambda t: bifurcation_figure(pairs, fah[-1:], t))
    spec_of = {label: (up, down) for label, up, down in DYNAMICS_SWEEPS}
    branch_parts = []
    for label in main:
        chosen = _coexisting(*pairs[label])
        if chosen is None:
            branch_parts += [f"{label}: the branches do not part, so there are no coexisting steady states to show.",
                             ""]
            continue
        name = f"branches-{label.split('=')[1]}.png"
        write_atomic(out / name, lambda t, label=label, chosen=chosen: branches_figure(
            *spec_of[label], *chosen, t, label))
        branch_parts += [f"![{label}: both branches at Ω = {chosen[0].value:g}]({name})", ""]
    first = DYNAMICS_SWEEPS[0][1]
    prov = provenance()
    parts = [
        "# The gear pair's frequency response (eq. 9), swept",
        "",
        "Made by: `gear-harness dynamics` (`make dynamics`), from the points stored in the sweep database "
        f"(`{db}`); nothing in it is written by hand.",
        "",
        f"Each point: the gear pair at one Ω from the previous point's end state (continuation), "
        f"{first.settle_periods} forcing periods of settling, then {first.measured_periods} measured, solved by "
        f"`{first.method}` at rtol {first.rtol:g} (atol: the problem's suggestion); Ω from {OMEGA_RANGE[0]:g} to "
        f"{OMEGA_RANGE[1]:g} in steps of {REPORT_STEP:g}, up and then down (each sweep from rest at its first Ω). "
        "Amplitude: half the peak-to-peak of x over the measured periods. Regime: no impact (x > 1 throughout), "
        "single-sided (x ≤ 1 at times, never below −1), double-sided (x < −1 at times). Period: the smallest p "
        "for which the Poincaré samples repeat every p forcing periods to 1e-3 of the peak-to-peak. Jumps: where "
        "the two branches' amplitudes differ by more than 5 % (the hysteresis interval, to the sweep step) and the "
        "amplitude changes by more than 30 % between neighbouring Ω on a branch (`gear_harness.sweep`).",
        "",
        "## The paper's example gear, both backlash models",
        "",
        "![frequency response](frequency-response.png)",
        "",
        "![bifurcation diagram](bifurcation.png)",
        "",
        *branch_parts,
        "## The exact dead zone with constant stiffness",
        "",
        "![frequency response at four F_ah](fah.png)",
        "",
        f"The largest amplitude's bifurcation diagram ({fah[-1]}): where the samples split into 2, 4, … dots the "
        "response has doubled its period; a cloud is a response that is not periodic up to 16 forcing periods.",
        "",
        "![bifurcation diagram at the largest F_ah](bifurcation-fah.png)",
        "",
        "## Jumps, regimes and periods",
        "",
        *jump_table({label: pairs[label] for label, *_ in DYNAMICS_SWEEPS}),
        "",
        *comparison_part(reference, outcomes, timing),
        "## Provenance",
        "",
        f"gear-harness {prov.get('harness_version')}, commit {prov.get('git_commit')}, Python {prov.get('python')}, "
        f"NumPy {prov.get('numpy')}, SciPy {prov.get('scipy')}, scikits.odes {prov.get('scikits_odes')}, SUNDIALS "
        f"{prov.get('sundials')}; CPU {prov.get('cpu')}. Written {time.strftime('%Y-%m-%d %H:%M')}.",
        "",
        *points_provenance({**pairs, REFERENCE_LABEL: reference}),
    ]
    text = clean_text("\n".join(parts) + "\n")
    write_atomic(out / "report.md", lambda t: t.write_text(text, encoding="utf-8"))
    summary = {label: [{"low": jump.low, "high": jump.high} for jump in detect_jumps(*pair)]
               for label, pair in pairs.items()}
    write_atomic(out / "report.json", lambda t: t.write_text(json.dumps({"jumps": summary}, indent=2) + "\n"))
    return out / "report.md"

"""Work-precision figures: styles per method, failed cells on the edge, titles, axes, ticks, legend."""

import itertools
import json
import math
import os
import re
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from gear_harness import registry
from gear_harness.core import Capabilities, Method
from gear_harness.figures import (
    COST_LABELS,
    EDGE_BAND,
    EDGE_MARKER,
    MAX_LOG_TICKS,
    closing,
    error_columns,
    figure_title,
    setting_label,
    short_number,
    validate_axes,
    work_precision_plot,
)
from gear_harness.styles import (
    BUILTIN_STYLES,
    FAMILIES,
    FIGURE_NAME_LIMIT,
    HASHED_COLORS,
    MAX_METHODS_PER_DIAGRAM,
    PAPER_ROW_METHODS,
    diagram_groups,
    family_of,
    figure_name,
    method_family,
    method_style,
    name_part,
)

GEAR_PAIR = {"backlash": "exact", "zeta": 0.05, "Omega": 0.6648359696654728}


def row(method, *, rtol=None, h=None, status="ok", err=None, nfev=None, wall=None, nsteps=None, params=None,
        **extra):
    """One stored row as the runner writes it (the columns a figure reads)."""
    setting = f"rtol={rtol:.3g}" if rtol is not None else f"h={h:.6g}"
    return {"problem": "p", "params": json.dumps(params or {}, sort_keys=True), "method": method,
            "setting": setting, "rtol": rtol, "atol": None, "h": h, "status": status,
            "message": "" if status == "ok" else f"{status} because", "err_final": err, "err_traj": None,
            "nfev": nfev, "njev": None, "nlu": None, "nsteps": nsteps, "wall_median": wall, **extra}


def adaptive(method, scale=1.0, params=None, rtols=(1e-4, 1e-6, 1e-8)):
    """A method's rows along ``rtols``: error ~ rtol, work growing as the tolerance tightens."""
    return [row(method, rtol=r, err=scale * r, nfev=int(1e3 * (1e-4 / r) ** 0.3 / scale),
                wall=1e-3 * (1e-4 / r) ** 0.3 / scale, nsteps=int(100 * (1e-4 / r) ** 0.3), params=params)
            for r in rtols]


def frame_of(*groups):
    return pd.DataFrame([r for g in groups for r in (g if isinstance(g, list) else [g])])


@pytest.fixture
def plot():
    """``plot(frame, problem, **options)``: the figure, drawn, closed after the test."""
    figures = []

    def make(frame, problem="p", **options):
        fig = work_precision_plot(frame, problem, **options)
        if fig is not None:
            fig.canvas.draw()
            figures.append(fig)
        return fig

    yield make
    for fig in figures:
        with closing(fig):
            pass


def gids(ax, prefix):
    return [a for a in ax.get_children() if isinstance(a.get_gid(), str) and a.get_gid().startswith(prefix)]


# --- styles -----------------------------------------------------------------------------------------------

def test_builtin_styles_are_distinct_and_leave_the_edge_marker_free():
    styles = [method_style(name) for name in BUILTIN_STYLES]
    assert len({s["color"].lower() for s in styles}) == len(styles)
    assert all(s["marker"] != EDGE_MARKER for s in styles)
    for family in ("cvode-", "scipy-", "gear"):
        markers = [method_style(n)["marker"] for n in BUILTIN_STYLES if n.startswith(family)]
        assert len(set(markers)) == len(markers), family


def builtin_methods():
    """The names of the registered methods this package registers (not a third-party plugin's)."""
    return sorted(n for n in registry.methods() if not registry.from_plugin("method", n))


def lab(color):
    """An sRGB ``#rrggbb`` in CIELAB (D65)."""
    rgb = [int(color[i:i + 2], 16) / 255 for i in (1, 3, 5)]
    r, g, b = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb]
    xyz = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047, 0.2126 * r + 0.7152 * g + 0.0722 * b, \
        (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883
    fx, fy, fz = [t ** (1 / 3) if t > 0.008856 else 7.787 * t + 16 / 116 for t in xyz]
    return 116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)


def delta_e(a, b):
    return math.dist(lab(a), lab(b))


def test_every_registered_builtin_method_has_its_own_fixed_style():
    names = builtin_methods()
    assert len(names) >= 20 and "gear-python" in names and "gear-k6" in names
    missing = [n for n in names if n not in BUILTIN_STYLES]
    assert not missing, f"built-in methods drawn with a hashed style: {missing}"
    pairs = {n: (method_style(n)["color"].lower(), method_style(n)["marker"]) for n in names}
    assert len(set(pairs.values())) == len(names)
    assert len({color for color, _ in pairs.values()}) == len(names)  # no colour twice either
    for a, b in itertools.combinations(names, 2):  # and none near another (scipy-bdf/radau were 16 apart)
        assert delta_e(pairs[a][0], pairs[b][0]) >= 15, (a, b)
    assert not {c.lower() for c in HASHED_COLORS} & {color for color, _ in pairs.values()}


def test_the_methods_of_one_family_have_distinct_colours_and_markers():
    groups = {}
    for name in builtin_methods():
        groups.setdefault(method_family(name), []).append(name)
    assert set(groups) == {"paper-rows", "implicit", "explicit", "fixed-step"}
    for family, names in groups.items():
        styles = [method_style(n) for n in names]
        assert len({s["marker"] for s in styles}) == len(names), family
        for a, b in itertools.combinations(names, 2):
            assert delta_e(method_style(a)["color"], method_style(b)["color"]) >= 30, (family, a, b)


def test_the_paper_rows_are_the_methods_of_table_1():
    from gear_harness.studies.comparison import READINGS

    assert PAPER_ROW_METHODS == {m for reading in READINGS for m in reading.methods.values()}


class Stub(Method):
    description = "a method for its traits only"

    def __init__(self, name, **traits):
        self.name, self.capabilities = name, Capabilities(**traits)

    def solve(self, problem, request):
        raise NotImplementedError


def test_a_family_follows_the_traits():
    assert [method_family(n) for n in ("gear-k", "taylor-2", "gear", "scipy-lsoda", "scipy-rk45", "heyoka",
                                       "rk4", "gear-k1", "adams")] == \
        ["paper-rows", "paper-rows", "implicit", "implicit", "explicit", "explicit", "fixed-step", "fixed-step",
         "fixed-step"]
    assert family_of("x", Capabilities(adaptive=True, fixed_step=True, implicit=True)) == "implicit"
    assert family_of("x", Capabilities(fixed_step=True, implicit=True)) == "fixed-step"
    assert family_of("x", None) == family_of("x", Capabilities()) == "other"
    assert family_of("taylor", None) == "paper-rows"
    from gear_harness.testing import registered

    with registered(Stub("my-fixed-plugin", fixed_step=True)), registered(Stub("my-stiff-plugin", adaptive=True,
                                                                                  implicit=True)):
        assert method_family("my-fixed-plugin") == "fixed-step"
        assert method_family("my-stiff-plugin") == "implicit"
    assert method_family("my-fixed-plugin") == "other"  # no longer registered: no known traits
    assert method_family("scipy-bdf+restart") == "implicit"  # a derived form has its base's traits


def test_a_crowded_diagram_is_split_by_family():
    few = ["gear", "rk4", "taylor"][:MAX_METHODS_PER_DIAGRAM]
    assert diagram_groups(few) == {None: sorted(few)}
    assert diagram_groups([]) == {}
    many = ["scipy-rk45", "gear", "rk4", "taylor", "scipy-bdf", "euler", "heyoka", "state-space", "cvode-bdf",
            "gear", "unknown-one"]
    assert len(set(many)) > MAX_METHODS_PER_DIAGRAM
    groups = diagram_groups(many)
    assert list(groups) == ["paper-rows", "implicit", "explicit", "fixed-step", "other"]
    assert groups == {"paper-rows": ["state-space", "taylor"], "implicit": ["cvode-bdf", "gear", "scipy-bdf"],
                      "explicit": ["heyoka", "scipy-rk45"], "fixed-step": ["euler", "rk4"], "other": ["unknown-one"]}
    assert set(FAMILIES) >= set(groups)
    # a family of its own larger than the limit stays one diagram
    assert diagram_groups([f"m{i}" for i in range(12)], family=lambda n: "other", limit=4) == \
        {"other": sorted(f"m{i}" for i in range(12))}


def test_a_figure_is_named_by_its_problem_parameters_and_family():
    assert figure_name("gear-pair", "backlash=exact", "implicit") == "wp-gear-pair-backlash-exact-implicit.png"
    assert figure_name("e5") == "wp-e5.png"
    assert figure_name("gear-pair", "Omega=0.8 zeta=0.05", "fixed-step") == \
        "wp-gear-pair-omega-0-8-zeta-0-05-fixed-step.png"
    assert name_part("A  b/../$c\u202e") == "a-b-c"
    long = figure_name("gear-pair", "x=" + "1" * 200, "paper-rows")
    assert len(long) <= FIGURE_NAME_LIMIT and long.startswith("wp-gear-pair-x-11") and long.endswith("-paper-rows.png")
    for name in (long, figure_name("P" * 80, "a=1", "explicit"), figure_name("gear-pair", "label=$ü €", None)):
        assert re.fullmatch(r"wp-[a-z0-9-]+\.png", name) and "--" not in name and len(name) <= FIGURE_NAME_LIMIT
    assert not re.search(r"-[0-9a-f]{8}\.png$", figure_name("gear-pair", "backlash=poly7", "implicit", taken={
        "wp-gear-pair-backlash-exact-implicit.png"}))


def test_a_name_collision_is_resolved_by_a_hash_and_only_then():
    taken = {"wp-p-label-a-b.png"}
    first = figure_name("p", "label=a b", None, taken, key='{"label": "a b"}')
    assert re.fullmatch(r"wp-p-label-a-b-[0-9a-f]{8}\.png", first)
    second = figure_name("p", "label=a-b", None, taken, key='{"label": "a-b"}')
    assert second != first and re.fullmatch(r"wp-p-label-a-b-[0-9a-f]{8}\.png", second)
    again = figure_name("p", "label=a b", None, taken | {first}, key='{"label": "a b"}')
    assert again == first.replace(".png", "-2.png")
    names = set()  # names cut to the limit (the parameters lost) stay within it with their suffix
    for i in range(3):
        name = figure_name("q" * 90, f"a={i}", "implicit", names, key=str(i))
        assert len(name) <= FIGURE_NAME_LIMIT and re.fullmatch(r"wp-q+-implicit(-[0-9a-f]{8})?\.png", name)
        names.add(name)
    assert len(names) == 3


def test_the_title_names_the_family_shown(plot):
    fig = plot(frame_of(adaptive("gear"), adaptive("scipy-bdf", 2.0)), group=FAMILIES["implicit"])
    assert fig._suptitle.get_text().startswith("p: work-precision of adaptive implicit methods (lower left")
    assert figure_title(frame_of(adaptive("gear")), "p").startswith("p: work-precision (lower left")


def test_a_name_without_a_fixed_style_gets_the_same_style_in_every_process():
    code = "from gear_harness.styles import method_style; print(method_style('my-plugin-solver'))"
    outputs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                              env={**os.environ, "PYTHONHASHSEED": seed}).stdout for seed in ("1", "2")}
    assert len(outputs) == 1 and outputs.pop().strip() == str(method_style("my-plugin-solver"))
    names = [f"plugin-{i}" for i in range(30)]
    assert len({tuple(method_style(n).values()) for n in names}) > 10  # spread, not one style for all


def test_a_method_has_its_style_whatever_the_other_methods(plot):
    small = plot(frame_of(adaptive("gear"), adaptive("rk4", 3.0)))
    large = plot(frame_of(adaptive("aaa-plugin", 2.0), adaptive("scipy-bdf", 5.0), adaptive("gear"),
                          adaptive("cvode-bdf", 0.5)))
    for fig in (small, large):
        for ax in fig.axes:
            (curve,) = gids(ax, "curve:gear")
            assert (curve.get_color(), curve.get_marker()) == (method_style("gear")["color"],
                                                               method_style("gear")["marker"])
        legend = {t.get_text(): h for t, h in zip(fig.legends[0].get_texts(), fig.legends[0].legend_handles)}
        assert legend["gear"].get_color() == method_style("gear")["color"]


# --- failed cells -----------------------------------------------------------------------------------------

def test_failed_cells_are_edge_markers_with_their_status(plot):
    failed = [row("euler", h=1e-2, status="diverged", nfev=400),
              row("rk4", h=1e-3, status="timeout", nfev=9e5),
              row("scipy-rk45", rtol=1e-8, status="failed", nfev=2e4),
              row("gear", rtol=1e-10, err=float("nan"), nfev=3e3, wall=2e-3)]  # ok, error not measured
    fig = plot(frame_of(adaptive("gear"), adaptive("cvode-bdf"), *failed))
    wall, nfev = fig.axes
    edges = gids(nfev, "edge:")
    assert len(edges) == 4
    assert sorted(float(e.get_xdata()[0]) for e in edges) == [400, 3e3, 2e4, 9e5]
    assert all(e.get_ydata()[0] == pytest.approx(1 - EDGE_BAND / 2) and e.get_marker() == EDGE_MARKER
               for e in edges)
    texts = " | ".join(t.get_text() for t in gids(nfev, "status:"))
    for status in ("diverged (h=1e-2)", "timeout (h=1e-3)", "failed (1e-8)", "error not measured (1e-10)"):
        assert status in texts
    # the wall panel has only the ok row without an error (the failed ones have no wall time), and says so
    assert len(gids(wall, "edge:")) == 1
    (note,) = gids(wall, "note:")
    assert "3 rows" in note.get_text() and "euler" in note.get_text() and "wall_median" in note.get_text()
    # every edge marker lies at the top, above each point that has an error
    top = min(e.get_transform().transform(e.get_xydata())[0][1] for e in edges)
    points = [y for c in gids(nfev, "curve:") for _, y in c.get_transform().transform(c.get_xydata())]
    assert top > max(points)
    assert any("not ok" in t.get_text() for t in fig.legends[0].get_texts())


def test_no_figure_when_no_cell_has_an_error_to_plot(plot):
    frame = frame_of(row("euler", h=1e-2, status="diverged", nfev=400), row("gear", rtol=1e-4, status="failed"))
    assert plot(frame) is None


def test_without_failed_cells_there_is_no_edge_entry(plot):
    fig = plot(frame_of(adaptive("gear")))
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["gear"]


# --- labels, titles, axes ---------------------------------------------------------------------------------

def test_setting_labels_are_short():
    assert short_number(1e-6) == "1e-6" and short_number(2.5e-3) == "2.5e-3" and short_number(10.0) == "1e1"
    assert setting_label(pd.Series(row("gear", rtol=1e-6))) == "1e-6"
    assert setting_label(pd.Series(row("rk4", h=0.001))) == "h=1e-3"


def test_points_are_labelled_with_their_setting(plot):
    fig = plot(frame_of(adaptive("gear")))
    for ax in fig.axes:
        labels = [t.get_text() for t in gids(ax, "setting:gear")]
        assert "1e-4" in labels and "1e-8" in labels and len(labels) == len(set(labels))


def test_title_names_the_problem_and_its_parameters(plot):
    exact = frame_of(adaptive("gear", params=GEAR_PAIR))
    poly = frame_of(adaptive("gear", params={**GEAR_PAIR, "backlash": "poly7"}))
    titles = [plot(f, "gear-pair").get_suptitle() for f in (exact, poly)]
    assert all(t.startswith("gear-pair") for t in titles) and titles[0] != titles[1]
    assert "backlash=exact" in titles[0] and "zeta=0.05" in titles[0] and "Omega=0.6648" in titles[0]
    assert "2 parameter sets" in figure_title(pd.concat([exact, poly]), "gear-pair")
    assert plot(exact, "gear-pair", title="My own title").get_suptitle() == "My own title"
    assert "\n" not in figure_title(frame_of(adaptive("gear")), "e5")  # no parameters: one line


def test_the_chosen_axes_are_plotted(plot):
    frame = frame_of(adaptive("gear"), adaptive("rk4", 2.0))
    frame["peak_angle_pct_err"] = [1e-3, 1e-5, 1e-7, 2e-3, 2e-5, 2e-7]
    fig = plot(frame, error="peak_angle_pct_err", costs=("nsteps", "nfev", "wall_median"))
    assert [ax.get_xlabel() for ax in fig.axes] == [COST_LABELS["nsteps"], COST_LABELS["nfev"],
                                                   COST_LABELS["wall_median"]]
    assert "accepted steps" in fig.axes[0].get_xlabel() and "[s]" in fig.axes[2].get_xlabel()
    assert "peak_angle_pct_err" in fig.axes[0].get_ylabel() and "[%]" in fig.axes[0].get_ylabel()
    (curve,) = gids(fig.axes[0], "curve:gear")
    assert list(curve.get_ydata()) == [1e-3, 1e-5, 1e-7]
    assert list(curve.get_xdata()) == list(frame["nsteps"][:3])
    # the default error: err_traj where there is one
    frame["err_traj"] = [5e-4, 5e-6, 5e-8, 1e-3, 1e-5, 1e-7]
    assert "err_traj" in plot(frame).axes[0].get_ylabel()


@pytest.mark.parametrize(("error", "costs", "bad", "allowed"), [
    ("nope", ("nfev",), "'nope'", "err_final, err_traj, peak_angle_pct_err"),
    (None, ("walltime",), "'walltime'", "wall_median"),
    (None, ("nfev", "nfev"), "'nfev'", "nsteps"),
    (None, (), "no cost column", "nfev"),
])
def test_a_bad_axis_is_refused_naming_the_allowed_ones(error, costs, bad, allowed):
    columns = list(frame_of(adaptive("gear")).columns) + ["peak_angle_pct_err"]
    with pytest.raises(ValueError) as info:
        validate_axes(columns, error, costs)
    assert bad in str(info.value) and allowed in str(info.value)
    with pytest.raises(ValueError):
        work_precision_plot(frame_of(adaptive("gear")), "p", error=error, costs=costs)


def test_validate_axes_returns_the_choice():
    assert validate_axes(["err_final"], None, "nfev") == (None, ("nfev",))
    assert validate_axes(["x_abs_err"], "x_abs_err", ["nlu", "njev"]) == ("x_abs_err", ("nlu", "njev"))
    assert error_columns(["a_pct_err", "method", "_pct_err"]) == ["err_final", "err_traj", "a_pct_err"]


# --- ticks and legend -------------------------------------------------------------------------------------

def visible_tick_labels(axis):
    low, high = sorted(axis.get_view_interval())
    return [t.label1 for t in axis.get_major_ticks()
            if t.label1.get_visible() and t.label1.get_text() and low <= t.get_loc() <= high]


@pytest.mark.parametrize("nfev_span", [(1.5e3, 7e3), (1.2e3, 2.5e5), (10, 1e9)])
def test_log_axes_have_few_tick_labels_that_do_not_overlap(plot, nfev_span):
    low, high = nfev_span
    rtols = np.logspace(-2, -12, 8)
    frame = frame_of([row("gear", rtol=r, err=r, nfev=n, wall=n * 1e-5, nsteps=n / 3)
                      for r, n in zip(rtols, np.geomspace(low, high, len(rtols)))])
    fig = plot(frame)
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            labels = visible_tick_labels(axis)
            if axis is ax.yaxis and ax is not fig.axes[0]:
                continue  # the shared y axis is labelled on the first panel only
            assert 2 <= len(labels) <= MAX_LOG_TICKS + 2, [t.get_text() for t in labels]
            boxes = [t.get_window_extent(renderer) for t in labels]
            assert not any(a.overlaps(b) for a, b in itertools.combinations(boxes, 2))
            assert not any(t.label1.get_visible() and t.label1.get_text() for t in axis.get_minor_ticks())


@pytest.mark.parametrize("count", [2, 20])
def test_the_legend_is_outside_every_panel(plot, count):
    names = list(BUILTIN_STYLES)[:count]
    frame = frame_of(*[adaptive(n, 1.0 + i) for i, n in enumerate(names)],
                     row("euler", h=1e-2, status="diverged", nfev=400))
    fig = plot(frame)
    renderer = fig.canvas.get_renderer()
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    assert len(legend.get_texts()) == len(set(names) | {"euler"}) + 1
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))
        assert not box.overlaps(ax.get_tightbbox(renderer))
    figure = fig.bbox
    assert figure.x0 <= box.x0 and box.x1 <= figure.x1 and figure.y0 <= box.y0 and box.y1 <= figure.y1


def test_setting_and_status_labels_stay_apart(plot):
    frame = frame_of(*[adaptive(n, 1.0 + 0.1 * i) for i, n in enumerate(list(BUILTIN_STYLES)[:12])],
                     *[row("rk4", h=h, status="timeout", nfev=1e4 * (1 + 0.01 * i)) for i, h in
                       enumerate((1e-1, 1e-2, 1e-3))])
    fig = plot(frame)
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        boxes = [t.get_window_extent(renderer) for t in gids(ax, "setting:") + gids(ax, "status:")]
        assert len(gids(ax, "status:")) == (3 if ax.get_xlabel() == COST_LABELS["nfev"] else 0)
        assert not any(a.overlaps(b) for a, b in itertools.combinations(boxes, 2))

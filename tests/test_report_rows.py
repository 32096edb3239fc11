"""No single row can break a report (issue 20, items 8 and 15): text that reaches a figure is never read as
mathtext, extreme values are clamped onto the axes, ``--replace`` removes only the files a report provably wrote,
URLs and bidirectional controls in plugin text are neutralised, and every bad output target is one line, exit 2.

The rows are crafted from one real row (pendulum, rk4, h=0.01), so that their fingerprints are current, and are
written to the database with plain SQL (as in ``tests/test_report_safety.py``): a row may hold any value a plugin
or a damaged store could put there. The exit codes are those of the real command line, run as a child process.
"""

import hashlib
import json
import os
import re
import sqlite3
import subprocess
import sys
import warnings

import matplotlib.cbook
import pandas as pd
import pytest

from gear_harness import report
from gear_harness.figures import work_precision_plot
from gear_harness.markdown import escape, plain
from gear_harness.report import write_report
from gear_harness.text import one_line

CLI_TIMEOUT = 180
MATH = "$x^$"  #: unbalanced mathtext: matplotlib raises ParseSyntaxException when it parses it
BIDI = "\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069\u200e\u200f\u061c"
BIDI_CONTROLS = re.compile(f"[{BIDI}]")
NO_ERROR = {"err_final": None, "err_traj": None, "scd": None}


@pytest.fixture
def craft(base_db, tmp_path):
    """``craft(*changes, name="rows.sqlite")``: a copy of the base store whose only rows are the real row with
    each of ``changes`` (a dict of fields) applied, each under its own key."""

    def make(*changes, name="rows.sqlite"):
        path = tmp_path / name
        with sqlite3.connect(base_db) as source, sqlite3.connect(path) as target:
            source.backup(target)
        conn = sqlite3.connect(path)
        try:
            key, text, run_id = conn.execute("SELECT key, row, run_id FROM results").fetchone()
            base = json.loads(text)
            with conn:
                conn.execute("DELETE FROM results")
                for i, change in enumerate(changes):
                    row = {**base, **change, "key": f"{key}#crafted-{i}"}
                    conn.execute(
                        "INSERT INTO results (key, problem, method, setting, status, problem_hash, method_hash, "
                        "reference_hash, run_id, finished, row) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        (row["key"], row["problem"], row["method"], row["setting"], row["status"],
                         row["problem_hash"], row["method_hash"], row["reference_hash"], run_id,
                         "2024-01-01T00:00:00+00:00", json.dumps(row)))
        finally:
            conn.close()
        return str(path)

    return make


def cli(cwd, *args):
    """``python -m gear_harness <args>`` in ``cwd``: (exit code, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "gear_harness", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=CLI_TIMEOUT, env=dict(os.environ))
    return proc.returncode, proc.stdout, proc.stderr


def base_row(base_db) -> dict:
    with sqlite3.connect(base_db) as conn:
        return json.loads(conn.execute("SELECT row FROM results").fetchone()[0])


def frame_of(base_db, *changes) -> pd.DataFrame:
    """The base row with each of ``changes`` applied, as a frame of stored rows."""
    base = base_row(base_db)
    return pd.DataFrame([{**base, **change} for change in changes])


# --- text into figures: never mathtext ----------------------------------------------------------------

FIELDS_WITH_MATH = {
    "method": {"method": MATH},
    "problem": {"problem": MATH},
    "parameter": {"problem": "plugin-problem", "params": json.dumps({"label": MATH})},
    "setting": {"setting": f"h={MATH}", "h": None},
    "status": {"status": MATH, **NO_ERROR},
}


def figure_texts(fig) -> list:
    """Every text artist of ``fig`` that shows row text: title, legend, labels beside points, notes."""
    texts = [fig._suptitle, *[t for legend in fig.legends for t in legend.get_texts()]]
    for ax in fig.axes:
        texts += [t for t in ax.texts if (t.get_gid() or "").split(":")[0] in {"status", "setting", "note"}]
    return [t for t in texts if t is not None]


@pytest.mark.parametrize("field", sorted(FIELDS_WITH_MATH))
def test_row_text_with_mathtext_is_drawn_literally(base_db, field, tmp_path):
    change = FIELDS_WITH_MATH[field]
    first = change if field in {"method", "problem", "parameter"} else {}  # one problem, one parameter set
    frame = frame_of(base_db, first, {"setting": "h=0.02", "h": 0.02, **change})
    fig = work_precision_plot(frame, frame["problem"].iloc[-1])
    fig.savefig(tmp_path / "wp.png", format="png")  # rendering parses every text: it must not raise
    for text in figure_texts(fig):
        assert not matplotlib.cbook.is_math_text(text.get_text()), text.get_text()
    shown = [t.get_text().replace("\\$", "$") for t in figure_texts(fig)]
    assert any(MATH in t for t in shown)  # shown as written, dollars and all


def test_a_given_title_with_mathtext_is_drawn_literally(base_db, tmp_path):
    fig = work_precision_plot(frame_of(base_db, {}), "pendulum", title=f"a {MATH} title")
    fig.savefig(tmp_path / "wp.png", format="png")
    assert fig._suptitle.get_text() == "a \\$x^\\$ title"


def test_report_command_survives_mathtext_in_every_field(craft, tmp_path):
    db = craft({}, *({"setting": f"h=0.0{i + 2}", "h": 0.01 * (i + 2), **FIELDS_WITH_MATH[field]}
                     for i, field in enumerate(sorted(FIELDS_WITH_MATH))))
    code, out, err = cli(tmp_path, "report", "--name", "r", "--db", db)
    assert (code, err) == (0, ""), err
    assert "wrote results/r/report.md" in out


# --- extreme values: clamped onto the axes ------------------------------------------------------------

EXTREMES = {
    "error 1.19e308": {"err_final": 1.19e308, "err_traj": 1.19e308},
    "largest error": {"err_final": 1.7976931348623157e308, "err_traj": 1.7976931348623157e308},
    "subnormal error": {"err_final": 5e-324, "err_traj": 5e-324},
    "huge cost": {"wall_median": 1e308, "nfev": 1.7e308},
    "subnormal cost": {"wall_median": 5e-324, "nfev": 1},
}


@pytest.mark.parametrize("what", sorted(EXTREMES))
def test_extreme_values_are_clamped_onto_the_axes(base_db, what, tmp_path):
    frame = frame_of(base_db, {}, {"setting": "h=0.02", "h": 0.02, **EXTREMES[what]})
    fig = work_precision_plot(frame, "pendulum")
    fig.savefig(tmp_path / "wp.png", format="png")
    for ax in fig.axes:
        low, high = ax.get_ylim()
        left, right = ax.get_xlim()
        assert 0 < low < high < float("inf") and 0 < left < right < float("inf")
        points = [xy for line in ax.get_lines() if (line.get_gid() or "").startswith("curve:")
                  for xy in line.get_xydata()]
        assert len(points) == 2  # both rows drawn: the extreme one at the edge of what an axis holds
        for x, y in points:
            assert left <= x <= right and low <= y <= high


def test_report_of_extreme_values_is_written(craft, tmp_path):
    db = craft({}, *({"setting": f"h=0.0{i + 2}", "h": 0.01 * (i + 2), **EXTREMES[what]}
                     for i, what in enumerate(sorted(EXTREMES))))
    text = write_report("r", db=db, results_dir=tmp_path / "out").read_text(encoding="utf-8")
    assert "1.190e+308" in text  # the table keeps the value; only the figure clamps it


def test_report_command_survives_an_error_of_1e308(craft, tmp_path):
    db = craft({}, {"setting": "h=0.02", "h": 0.02, **EXTREMES["error 1.19e308"]})
    code, out, err = cli(tmp_path, "report", "--name", "r", "--db", db)
    assert (code, err) == (0, ""), err


# --- --replace removes only what a report wrote -------------------------------------------------------


def two_problem_store(craft):
    """Rows of pendulum and of a second problem (not registered here, so never stale): a report of all of them
    writes wp-pendulum.png and wp-second.png, one of pendulum alone only wp-pendulum.png."""
    return craft({}, {"problem": "second"})


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_report_json_records_the_hash_of_every_file_it_wrote(craft, tmp_path):
    folder = write_report("r", db=two_problem_store(craft), results_dir=tmp_path).parent
    record = json.loads((folder / "report.json").read_text())
    written = set(record["files"]) - {"report.json"}
    assert written == {"report.md", "wp-pendulum.png", "wp-second.png"}
    assert record["sha256"] == {name: digest(folder / name) for name in written}


def test_replace_removes_its_own_orphaned_figure_and_keeps_a_listed_user_file(craft, tmp_path):
    db = two_problem_store(craft)
    folder = write_report("r", db=db, results_dir=tmp_path).parent
    notes = folder / "my-notes.txt"
    notes.write_text("mine")
    record = json.loads((folder / "report.json").read_text())
    record["files"].append("my-notes.txt")  # a report.json that lists a file the report did not write
    (folder / "report.json").write_text(json.dumps(record))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        write_report("r", db=db, problems=["pendulum"], results_dir=tmp_path, replace=True)
    assert not (folder / "wp-second.png").exists()  # written by the old report, unchanged since: removed
    assert notes.read_text() == "mine"
    kept = [str(w.message) for w in caught if issubclass(w.category, report.KeptFileWarning)]
    assert len(kept) == 1 and "my-notes.txt" in kept[0] and "wp-second.png" not in kept[0]


def test_replace_keeps_a_listed_figure_changed_since_the_report_wrote_it(craft, tmp_path):
    db = two_problem_store(craft)
    folder = write_report("r", db=db, results_dir=tmp_path).parent
    (folder / "wp-second.png").write_bytes(b"edited by hand")
    with pytest.warns(report.KeptFileWarning, match="wp-second.png"):
        write_report("r", db=db, problems=["pendulum"], results_dir=tmp_path, replace=True)
    assert (folder / "wp-second.png").read_bytes() == b"edited by hand"


def test_replace_after_an_old_report_json_without_hashes_removes_nothing_and_says_so(craft, tmp_path):
    db = two_problem_store(craft)
    folder = tmp_path / "results" / "r"
    write_report("r", db=db, results_dir=tmp_path / "results")
    record = json.loads((folder / "report.json").read_text())
    del record["sha256"]  # as written before reports recorded hashes
    record["files"].append("my-notes.txt")
    (folder / "report.json").write_text(json.dumps(record))
    (folder / "my-notes.txt").write_text("mine")
    code, out, err = cli(tmp_path, "report", "--name", "r", "-p", "pendulum", "--db", db, "--replace")
    assert code == 0, err
    assert (folder / "my-notes.txt").read_text() == "mine" and (folder / "wp-second.png").exists()
    (line,) = err.splitlines()
    assert line.startswith("gear-harness: note: ") and "my-notes.txt" in line and "wp-second.png" in line
    assert "no hash" in line


# --- URLs and bidirectional controls in plugin text ---------------------------------------------------

URLS = ["see https://evil.example/login now", "key:someone@evil.example", "_https://evil.example_",
        "HTTP://EVIL.EXAMPLE", "ftp://files.example/x",
        "www.evil.example/path", "write to someone@evil.example", "mailto:someone@evil.example",
        "xmpp:someone@evil.example/x", "a https://one.example|https://two.example b",
        "<https://evil.example>", "[x](https://evil.example)", "javascript://evil.example/%0aalert(1)"]


def outside_code(markdown: str) -> str:
    """``markdown`` without its code spans (a renderer links nothing inside one)."""
    return re.sub(r"(`+)(?!`).*?(?<!`)\1(?!`)", " ", markdown)


def bare_link(text: str) -> bool:
    """Whether ``text`` holds what a GitHub-flavoured renderer turns into a link on its own."""
    return bool(re.search(r"://|www\.|@[A-Za-z0-9-]+\.|mailto:|xmpp:", text, re.IGNORECASE))


@pytest.mark.parametrize("function", [escape, plain])
@pytest.mark.parametrize("text", URLS)
def test_bare_urls_become_code_spans(function, text):
    out = function(text)
    assert bare_link(text) and not bare_link(outside_code(out)), out
    assert "|" not in outside_code(out).replace("\\|", "")  # still one table cell


def test_a_url_in_a_code_span_is_shown_as_written():
    assert escape("see https://evil.example/a&b<c> now") == "see `https://evil.example/a&b`&lt;c&gt; now"
    assert escape("x https://a.example/`tick`") == "x `https://a.example/`\\`tick\\`"
    assert escape("key:someone@evil.example") == "key:`someone@evil.example`"


@pytest.mark.parametrize("function", [escape, plain, one_line])
def test_bidi_controls_are_neutralised(function):
    out = function(f"abc{BIDI}def")
    assert not BIDI_CONTROLS.search(out) and "abc" in out and "def" in out
    assert out.count("\ufffd") == len(BIDI)  # shown as replacement characters: never silently dropped


def test_report_md_has_no_bare_url_and_no_bidi_control(craft, tmp_path):
    message = "failed, see https://evil.example/fix \u202eTXT.EXE\u202c or www.evil.example"
    db = craft({"problem_description": "from https://evil.example/doc \u2067x\u2069"},
               {"setting": "h=0.02", "h": 0.02, "status": "failed", "message": message, **NO_ERROR},
               {"setting": "h=0.05", "h": 0.05, "method_distribution": "plugin 1.0 https://evil.example/pkg"})
    text = write_report("r", db=db, results_dir=tmp_path / "out").read_text(encoding="utf-8")
    assert not BIDI_CONTROLS.search(text)
    lines = [line for line in text.splitlines() if "evil.example" in line]
    assert len(lines) >= 3
    for line in lines:
        assert not bare_link(outside_code(line)), line


# --- bad output targets: one line, exit 2 -------------------------------------------------------------


def one_error_line(err: str) -> str:
    (line,) = err.splitlines()
    assert line.startswith("gear-harness: error: ") and "Errno" not in line, line
    return line


@pytest.mark.parametrize("target", ["", ".", "folder", "folder/", "afile/x.csv", "fifo", "new/"])
def test_export_to_a_bad_target_exits_2_with_one_line(base_db, tmp_path, target):
    (tmp_path / "folder").mkdir()
    (tmp_path / "afile").write_text("a file")
    os.mkfifo(tmp_path / "fifo")
    code, out, err = cli(tmp_path, "export", "--db", base_db, "--out", target)
    assert code == 2, err
    line = one_error_line(err)
    assert repr(target) in line or f"'{target.rstrip('/')}'" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "fifo", "folder"]  # nothing written
    assert list((tmp_path / "folder").iterdir()) == []


@pytest.mark.parametrize("layout", ["results/r a file", "results a file", "report.md a folder"])
def test_report_to_a_bad_target_exits_2_with_one_line(base_db, tmp_path, layout):
    if layout == "results/r a file":
        (tmp_path / "results").mkdir()
        (tmp_path / "results" / "r").write_text("a file")
    elif layout == "results a file":
        (tmp_path / "results").write_text("a file")
    else:
        (tmp_path / "results" / "r" / "report.md").mkdir(parents=True)
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    code, out, err = cli(tmp_path, "report", "--name", "r", "--db", base_db, "--replace")
    assert code == 2, err
    assert "results" in one_error_line(err)
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before


def test_report_to_a_figure_name_taken_by_a_folder_exits_2_and_puts_nothing_in_place(base_db, tmp_path):
    (tmp_path / "results" / "r" / "wp-pendulum.png").mkdir(parents=True)
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    code, out, err = cli(tmp_path, "report", "--name", "r", "--db", base_db)
    assert code == 2, err
    assert "wp-pendulum.png" in one_error_line(err) and "a folder" in err
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before  # no report.md either


@pytest.mark.parametrize("results_dir, name", [("results-file", "r"), (".", "folder")])
def test_write_report_to_a_bad_folder_is_a_target_error(base_db, tmp_path, results_dir, name):
    (tmp_path / "results-file").write_text("a file")  # a file where the results folder should be
    (tmp_path / "folder" / "report.md").mkdir(parents=True)  # a folder where report.md should be
    with pytest.raises(report.TargetError, match="results-file' is a file|report.md' is a folder"):
        write_report(name, db=str(base_db), results_dir=tmp_path / results_dir)
    assert (tmp_path / "results-file").read_text() == "a file"
    assert [p.name for p in (tmp_path / "folder").iterdir()] == ["report.md"]


# --- a figure that still cannot be drawn: left out, said, and the report written -----------------------


def test_a_figure_that_cannot_be_drawn_is_left_out_and_said(craft, tmp_path, monkeypatch):
    db = two_problem_store(craft)
    real = report.work_precision_plot

    def broken_for_second(frame, problem, **options):
        if problem == "second":
            raise OverflowError("(34, 'Numerical result out of range')")
        return real(frame, problem, **options)

    monkeypatch.setattr(report, "work_precision_plot", broken_for_second)
    with pytest.warns(report.FigureWarning, match="second.*OverflowError"):
        path = write_report("r", db=db, results_dir=tmp_path)
    text = path.read_text(encoding="utf-8")
    assert "![work-precision diagram of pendulum](wp-pendulum.png)" in text
    assert "could not be drawn (OverflowError" in text and "wp-second.png" not in text
    record = json.loads((path.parent / "report.json").read_text())
    assert sorted(p.name for p in path.parent.iterdir()) == sorted(record["files"])  # no half-written figure
    assert "wp-second.png" not in record["files"]


def test_staged_write_that_raises_leaves_no_file_and_lists_none(tmp_path):
    from gear_harness.atomic import Staged

    def half(target):
        target.write_bytes(b"half")
        raise RuntimeError("drawing failed")

    with Staged(tmp_path) as staged:
        with pytest.raises(RuntimeError):
            staged.write("a.png", half)
        staged.write("b.txt", lambda target: target.write_text("b"))
        staged.commit()
    assert [p.name for p in tmp_path.iterdir()] == ["b.txt"] and staged.names == ["b.txt"]
    assert staged.sha256 == {"b.txt": hashlib.sha256(b"b").hexdigest()}


def test_stale_rows_rerun_commands_hold_no_bidi_control(craft, tmp_path):
    db = craft({}, {"setting": "h=0.02", "h": 0.02, "problem_hash": "changed since",
                    "params": json.dumps({"label": "abc\u202etxt.exe"})})
    text = write_report("r", db=db, results_dir=tmp_path).read_text(encoding="utf-8")
    assert "left out as stale" in text and "abc\ufffdtxt.exe" in text
    assert not BIDI_CONTROLS.search(text)


# --- a damaged or hand-edited row: shown or left out with a note, never a failed report ----------------

DAMAGED = {
    "method None": {"method": None},
    "method a number": {"method": 1.0},
    "host a number": {"host": 1.0},
    "rounds inf": {"rounds": "inf"},
    "BLAS threads 1e400": {"blas_threads": "1e400"},
}


@pytest.mark.parametrize("what", sorted(DAMAGED))
def test_a_damaged_row_does_not_fail_the_report(craft, tmp_path, what):
    db = craft({}, {"setting": "h=0.02", "h": 0.02, **DAMAGED[what]})
    text = write_report("r", db=db, results_dir=tmp_path).read_text(encoding="utf-8")
    assert "## pendulum" in text and "## Provenance" in text


@pytest.mark.parametrize("params", ["abc", None, "[1, 2]"])
def test_a_row_whose_parameters_are_no_json_object_is_left_out_and_said(craft, tmp_path, params):
    db = craft({}, {"setting": "h=0.02", "h": 0.02, "params": params})
    code, out, err = cli(tmp_path, "report", "--name", "r", "--db", db)
    assert code == 0, err
    (line,) = err.splitlines()
    assert line.startswith("gear-harness: note: left out 1 stored row ") and "pendulum / rk4" in line
    text = (tmp_path / "results" / "r" / "report.md").read_text(encoding="utf-8")
    assert "1 cells" in text  # the good row, alone


def test_report_command_on_a_full_disk_exits_2_with_one_line_and_keeps_the_old_report(craft, tmp_path, monkeypatch,
                                                                                       capsys):
    import errno
    from pathlib import Path

    from gear_harness.cli import main

    db = craft({})
    monkeypatch.chdir(tmp_path)
    assert main(["report", "--name", "r", "--db", db]) == 0
    folder = tmp_path / "results" / "r"
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    capsys.readouterr()
    original = Path.write_text

    def full_disk(self, *args, **kwargs):
        if self.parent.resolve() == folder.resolve():
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full_disk)
    assert main(["report", "--name", "r", "--db", db, "--title", "new"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "'results/r'" in line and "No space left on device" in line
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_export_from_python_refuses_a_folder_before_making_anything(tmp_path):
    """The package API checks its target as the CLI does: a folder where the file is wanted is a TargetError."""
    import pandas as pd

    from gear_harness.atomic import TargetError
    from gear_harness.export import export

    folder = tmp_path / "out"
    folder.mkdir()
    with pytest.raises(TargetError, match="folder"):
        export(pd.DataFrame({"a": [1]}), folder)
    assert list(folder.iterdir()) == []


# --- crowded diagrams split by family, descriptive figure names (issue 22) ------------------------------------

def curves(methods, params=None, problem="second"):
    """Rows of each of ``methods`` at two settings (an rtol pair or an h pair, by the method's family), in the
    parameter set ``params`` (a dict; None: the base row's) of ``problem``."""
    from gear_harness.styles import method_family

    rows = []
    for i, method in enumerate(methods):
        fixed = method_family(method) in ("fixed-step", "paper-rows")
        for j, value in enumerate((1e-2, 1e-3) if fixed else (1e-4, 1e-7)):
            change = {"problem": problem, "method": method, "setting": f"h={value:g}" if fixed else f"rtol={value:g}",
                      "h": value if fixed else None, "rtol": None if fixed else value,
                      "err_final": (1 + i) * value ** (2 if fixed else 1), "err_traj": None,
                      "nfev": 1000 * (1 + i) * (j + 1), "wall_median": 1e-3 * (1 + i) * (j + 1)}
            if params is not None:
                change["params"] = json.dumps(params, sort_keys=True)
            rows.append(change)
    return rows


@pytest.fixture
def current(monkeypatch):
    """Every row current: the crafted rows take the names of built-in methods whose fingerprints they lack."""
    monkeypatch.setattr(report, "stale_reasons", lambda frame: pd.Series("", index=frame.index, dtype=object))


CROWDED = ["taylor", "state-space", "gear", "scipy-bdf", "scipy-radau", "scipy-rk45", "scipy-dop853", "rk4", "euler"]


def test_a_crowded_problem_gets_one_diagram_per_family_with_descriptive_names(craft, current, tmp_path):
    from gear_harness.styles import FAMILIES, MAX_METHODS_PER_DIAGRAM

    assert len(CROWDED) > MAX_METHODS_PER_DIAGRAM
    folder = write_report("r", db=craft(*curves(CROWDED)), results_dir=tmp_path).parent
    figures = {p.name for p in folder.glob("*.png")}
    assert figures == {"wp-second-best.png", "wp-second-paper-rows.png", "wp-second-implicit.png",
                       "wp-second-explicit.png", "wp-second-fixed-step.png"}
    text = (folder / "report.md").read_text()
    for family in ("paper-rows", "implicit", "explicit", "fixed-step"):
        assert f"![work-precision diagram of second ({escape(FAMILIES[family])})](wp-second-{family}.png)" in text
    assert "9 methods, too many for one diagram" in text and "Overview: each family's best" in text
    assert set(json.loads((folder / "report.json").read_text())["files"]) >= figures


def test_a_few_methods_share_one_diagram(craft, current, tmp_path):
    folder = write_report("r", db=craft(*curves(CROWDED[:3])), results_dir=tmp_path).parent
    assert {p.name for p in folder.glob("*.png")} == {"wp-second.png"}


def test_parameter_sets_name_their_figures_by_what_differs_and_only_a_collision_gets_a_hash(craft, current,
                                                                                         tmp_path):
    db = craft(*curves(CROWDED[:2], {"length": 1.0, "g": 9.8}), *curves(CROWDED[:2], {"length": 2.5, "g": 9.8}),
               *curves(CROWDED[:2], {"label": "a b"}, "third"), *curves(CROWDED[:2], {"label": "a-b"}, "third"))
    folder = write_report("r", db=db, results_dir=tmp_path).parent
    figures = sorted(p.name for p in folder.glob("*.png"))
    assert figures[:2] == ["wp-second-length-1.png", "wp-second-length-2-5.png"]
    third = figures[2:]
    assert len(third) == 2 and "wp-third-label-a-b.png" in third  # the two sets' names would be the same
    (other,) = set(third) - {"wp-third-label-a-b.png"}
    assert re.fullmatch(r"wp-third-label-a-b-[0-9a-f]{8}\.png", other)
    text = (folder / "report.md").read_text()
    assert all(f"]({name})" in text for name in figures)

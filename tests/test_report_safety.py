"""Report safety: atomic output, clean text, a read-only store, errors not measured made visible, no live
links from foreign text, plugin provenance, failures listed.

The rows are crafted from one real row (pendulum, rk4, h=0.01), so their fingerprints are current and
the report shows them. They are written to the database with plain SQL, not :meth:`Store.put`, so that
a row holding bad text reaches the report even if the store cleans the text it is given.
"""

import errno
import json
import re
import sqlite3

import matplotlib.figure
import pytest

from gear_harness.cli import main
from gear_harness.report import escape, plain, write_report
from gear_harness.text import clean_text

DROP = object()  #: a crafted row's field set to this is left out of the row
UNMEASURED = {"err_final": DROP, "err_traj": DROP, "scd": DROP, "mescd": DROP, "at_reference_accuracy": DROP}


@pytest.fixture
def craft(base_db, tmp_path):
    """``craft(*changes, path=None)``: a copy of the base store whose only rows are the real row with each
    of ``changes`` (a dict of fields) applied, each under its own key; adds to ``path`` when given."""

    def make(*changes, path=None):
        if path is None:
            path = tmp_path / "results.sqlite"
            with sqlite3.connect(base_db) as source, sqlite3.connect(path) as target:
                source.backup(target)
        conn = sqlite3.connect(path)
        try:
            key, text, run_id = conn.execute("SELECT key, row, run_id FROM results ORDER BY key").fetchone()
            base = json.loads(text)
            with conn:
                if not key.count("#crafted"):
                    conn.execute("DELETE FROM results WHERE key = ?", (key,))
                count = conn.execute("SELECT COUNT(*) FROM results").fetchone()[0]
                for i, change in enumerate(changes, start=count):
                    row = {k: v for k, v in {**base, **change}.items() if v is not DROP}
                    row["key"] = f"{base['key'].split('#')[0]}#crafted-{i}"
                    conn.execute(
                        "INSERT INTO results (key, problem, method, setting, status, problem_hash, method_hash, "
                        "reference_hash, run_id, finished, row) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        (row["key"], row["problem"], row["method"], clean_text(row["setting"]), row["status"],
                         row["problem_hash"], row["method_hash"], row["reference_hash"], run_id,
                         "2024-01-01T00:00:00+00:00", json.dumps(row)))
        finally:
            conn.close()
        return str(path)

    return make


def report_text(db, tmp_path, name="r", **kwargs):
    """Write the report and return its text, decoded strictly as UTF-8."""
    path = write_report(name, db=db, results_dir=tmp_path / "out", **kwargs)
    return path.read_bytes().decode("utf-8")


def folder_bytes(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def section(text, heading):
    """The lines of the section under the first heading ending in ``heading``, up to the next heading."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("#") and line.endswith(heading))
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("#")), len(lines))
    return lines[start + 1:end]


# --- text from the store -------------------------------------------------------------------------


@pytest.mark.parametrize("function", [escape, plain])
def test_escape_and_plain_clean_surrogates_nuls_and_controls(function):
    out = function("a\udcff b\x00c\x1bd\x7f")
    assert out == "a\ufffd b\ufffdc\ufffdd\ufffd"
    out.encode("utf-8")


LINKS = [
    "[click](javascript:alert(1))",
    "[x](JavaScript:alert(document.cookie) 'title')",
    "![](javascript:alert(1))",
    "![img](data:image/svg+xml;base64,PHN2Zz4=)",
    "<javascript:alert(1)>",
    "<vbscript:msgbox(1)>",
    "see javascript:alert(1) and VBScript:x and data:text/html,<script>alert(1)</script>",
    "\\[x\\](javascript:alert(1))",
    "[a]\n(javascript:alert(1))",
    "[ref]: javascript:alert(1)",
]


@pytest.mark.parametrize("function", [escape, plain])
@pytest.mark.parametrize("text", LINKS)
def test_escape_and_plain_leave_no_live_link(function, text):
    out = function(text)
    lower = out.lower()
    for scheme in ("javascript:", "vbscript:", "data:"):
        assert scheme not in lower
    assert "](" not in out and "![" not in out and "<" not in out
    # every square bracket is escaped by a backslash that is not itself escaped
    assert not re.search(r"(?<!\\)(\\\\)*[\[\]]", out)
    if "javascript" in lower:
        assert "javascript&#58;" in lower


def test_stored_bad_text_never_reaches_the_report(craft, tmp_path):
    bad = "bad \udcff byte, a \x00 NUL, [x](javascript:alert(1)) and <javascript:alert(2)>"
    db = craft({"status": "failed", "message": bad, "setting": "h=0.01 \udcff", **UNMEASURED},
               {"problem_description": "pendulum \udcff\x00 ![](javascript:alert(3))"})
    text = report_text(db, tmp_path, title="title \udcff\x00")
    assert "\udcff" not in text and "\x00" not in text and "\ufffd" in text
    assert "javascript:" not in text.lower() and "](javascript" not in text.lower()
    assert "# title \ufffd\ufffd" in text
    assert any(line.startswith("| rk4 ") and "bad \ufffd byte, a \ufffd NUL" in line
               for line in section(text, "Not ok"))


# --- atomic output -------------------------------------------------------------------------------


def full_disk(target_folder, original):
    """A writer like ``original(self, data, ...)`` that, for a file in ``target_folder``, writes part of
    the data and then fails as a full disk does."""

    def write(self, data, *args, **kwargs):
        from pathlib import Path

        if Path(self).parent != target_folder:
            return original(self, data, *args, **kwargs)
        with open(self, "w", encoding="utf-8") as f:
            f.write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    return write


def partial_png(target_folder, original):
    """``Figure.savefig`` that, for a file in ``target_folder``, writes a truncated PNG and then fails."""

    def savefig(self, fname, *args, **kwargs):
        from pathlib import Path

        if Path(fname).parent != target_folder:
            return original(self, fname, *args, **kwargs)
        Path(fname).write_bytes(b"\x89PNG\r\n\x1a\n truncated")
        raise OSError(errno.ENOSPC, "No space left on device")

    return savefig


@pytest.mark.parametrize("what", ["markdown", "figure"])
def test_a_report_failing_while_writing_leaves_the_previous_one(craft, tmp_path, monkeypatch, what):
    from pathlib import Path

    db = craft({})
    report_text(db, tmp_path)
    folder = tmp_path / "out" / "r"
    before = folder_bytes(folder)
    assert set(before) == {"report.md", "report.json", "wp-pendulum.png"}
    if what == "markdown":
        monkeypatch.setattr(Path, "write_text", full_disk(folder, Path.write_text))
    else:
        monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                            partial_png(folder, matplotlib.figure.Figure.savefig))
    with pytest.raises(OSError, match="No space left"):
        write_report("r", db=db, results_dir=tmp_path / "out", title="a new title")
    assert folder_bytes(folder) == before  # byte-identical, and no temporary file left


def test_a_report_failing_part_way_keeps_the_old_figures_and_leaves_no_temporary_file(craft, tmp_path,
                                                                                      monkeypatch):
    import gear_harness.report

    db = craft({})
    report_text(db, tmp_path)
    folder = tmp_path / "out" / "r"
    before = folder_bytes(folder)
    craft({"setting": "h=0.02", "h": 0.02, "err_final": 1e-3, "err_traj": 1e-3, "nfev": 2000}, path=db)

    def broken(*args, **kwargs):
        raise RuntimeError("the provenance could not be read")

    monkeypatch.setattr(gear_harness.report, "provenance_section", broken)
    with pytest.raises(RuntimeError, match="provenance"):
        write_report("r", db=db, results_dir=tmp_path / "out")
    assert folder_bytes(folder) == before
    monkeypatch.undo()
    report_text(db, tmp_path)  # and once it works, the new report and figure are in place
    after = folder_bytes(folder)
    assert set(after) == set(before) and after["wp-pendulum.png"] != before["wp-pendulum.png"]
    assert "h=0.02" in after["report.md"].decode("utf-8")


# --- the store is only read ----------------------------------------------------------------------


def test_report_does_not_create_a_missing_database(tmp_path):
    from gear_harness.store import StoreError

    missing = tmp_path / "absent" / "r.sqlite"
    with pytest.raises(StoreError) as info:
        write_report("r", db=missing, results_dir=tmp_path / "out")
    assert info.value.exit_code == 2
    assert not missing.parent.exists() and not (tmp_path / "out").exists()


def test_report_command_does_not_create_a_missing_database(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    missing = tmp_path / "absent" / "r.sqlite"
    assert main(["report", "--name", "r", "--db", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err
    assert not missing.parent.exists() and not (tmp_path / "results").exists()


# --- what the rows say ---------------------------------------------------------------------------


def test_errors_not_measured_are_shown_with_their_reason(craft, tmp_path):
    db = craft({},
               {"setting": "h=0.01 wrong shape", **UNMEASURED,
                "metrics_message": "metrics not computed: ValueError: the reference has 3 components, not 2"},
               {"setting": "h=0.01 no reference", **UNMEASURED, "reference_status": "timeout",
                "reference_message": "the reference took longer than 600 s"},
               {"setting": "h=0.01 crashed", "status": "failed", "message": "RuntimeError: boom", **UNMEASURED})
    text = report_text(db, tmp_path)
    assert "4 cells: 1 ok, 2 ok but errors not measured" in text and "1 not ok" in text
    reasons = section(text, "Errors not measured")
    assert any("| h=0.01 wrong shape |" in line and "3 components, not 2" in line for line in reasons)
    assert any("| h=0.01 no reference |" in line and "reference timeout: the reference took longer than 600 s"
               in line for line in reasons)
    assert not any("crashed" in line for line in reasons)  # not ok: listed under "Not ok", with its message
    summary = [line for line in text.splitlines() if line.startswith("| rk4 ") and line.count("|") > 10]
    for label in ("wrong shape", "no reference"):
        line = next(line for line in summary if f"| h=0.01 {label} " in line)
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[2] == "ok, errors not measured" and cells[3:6] == ["n/a", "n/a", "n/a"]
    measured = next(line for line in summary if "| h=0.01 " in line and "ok, errors" not in line)
    assert "n/a" not in measured


@pytest.mark.parametrize("status", ["interrupted", "failed", "timeout", "diverged"])
def test_failures_are_listed_as_not_ok(craft, tmp_path, status):
    db = craft({}, {"setting": "h=0.001", "h": 0.001, "status": status, "message": f"the cell was {status}",
                    **UNMEASURED})
    text = report_text(db, tmp_path)
    assert "2 cells: 1 ok, 1 not ok" in text
    assert any(f"| {status} | the cell was {status} |" in line for line in section(text, "Not ok"))


def test_provenance_names_the_distributions_of_methods_and_problems(craft, tmp_path):
    db = craft({"method_distribution": "gear-harness 0.1.0", "problem_distribution": "gear-harness 0.1.0"},
               {"setting": "h=0.02", "h": 0.02, "method_distribution": "my-plugin 2.0 | <b>",
                "problem_distribution": "gear-harness 0.1.0"},
               {"setting": "h=0.05", "h": 0.05, "method_distribution": None, "problem_distribution": None})
    lines = section(report_text(db, tmp_path), "Provenance")
    assert "| distribution | used for |" in lines
    assert "| gear-harness 0.1.0 | methods rk4; problems pendulum |" in lines
    assert "| my-plugin 2.0 \\| &lt;b&gt; | methods rk4 |" in lines
    assert "| none recorded (registered at run time) | methods rk4; problems pendulum |" in lines


def test_provenance_has_no_distribution_table_for_rows_without_one(craft, tmp_path):
    db = craft({"method_distribution": DROP, "problem_distribution": DROP})
    assert "| distribution |" not in report_text(db, tmp_path)

"""A report records its query (report.json, and the regenerating command in report.md) and never silently
replaces a report made by another query (issue 9, section 3)."""

import json
import shlex

import pytest

from gear_harness.cli import main
from gear_harness.report import write_report
from gear_harness.runner import Matrix, RunOptions, run_matrix

PROBLEMS = ["dahlquist", "pendulum:t_end=1"]


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("store") / "q.sqlite"
    run_matrix(Matrix(problems=PROBLEMS, methods=["scipy-rk45"], rtols=(1e-4,)), db=path,
               options=RunOptions(repeats=1, time_budget=0.05))
    return str(path)


def folder_bytes(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_report_json_records_the_query_and_the_files(db, tmp_path):
    path = write_report("q", db=db, problems=list(reversed(PROBLEMS)), methods=["scipy-rk45"], title="T",
                        results_dir=tmp_path)
    record = json.loads((path.parent / "report.json").read_text())
    assert record["query"] == {"name": "q", "problems": sorted(PROBLEMS), "methods": ["scipy-rk45"],
                               "title": "T", "db": db, "error": None, "cost": None, "targets": None}
    assert "harness_version" in record
    assert set(record["files"]) == {p.name for p in path.parent.iterdir()}
    assert {"report.md", "report.json", "wp-dahlquist.png", "wp-pendulum.png"} <= set(record["files"])


def test_report_md_shows_the_command_that_makes_it_again(db, tmp_path):
    text = write_report("q", db=db, problems=PROBLEMS, methods=["scipy-rk45"], title="a `title`",
                        results_dir=tmp_path).read_text()
    line = next(line for line in text.splitlines() if line.startswith("Made by: "))
    command = line[len("Made by: "):].strip("`").strip()
    assert shlex.split(command) == ["gear-harness", "report", "--name", "q", "-p", "dahlquist", "-p",
                                    "pendulum:t_end=1", "-m", "scipy-rk45", "--title", "a `title`", "--db", db]
    assert text.splitlines().index(line) < 5  # near the top


def test_the_same_query_twice_regenerates_the_report(db, tmp_path):
    write_report("q", db=db, problems=PROBLEMS, results_dir=tmp_path)
    path = write_report("q", db=db, problems=list(reversed(PROBLEMS)), title="a new title", results_dir=tmp_path)
    assert path.read_text().startswith("# a new title")


def test_a_different_query_is_refused_and_leaves_the_old_report_byte_identical(db, tmp_path):
    folder = write_report("q", db=db, results_dir=tmp_path).parent
    before = folder_bytes(folder)
    with pytest.raises(ValueError) as raised:
        write_report("q", db=db, problems=["dahlquist"], results_dir=tmp_path)
    message = str(raised.value)
    assert "--replace" in message and "replace=True" in message and "--name" in message
    assert "gear-harness report --name q --db" in message and "-p dahlquist" in message  # both queries
    assert folder_bytes(folder) == before
    with pytest.raises(ValueError, match="--replace"):  # another database is another query too
        write_report("q", db=db + "-other", results_dir=tmp_path)
    assert folder_bytes(folder) == before


def test_replace_replaces_and_removes_the_orphaned_figures_only(db, tmp_path):
    folder = write_report("q", db=db, results_dir=tmp_path).parent
    (folder / "notes.png").write_bytes(b"not the report's")  # not listed by report.json: never removed
    write_report("q", db=db, problems=["dahlquist"], results_dir=tmp_path, replace=True)
    assert {p.name for p in folder.iterdir()} == {"report.md", "report.json", "wp-dahlquist.png", "notes.png"}
    record = json.loads((folder / "report.json").read_text())
    assert record["query"]["problems"] == ["dahlquist"] and "wp-pendulum.png" not in record["files"]


def test_the_cli_refuses_with_exit_1_and_replaces_with_the_flag(db, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "results" / "stiff"
    assert main(["report", "--name", "stiff", "--db", db]) == 0
    before = folder_bytes(folder)
    assert main(["report", "--name", "stiff", "-p", "dahlquist", "--db", db]) == 1
    err = capsys.readouterr().err
    assert "--replace" in err and "--name" in err
    assert folder_bytes(folder) == before
    assert main(["report", "--name", "stiff", "-p", "dahlquist", "--db", db, "--replace"]) == 0
    assert not (folder / "wp-pendulum.png").exists() and (folder / "wp-dahlquist.png").exists()
    assert "-p dahlquist" in (folder / "report.md").read_text()


def test_an_old_report_without_report_json_is_refused_unless_replaced(db, tmp_path):
    folder = tmp_path / "old"
    folder.mkdir()
    (folder / "report.md").write_text("# a report from before reports recorded their query\n")
    (folder / "wp-rober.png").write_bytes(b"png")
    before = folder_bytes(folder)
    with pytest.raises(ValueError, match="unknown query"):
        write_report("old", db=db, results_dir=tmp_path)
    assert folder_bytes(folder) == before
    write_report("old", db=db, results_dir=tmp_path, replace=True)
    assert (folder / "wp-rober.png").read_bytes() == b"png"  # not listed anywhere: kept
    assert (folder / "report.json").exists()


def test_a_report_json_listing_paths_outside_the_folder_removes_nothing_there(db, tmp_path):
    folder = write_report("q", db=db, results_dir=tmp_path).parent
    outside = tmp_path / "keep.png"
    outside.write_bytes(b"keep")
    record = json.loads((folder / "report.json").read_text())
    record["files"] += ["../keep.png", str(outside)]
    (folder / "report.json").write_text(json.dumps(record))
    write_report("q", db=db, results_dir=tmp_path)
    assert outside.read_bytes() == b"keep"

"""Reports: tables, figures, escaping of solver messages, the paper's table, safe names."""

import struct

import pytest

import gear_harness
from gear_harness import write_report  # the package's: it adds the paper's Table 1 to the pendulum's rows
from gear_harness.core import Capabilities, Method
from gear_harness.provenance import lock_state
from gear_harness.report import check_name, escape, lock_text
from gear_harness.testing import registered


class Shouty(Method):
    name = "shouty"
    capabilities = Capabilities(adaptive=True)
    description = "fails with a message that would break a markdown table"

    def solve(self, problem, request):
        raise RuntimeError("bad | table\nrow <b>html</b> `code`")


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_report_has_tables_figures_failures_and_provenance(tmp_path, db):
    with registered(Shouty()):
        gear_harness.run(["pendulum"], ["scipy-dop853", "rk4", "shouty"], rtol=[1e-6, 1e-9], h=[0.01, 0.001], db=db,
                    repeats=1)
    path = write_report("t1", db=db, results_dir=tmp_path)
    text = path.read_text()
    assert "## pendulum" in text and "| scipy-dop853 " in text and "## Provenance" in text
    assert "BLAS/OpenMP pools at 1 thread" in text  # the runner pins the pools in every timed solve
    # the run's lock is named by the first digits of its sha256 (the lock this checkout holds)
    lock = lock_state()
    if lock is not None:
        assert lock_text(lock).split()[0] in text
    assert "The paper's Table 1 beside our measurement" in text and "GEAR method" in text
    # the failure is listed, escaped: one table row, no raw pipe, newline or HTML
    line = next(l for l in text.splitlines() if l.startswith("| shouty ") and "RuntimeError" in l)
    assert "bad \\| table row &lt;b&gt;html&lt;/b&gt; \\`code\\`" in line and line.count(" | ") == 3
    figures = list(tmp_path.joinpath("t1").glob("wp-*.png"))
    assert len(figures) == 1 and figures[0].name in text
    width, height = png_size(figures[0])
    assert width > 600 and height > 300


@pytest.mark.parametrize("name", ["../up", "a/b", "", ".", "..", "/abs", "x" * 81, "a..b"])
def test_report_names_cannot_leave_results(name):
    with pytest.raises(ValueError, match="not allowed"):
        check_name(name)


def test_escape_keeps_table_cells_on_one_line():
    assert escape("a|b\r\nc") == "a\\|b c"
    assert escape(None) == "" and escape(float("nan")) == ""


def test_the_lock_is_named_by_its_hash_and_its_differing_pins():
    digest = "ab" * 32
    files = {"requirements/lock.txt": digest}
    assert lock_text({"files": files, "differs": []}) == digest[:12]
    assert lock_text({"files": files, "differs": ["numpy"]}) == f"{digest[:12]} (1 pin differ)"
    assert lock_text({"files": files, "differs": ["a", "b"]}).endswith("(2 pins differ)")
    assert lock_text(None) is None and lock_text({"files": {}}) is None

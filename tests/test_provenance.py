"""Provenance: the commit a result names, and when it is called dirty."""

import shutil
import subprocess

import pytest

from gear_harness.provenance import _git_commit


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_rewritten_reports_do_not_make_the_code_dirty(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "report.md").write_text("old\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = _git_commit(tmp_path)
    assert clean and not clean.endswith("+dirty")
    (tmp_path / "results" / "report.md").write_text("regenerated\n")  # what `make reports` does as it goes
    assert _git_commit(tmp_path) == clean
    (tmp_path / "code.py").write_text("x = 2\n")
    assert _git_commit(tmp_path) == clean + "+dirty"

"""Provenance: the commit a result names, and when it is called dirty; the lock files and the thread pools."""

import hashlib
import shutil
import subprocess

import numpy
import pytest
from threadpoolctl import threadpool_limits

from gear_harness.provenance import (
    BUILD_LOCKS,
    CHECKOUT,
    INSTALLED_LOCKS,
    POOL_KEYS,
    commit_sentence,
    git_commit,
    lock_pins,
    lock_state,
    provenance,
    thread_pools,
)
from gear_harness.store import Store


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
    clean = git_commit(tmp_path)
    assert clean and not clean.endswith("+dirty")
    (tmp_path / "results" / "report.md").write_text("regenerated\n")  # what `make reports` does as it goes
    assert git_commit(tmp_path) == clean
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_commit(tmp_path) == clean + "+dirty"


def test_the_provenance_names_each_lock_file_by_the_sha256_of_its_bytes():
    files = provenance()["lock"]["files"]
    assert set(files) == {*INSTALLED_LOCKS, *BUILD_LOCKS}
    for relative, digest in files.items():
        assert digest == hashlib.sha256((CHECKOUT / relative).read_bytes()).hexdigest()


def test_lock_state_lists_the_pins_this_environment_does_not_hold(tmp_path):
    assert lock_state(tmp_path) is None  # no lock files: a regular install, away from the checkout
    (tmp_path / "requirements").mkdir()
    main, heyoka = INSTALLED_LOCKS
    (tmp_path / main).write_text(f"# a comment\nPyTest=={pytest.__version__} \\\n    --hash=sha256:{'0' * 64}\n"
                                 "no_such.distribution==1.0\n")
    (tmp_path / heyoka).write_text("numpy==0.0.1 ; python_version >= '3'\n")
    (tmp_path / BUILD_LOCKS[0]).write_text("setuptools==0.0.1\n")  # a build environment's pins are not installed
    state = lock_state(tmp_path)
    assert state["files"] == {relative: hashlib.sha256((tmp_path / relative).read_bytes()).hexdigest()
                              for relative in (*INSTALLED_LOCKS, *BUILD_LOCKS)}
    assert state["differs"] == ["no-such-distribution==1.0 (not installed)",
                                f"numpy==0.0.1 (installed {numpy.__version__})"]


def test_lock_pins_reads_exact_pins_by_normalized_name():
    text = "# via\nScikits.ODES==2.7.0 \\\n    --hash=sha256:ab\n    # via x\nzict==3.0.0\n--only-binary :all:\n"
    assert lock_pins(text) == {"scikits-odes": "2.7.0", "zict": "3.0.0"}


def test_thread_pools_records_each_pool_as_it_is_now():
    pools = thread_pools()
    assert pools and all(tuple(pool) == POOL_KEYS for pool in pools)
    assert any(pool["user_api"] == "blas" for pool in pools)  # NumPy's BLAS at least
    with threadpool_limits(limits=1, user_api="blas"):
        assert {pool["num_threads"] for pool in thread_pools() if pool["user_api"] == "blas"} == {1}


def test_the_new_fields_reach_the_stored_provenance(tmp_path):
    with Store(tmp_path / "store.sqlite") as store:
        run_id = store.start_run(provenance())
    with Store(tmp_path / "store.sqlite", readonly=True) as store:
        stored = store.provenance()[run_id]
    assert stored["lock"] == provenance()["lock"] and stored["threadpools"] == provenance()["threadpools"]


def test_a_clean_commit_is_said_to_be_clean():
    assert commit_sentence("abc123") == "Commit abc123, a clean work tree."


def test_a_dirty_commit_is_said_to_need_regenerating():
    text = commit_sentence("abc123+dirty")
    assert text.startswith("Commit abc123, with uncommitted changes") and "+dirty" not in text


def test_no_commit_is_said_so():
    assert commit_sentence(None) == "Not a git checkout: no commit recorded."

"""The reference cache verified on load, and a reference that cannot be cached (issue 20, item 9).

A cached file that does not fit the problem (another problem's, edited, wrong shapes, not finite) is recomputed,
with one warning line naming the file and the reason; a reference the cache cannot take (a file where the folder
should be, a failed write, a full disk) is used all the same, says so, and leaves no temporary file.
"""

import dataclasses
import errno
import math
import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gear_harness import references
from gear_harness.core import Capabilities, Method, Setting, Solution, Status
from gear_harness.problems.linear import dahlquist
from gear_harness.references import ComputedReferenceSpec, resolve
from gear_harness.registry import register_method, unregister
from gear_harness.runner import Cell, Matrix, RunOptions, run_cell, run_matrix
from gear_harness.testing import registered

FAST = RunOptions(repeats=1, time_budget=0.05, time_limit=30.0, isolate=False)


class Counting(Method):
    """``solve_ivp`` with SciPy method ``solver``, counting its solves."""

    capabilities = Capabilities(adaptive=True)
    description = "solve_ivp, counted (a test double)"
    citation = "SciPy"

    def __init__(self, name, solver):
        self.name, self.solver, self.solves = name, solver, 0

    #: a file to which each solve adds a line (solves in child processes count too), or None
    log = None

    def solve(self, problem, request):
        self.solves += 1
        if self.log is not None:
            with open(self.log, "a") as handle:
                handle.write(f"{os.getpid()}\n")
        sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, method=self.solver, rtol=request.rtol,
                        atol=request.atol, t_eval=request.t_eval)
        return Solution(status=Status.OK, t_final=sol.t[-1], y_final=sol.y[:, -1], y_eval=sol.y.T)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache root; two counting solvers registered; the warnings said so far forgotten."""
    monkeypatch.setenv(references.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(references, "_WARNED", set(), raising=False)
    monkeypatch.setattr(references, "_UNCACHED", {}, raising=False)
    made = [Counting("test-cache-radau", "Radau"), Counting("test-cache-dop853", "DOP853")]
    for method in made:
        register_method(method, replace=True)
    yield tmp_path
    for method in made:
        unregister("method", method.name)


def _problem(lam=-1.0, name="dahlquist", **changes):
    spec = ComputedReferenceSpec(solvers=(("test-cache-radau", 1e-10), ("test-cache-dop853", 1e-10)))
    return dataclasses.replace(dahlquist(lam=lam), name=name, reference=spec, **changes)


def _solves():
    from gear_harness.registry import get_method

    return get_method("test-cache-radau").solves


def _files(root):
    return sorted(p.name for p in (root / "references").iterdir()) if (root / "references").is_dir() else []


def _edit(path, **changes):
    with np.load(path, allow_pickle=False) as data:
        stored = {name: data[name] for name in data.files}
    stored.update(changes)
    with open(path, "wb") as handle:  # as a user's script would: np.savez of the arrays, edited
        np.savez(handle, **stored)


def _stored(path):
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


def _one_warning(capsys, path, *words):
    lines = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(lines) == 1, lines
    assert path.name in lines[0] and all(w in lines[0] for w in words), lines[0]
    return lines[0]


def test_a_good_cache_file_is_read_without_a_word(cache, capsys):
    problem = _problem()
    first = resolve(problem)
    second = resolve(problem)
    assert _solves() == 1 and second.identity == first.identity
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("edit, words", [
    (lambda s: {"y": s["y"] * 1.01, "y_end": s["y_end"] * 1.01}, ("edited",)),
    (lambda s: {"y_end": np.array([math.nan])}, ("not finite",)),
    (lambda s: {"y": np.full_like(s["y"], math.inf)}, ("not finite",)),
    (lambda s: {"y": s["y"][:50]}, ("shape", "(101, 1)")),
    (lambda s: {"y_end": np.zeros(3)}, ("shape", "(1,)")),
    (lambda s: {"t": s["t"] * 2}, ("grid",)),
    (lambda s: {"problem_fingerprint": np.array("0123456789abcdef")}, ("another problem",)),
])
def test_a_cache_file_that_does_not_fit_is_recomputed_and_named(cache, capsys, edit, words):
    problem = _problem()
    good = resolve(problem)
    (name,) = _files(cache)
    path = cache / "references" / name
    _edit(path, **edit(_stored(path)))
    again = resolve(problem)
    assert _solves() == 2, "the file that does not fit was used"
    assert again.identity == good.identity and np.array_equal(again.final(), good.final())
    _one_warning(capsys, path, "recomputed", *words)
    assert resolve(problem).identity == good.identity and _solves() == 2  # the file was put right


def test_another_problems_file_under_this_name_is_recomputed(cache, capsys):
    mine, other = _problem(), _problem(lam=-2.0)
    resolve(mine)
    resolve(other)
    mine_path, other_path = (cache / "references" / n for n in _files(cache))
    if references.identity(mine).split(":")[1] not in mine_path.name:
        mine_path, other_path = other_path, mine_path
    other_path.replace(mine_path)
    ref = resolve(mine)
    assert ref.final() == pytest.approx([math.exp(-1.0)], rel=1e-9)
    _one_warning(capsys, mine_path, "another problem")


def test_a_mismatch_is_said_once_in_a_process(cache, capsys):
    problem = _problem()
    resolve(problem)
    (name,) = _files(cache)
    path = cache / "references" / name
    _edit(path, y_end=np.array([math.nan]))
    assert not references.is_cached(problem)
    assert references.identity(problem).endswith(":")  # no data hash: not a usable reference
    assert not references.is_cached(problem)
    _one_warning(capsys, path, "not finite")


def test_the_identity_of_a_stored_reference_is_unchanged(cache):
    """The checksum is stored beside the arrays, not in them: the data hash (and so every stored row's reference
    identity) is what it was."""
    problem = _problem()
    ref = resolve(problem)
    (name,) = _files(cache)
    stored = _stored(cache / "references" / name)
    fields = {k: stored[k] for k in references.DATA_FIELDS}
    assert ref.identity.endswith(references._data_hash(fields))


def test_a_file_of_the_old_layout_without_a_checksum_is_still_read(cache, capsys):
    problem = _problem()
    resolve(problem)
    (name,) = _files(cache)
    path = cache / "references" / name
    stored = _stored(path)
    old = {k: stored[k] for k in references.DATA_FIELDS}
    with open(path, "wb") as handle:
        np.savez(handle, **old)
    resolve(problem)
    assert _solves() == 1 and capsys.readouterr().err == ""


def _blocked_by_a_file(root):
    (root / "references").write_text("a file where the cache folder should be")


def _replace_fails(monkeypatch):
    def refuse(src, dst):
        raise PermissionError(errno.EACCES, "Permission denied", str(dst))

    monkeypatch.setattr(os, "replace", refuse)


def _disk_full(monkeypatch):
    real = np.savez

    def full(file, *args, **kwargs):
        real(file, *args, **kwargs)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)


@pytest.mark.parametrize("block", ["file-in-the-way", "folder-in-the-way", "replace-fails", "disk-full"])
def test_a_reference_that_cannot_be_cached_is_used_and_said(cache, capsys, monkeypatch, block):
    if block == "file-in-the-way":
        _blocked_by_a_file(cache)
    elif block == "folder-in-the-way":  # a folder where the cache file goes
        _, path, _, _ = references._cache_entry(_problem(), _problem().reference)
        path.mkdir(parents=True)
    elif block == "replace-fails":
        _replace_fails(monkeypatch)
    else:
        _disk_full(monkeypatch)
    problem = _problem()
    before = _files(cache)
    ref = resolve(problem)
    assert ref.final() == pytest.approx([math.exp(-1.0)], rel=1e-9)
    assert "not cached" in ref.source
    err = capsys.readouterr().err
    assert "warning" in err and "could not be written" in err, err
    assert _files(cache) == before, "a temporary file was left behind"
    again = resolve(problem)  # the same process uses it again, without computing it again
    assert _solves() == 1 and again.identity == ref.identity
    assert capsys.readouterr().err == ""


def test_a_failure_that_cannot_be_recorded_is_still_the_reference_failure(cache, monkeypatch):
    _blocked_by_a_file(cache)

    class Broken(Counting):
        def solve(self, problem, request):
            return Solution.failure(Status.FAILED, "step size too small (a test double)")

    spec = ComputedReferenceSpec(solvers=(("test-cache-broken", 1e-10),))
    problem = dataclasses.replace(dahlquist(), reference=spec)
    with registered(Broken("test-cache-broken", "RK45")):
        with pytest.raises(references.ReferenceUnavailable, match="step size too small"):
            resolve(problem)


def test_a_cell_measures_against_a_reference_that_cannot_be_cached(cache):
    _blocked_by_a_file(cache)
    problem = _problem(name="dahlquist-uncached")
    with registered(problem):
        row = run_cell(Cell(problem.name, (), "scipy-rk45", Setting(rtol=1e-6)), FAST)
    assert row["status"] == "ok" and 0 < row["err_final"] < 1e-4, row
    assert "not cached" in row["ref_source"] and "reference_status" not in row


def test_an_isolated_run_measures_against_a_reference_that_cannot_be_cached(cache, db, capfd):
    """Every forked cell measures its errors; the reference is computed once, by the process preparing it, which
    hands it back to the parent (gear_harness.prepare), whose cells inherit it."""
    from gear_harness.registry import get_method

    _blocked_by_a_file(cache)
    log = cache / "solves.txt"
    get_method("test-cache-radau").log = log
    problem = _problem(name="dahlquist-uncached", params={})  # registered as it is: no parameters to build it
    options = RunOptions(repeats=1, time_budget=0.05, time_limit=30.0)
    with registered(problem):
        frame = run_matrix(Matrix([problem.name], ["scipy-rk45"], rtols=[1e-4, 1e-5, 1e-6, 1e-7]), db=db,
                           options=options, progress=False)
    assert len(frame) == 4
    for _, row in frame.iterrows():
        assert row["status"] == "ok" and 0 < row["err_final"] < 1e-2, row.to_dict()
        assert "not cached" in row["ref_source"], row["ref_source"]
    computed = len(log.read_text().splitlines())
    assert computed == 1, f"the reference was computed {computed} times for 4 cells"
    err = capfd.readouterr().err
    assert err.count("could not be written") == 1, err
    assert (cache / "references").is_file()  # nothing written beside it


def test_references_that_could_not_be_cached_are_handed_to_another_process(cache):
    """What a child hands back (uncached) its parent keeps (adopt), verified against the problem when used."""
    _blocked_by_a_file(cache)
    problem = _problem()
    ref = resolve(problem)
    handed = references.uncached()
    assert len(handed) == 1
    references._UNCACHED.clear()  # as in a parent that did not compute it
    assert not references.is_cached(problem)
    assert references.adopt(handed) == 1 and references.adopt(handed) == 0
    assert references.is_cached(problem) and references.identity(problem) == ref.identity
    again = resolve(problem)
    assert _solves() == 1 and "not cached" in again.source and np.array_equal(again.final(), ref.final())
    assert references.adopt({"x.npz": ("not arrays", "why")}) == 0
    other = _problem(lam=-2.0)  # another problem's arrays under its file are not used
    (path,) = handed
    references._UNCACHED.clear()
    _, other_path, _, _ = references._cache_entry(other, other.reference)
    assert references.adopt({str(other_path): handed[path]}) == 1
    assert not references.is_cached(other)
    assert resolve(other).final() == pytest.approx([math.exp(-2.0)], rel=1e-9) and _solves() == 2


def test_a_failed_replace_leaves_no_temporary_file_run_after_run(cache, monkeypatch):
    _replace_fails(monkeypatch)
    for lam in (-1.0, -2.0, -3.0):
        resolve(_problem(lam=lam))
    assert _files(cache) == []

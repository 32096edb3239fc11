"""The frequency-response report (harness/dynamics.py) and the `sweep` and `dynamics` commands (the solver
comparison's ladder: tests/test_ladder.py)."""

from __future__ import annotations

import dataclasses

import pytest

from gear_harness.cli import main
from gear_harness.studies import dynamics
from gear_harness.studies.sweep import SweepPoint, SweepStore


def _branch(values, amplitudes, regime="no impact"):
    return [SweepPoint(index=i, value=v, status="ok", amplitude=a, regime=regime, period=1, poincare_x=(1.2, 1.2),
                       poincare_v=(0.0, 0.0), wall_s=0.1, nfev=10)
            for i, (v, a) in enumerate(zip(values, amplitudes))]


#: a softening resonance: the up-sweep stays high until 0.8, the down-sweep jumps up only at 0.6
VALUES = [0.5, 0.6, 0.7, 0.8, 0.9]
UP = _branch(VALUES, [0.1, 0.3, 0.6, 1.0, 0.1])
DOWN = list(reversed(_branch(list(reversed(VALUES)), [0.1, 0.12, 0.15, 0.3, 0.1])))


def test_the_jump_table_names_the_hysteresis_interval_and_the_jumps():
    lines = dynamics.jump_table({"synthetic": (UP, DOWN)})
    row = lines[2]
    assert row.startswith("| synthetic | 0.7 … 0.8 |")
    assert "0.8 → 0.9" in row  # the up-sweep falls off the resonance after 0.8
    assert "5 no impact / 5 no impact" in row


def test_coexisting_states_are_taken_where_the_branches_differ_most():
    up, down = dynamics._coexisting(UP, DOWN)
    assert up.value == down.value == 0.8


def test_figures_are_written_and_refuse_nothing_to_draw(tmp_path):
    pairs = {"a": (UP, DOWN), "b": (UP, DOWN)}
    path = dynamics.frequency_response_figure(pairs, ["a", "b"], tmp_path / "f.png", "title")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert dynamics.bifurcation_figure(pairs, ["a"], tmp_path / "b.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="no sweep pair"):
        dynamics.frequency_response_figure(pairs, [], tmp_path / "g.png", "title")


def test_an_incomplete_store_is_refused_with_the_command_that_finishes_it(tmp_path):
    with pytest.raises(ValueError, match="gear-harness dynamics"):
        dynamics.stored_dynamics(tmp_path / "sweeps.sqlite")


def test_the_sweep_command_runs_both_branches_stores_them_and_resumes(tmp_path, capsys):
    db = tmp_path / "sweeps.sqlite"
    argv = ["sweep", "--from", "0.6", "--to", "0.7", "--step", "0.05", "--direction", "both", "--settle", "10",
            "--periods", "8", "--method", "scipy-dop853", "--param", "backlash=exact", "--db", str(db)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "up-sweep Omega 0.6 → 0.7 step 0.05: 3 points, 3 ok" in out
    assert "down-sweep Omega 0.7 → 0.6" in out
    with SweepStore(db) as store:
        specs = store.specs()
        assert len(specs) == 2 and all(dict(s.fixed)["backlash"] == "exact" for s in specs)
        stored = {s.direction: store.points(s) for s in specs}
    assert main(argv) == 0  # resumed: every point stored, the same numbers again
    with SweepStore(db) as store:
        again = {s.direction: store.points(s) for s in store.specs()}
    assert again == stored


@pytest.mark.parametrize("argv, named", [
    (["--param", "backlash"], "KEY=VALUE"),
    (["--param", "zeta=0.1", "--param", "zeta=0.2"], "twice"),
    (["--param", "teeth=50"], "teeth"),
    (["--param", "zeta=-1"], "zeta"),
    (["--step", "0"], "step"),
    (["--method", "rk5"], "rk5"),
])
def test_bad_sweep_input_is_one_line_naming_the_value(argv, named, tmp_path, capsys):
    base = ["sweep", "--from", "0.6", "--to", "0.7", "--step", "0.05", "--db", str(tmp_path / "s.sqlite")]
    assert main([*base, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0] and err[0].startswith("gear-harness: error:")


def test_every_report_sweep_is_a_valid_spec_of_the_registered_problem():
    from gear_harness.studies.sweep import sweep_values

    for label, up, down in dynamics.DYNAMICS_SWEEPS:
        assert sweep_values(up) == tuple(reversed(sweep_values(down))), label
        assert up.method == down.method and dataclasses.replace(up, direction="down", start=up.stop,
                                                                stop=up.start) == down


def test_the_report_says_where_its_points_were_computed_and_warns_when_hosts_differ():
    from gear_harness.studies.sweep import SweepPoint

    def point(host, commit="abc"):
        return SweepPoint(index=0, value=0.5, status="ok", host=host, commit=commit)

    one = dynamics.points_provenance({"a": ([point("h1"), point("h1")], [point("h1", "")])})
    assert one == ["The 3 points were computed on commit abc (2), not recorded (1) and on host h1 (3)."]
    two = dynamics.points_provenance({"a": ([point("h1")], [point("h2")])})
    assert len(two) == 2 and "more than one host" in two[1] and "h2 (1)" in two[0]

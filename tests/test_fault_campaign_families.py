"""The issue-20 families of ``benchmarks/fault_campaign.py``: each family's trials are well formed, the plugins
they install exist and only those are installed, the verdicts are judged as the report defines them, and one
cheap real trial is classified (a command that must exit 2, run through the real command line)."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def campaign():
    path = ROOT / "benchmarks" / "fault_campaign.py"
    spec = importlib.util.spec_from_file_location("fault_campaign_under_test", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    module.load_plugins(ROOT)
    yield module
    sys.modules.pop(spec.name, None)


def all_cases(campaign):
    listeners = {"silent": None, "garbage": None}  # the trials only read an address when they run
    return campaign.family_cases(list(campaign.FAMILIES), listeners, {})


def test_every_family_has_well_formed_trials(campaign):
    cases = all_cases(campaign)
    assert {case.family for case in cases} == set(campaign.FAMILIES)
    names = [(case.family, case.name) for case in cases]
    assert len(names) == len(set(names)), "trial names repeat within a family"
    known = set(campaign.third.names())
    for case in cases:
        assert callable(case.check)
        assert set(case.plugins) <= known, f"{case.name}: unknown plugins {set(case.plugins) - known}"


def test_every_item_of_the_issue_has_a_family_with_a_few_trials(campaign):
    items = {}
    for family, text in campaign.FAMILIES.items():
        found = re.match(r"item (\d+): ", text)
        assert found, f"{family}: {text!r} does not name its item"
        items[int(found.group(1))] = family
    assert sorted(items) == list(range(1, 16)), "issue 20 has items 1-15, one family each"
    cases = all_cases(campaign)
    for family in campaign.FAMILIES:
        assert sum(case.family == family for case in cases) >= 2, f"{family}: fewer than 2 trials"
    assert campaign.FAMILY_GROUPS["issue20"] == tuple(campaign.FAMILIES)


def test_every_family_is_an_only_name_and_every_verdict_a_column(campaign):
    assert not set(campaign.FAMILIES) & set(campaign.SECTIONS)
    assert not set(campaign.FAMILY_GROUPS) & (set(campaign.SECTIONS) | set(campaign.FAMILIES))
    assert set(campaign.VERDICTS3) == set(campaign.COLUMNS3)
    assert campaign.COLUMNS3[:6] == ("clean", "traceback", "hang", "damage", "data lost", "silent wrong")


def test_counts_tallies_each_family_apart(campaign):
    results = [{"family": "cache", "verdict": "clean"}, {"family": "cache", "verdict": "silent wrong"},
               {"family": "dask", "verdict": "hang"}]
    assert campaign.counts(results, "cache") == {"trials": 2, "clean": 1, "traceback": 0, "hang": 0, "damage": 0,
                                                 "data lost": 0, "silent wrong": 1, "other": 0}
    assert campaign.counts(results, "dask")["hang"] == 1


def test_the_code_under_test_is_selected_by_root(campaign, tmp_path):
    """``--root``: a checkout (harness/, methods/, problems/) is mapped as the editable install maps it; a folder
    that already holds gear_harness/ (such as /work/h/basepath) is used as it is; anything else is refused."""
    checkout = tmp_path / "checkout"
    for sub in ("harness", "methods", "problems"):
        (checkout / sub).mkdir(parents=True)
        (checkout / sub / "__init__.py").write_text(f"# {sub}\n")
    (checkout / "harness" / "core.py").write_text("X = 1\n")
    source = campaign.source_path(checkout, tmp_path / "scratch")
    package = source / "gear_harness"
    assert (package / "core.py").resolve() == (checkout / "harness" / "core.py").resolve()
    assert (package / "methods" / "__init__.py").resolve() == (checkout / "methods" / "__init__.py").resolve()
    assert campaign.code_root(str(package / "__init__.py")) == checkout.resolve()
    assert campaign.source_path(source, tmp_path / "other") == source
    with pytest.raises(ValueError, match="neither"):
        campaign.source_path(tmp_path / "scratch" / "nothing", tmp_path / "scratch")


def test_install_writes_only_the_selected_entry_points(campaign, tmp_path):
    site = campaign.third.install(tmp_path, ["faulty3-factory-sleep", "faulty3-import-exit"])
    text = (Path(site) / "gear_harness_faulty_third-0.1.dist-info" / "entry_points.txt").read_text()
    assert "faulty3-factory-sleep = gear_harness_faulty.third_round:faulty3_factory_sleep" in text
    assert "faulty3-import-exit = gear_harness_faulty.import_exit:METHOD" in text
    assert text.count(" = ") == 2
    with pytest.raises(KeyError):
        campaign.third.entry_point("faulty3-no-such-plugin")


def outcome(campaign, code, err="", out=""):
    return campaign.Outcome(["gear-harness"], code, out, err, 1.0)


def test_refused_judges_as_the_report_says(campaign):
    refused = campaign.refused
    assert refused(outcome(campaign, 2, "gear-harness: error: --db ':memory:' keeps nothing\n"),
                   [":memory:"])[0] == "clean"
    assert refused(outcome(campaign, None))[0] == "hang"
    assert refused(outcome(campaign, 1, "gear-harness: internal error: KeyError: 'start_state'\n"))[0] == "traceback"
    assert refused(outcome(campaign, 1, "Traceback (most recent call last):\n  ...\nValueError: x\n"))[0] == "traceback"
    assert refused(outcome(campaign, 0, out="1 run (1 ok)\n"))[0] == "silent wrong"
    assert refused(outcome(campaign, 1, "gear-harness: error: cannot connect\n"))[0] == "other"
    assert refused(outcome(campaign, 2, "gear-harness: error: bad file\n"), ["sweeps.sqlite"])[0] == "other"
    # a raw exception where the message should be counts as a traceback
    assert refused(outcome(campaign, 1, "gear-harness: error: OSError: [Errno 16] Device or resource busy\n"))[0] \
        == "traceback"
    assert refused(outcome(campaign, 2, "gear-harness: error: --out '': not a file name (TypeError-free)\n"))[0] \
        == "clean"


def test_survived_judges_the_healthy_and_the_faulty_rows(campaign):
    def row(method, status, message=""):
        return {"problem": "dahlquist", "method": method, "status": status, "message": message}

    def judge(code, rows, err=""):
        return campaign.survived(outcome(campaign, code, err), rows, [("dahlquist", "rk4")],
                                 lambda r: r["method"] == "bad", campaign._failed_with_message, "bad")[0]

    assert judge(0, [row("rk4", "ok"), row("bad", "failed", "broke its contract: y_final is complex")]) == "clean"
    assert judge(0, [row("rk4", "ok"), row("bad", "ok")]) == "silent wrong"
    assert judge(0, []) == "silent wrong"  # exit 0 with nothing run
    assert judge(-11, []) == "data lost"  # the run died and took the healthy row with it
    assert judge(0, [row("rk4", "ok")]) == "silent wrong"  # the fault left no row and no word
    assert judge(0, [row("rk4", "ok")], err="gear-harness: method 'bad' is unavailable: …") == "clean"
    assert judge(None, []) == "hang"
    assert judge(0, [row("rk4", "ok"), row("bad", "failed", "x")], err="Traceback (most recent call last):\n") \
        == "traceback"
    # a run that says ok while a plugin's process outlives it
    strays = campaign.Outcome(["gear-harness"], 0, "", "", 1.0, ["123 sleep 600"])
    assert campaign.survived(strays, [row("rk4", "ok")], [("dahlquist", "rk4")], lambda r: False, bool, "")[0] \
        == "silent wrong"


def test_one_real_trial_is_classified(campaign, tmp_path):
    """``report --name ''`` on a small store: a one-line error with exit 2 on every version of the harness."""
    env = campaign.trial_env(tmp_path, ROOT)
    case = next(c for c in campaign.report_cases() if c.name == "report --name ''")
    shared = campaign.Shared(tmp_path, env)
    result = campaign.run_case(tmp_path, env, shared, case)
    assert (result.verdict, result.exits) == ("clean", (2,)), result.note
    assert "report name" in result.note


class FakeBench:
    """Stands in for a trial's folder: :meth:`cli` returns the outcome given, :meth:`rows` the rows given."""

    def __init__(self, campaign, code, out="", err="", rows=()):
        self.outcome = campaign.Outcome(["gear-harness"], code, out, err, 1.0)
        self._rows = list(rows)
        self.outcomes = []

    def cli(self, args, **_):
        self.outcomes.append(self.outcome)
        return self.outcome

    def rows(self):
        return self._rows


def test_a_listing_broken_by_one_plugin_is_data_lost(campaign):
    check = campaign._parent_list("methods", "faulty3-bad", "rk4")
    listing = "rk4  classical Runge-Kutta\nfaulty3-bad  unavailable: its module raised SystemExit(0)\n"
    assert check(FakeBench(campaign, 0, out=listing))[0] == "clean"
    assert check(FakeBench(campaign, 1, err="gear-harness: error: RuntimeError: boom\n"))[0] == "data lost"
    assert check(FakeBench(campaign, 0, out=""))[0] == "silent wrong"  # SystemExit(0) at import: nothing listed
    assert check(FakeBench(campaign, 0, out="rk4  classical Runge-Kutta\n"))[0] == "silent wrong"  # not named
    assert check(FakeBench(campaign, None))[0] == "hang"

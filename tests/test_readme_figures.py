"""The figures the README quotes are the committed reports' figures.

Under "What we measured so far" each bullet links the report it summarises (its first ``results/….md`` link).
Every number the bullet quotes must be a number of that report, at the precision the README prints it: 0.99 s
quotes a report's 0.9912 s, not its 1.2 s. A README edited by hand after a report was regenerated, or a figure
typed from memory, fails here with the bullet and the number named. The paper's own figures (Table 1 as printed
in 2006) are quoted from the report too, which prints them beside ours.
"""

import math
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
README = ROOT / "README.md"
SECTION = "## What we measured so far"
#: a number as the README and the reports print it: 12, 0.99, 1.5e-9, −6.73, 8 192 is two numbers (8 and 192)
NUMBER = re.compile(r"(?<![\w.])[−-]?\d+(?:\.\d+)?(?:e[−+-]?\d+)?(?![\w])")
LINK = re.compile(r"\]\((?P<path>results/[^)#]+\.md)\)")


def bullets() -> list[str]:
    text = README.read_text(encoding="utf-8")
    assert SECTION in text, f"the README has no section {SECTION!r}"
    section = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    return [b for b in re.split(r"\n- ", section)[1:]]


def numbers(text: str) -> list[str]:
    """The numbers of ``text``, as written, outside links (a path's digits are no figures)."""
    text = re.sub(r"\]\([^)]*\)", "]", text)
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    return [m.group(0).replace("−", "-") for m in NUMBER.finditer(text)]


def value_matches(quoted: str, printed: float) -> bool:
    """Whether ``printed`` (a report's number) rounds to ``quoted`` (the README's) at the README's precision."""
    value = float(quoted)
    if value == printed:
        return True
    mantissa = quoted.split("e")[0].lstrip("-")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    exponent = int(quoted.split("e")[1]) if "e" in quoted else 0
    half_unit = 0.5 * 10.0 ** (exponent - decimals)
    return abs(printed - value) <= half_unit * (1 + 1e-9)


def report_numbers(path: Path) -> list[float]:
    return [float(n) for n in numbers(path.read_text(encoding="utf-8"))]


def cases():
    for bullet in bullets():
        link = LINK.search(bullet)
        title = bullet.split("**")[1] if bullet.count("**") >= 2 else bullet[:40]
        yield pytest.param(bullet, link["path"] if link else None, id=title)


@pytest.mark.parametrize(("bullet", "report"), list(cases()))
def test_every_figure_of_a_bullet_is_in_the_report_it_links(bullet, report):
    assert report is not None, f"the bullet {bullet[:60]!r}… links no report under results/"
    path = ROOT / report
    assert path.exists(), f"{report} does not exist"
    printed = report_numbers(path)
    missing = [q for q in numbers(bullet) if not any(value_matches(q, p) for p in printed if math.isfinite(p))]
    assert not missing, f"{report} prints none of these figures the README quotes: {', '.join(missing)}"


@pytest.mark.parametrize(("quoted", "printed", "expected"), [
    ("0.99", 0.9912, True), ("0.99", 1.2, False), ("1.5e-9", 1.46e-9, True), ("1.5e-9", 1.6e-9, False),
    ("-6.73", -6.734, True), ("12", 12.4, True), ("12", 12.6, False), ("3e-5", 2.96e-5, True),
])
def test_a_figure_matches_at_the_precision_it_is_quoted(quoted, printed, expected):
    assert value_matches(quoted, printed) is expected


#: the verdict words of harness/verdicts.py, longest first (so "does not hold" is not read as "holds")
VERDICT_WORDS = ("cannot be tested", "does not hold", "partly", "holds", "unstable")


def test_the_verdicts_the_readme_quotes_are_the_committed_reports():
    """The paper's bullet names every claim's verdict, in the report's order, as report.json has it."""
    import json

    bullet = next(b for b in bullets() if "results/wang-wen-2006/report.md" in b)
    verdicts = json.loads((ROOT / "results/wang-wen-2006/report.json").read_text(encoding="utf-8"))["verdicts"]
    bold = [w for w in (" ".join(b.split()) for b in re.findall(r"\*\*([^*]+)\*\*", bullet)) if w in VERDICT_WORDS]
    assert bold == [v["verdict"] for v in verdicts], (
        "the README's verdicts (bold, in order) differ from results/wang-wen-2006/report.json's: "
        f"{bold} against {[v['verdict'] for v in verdicts]}")


#: a figure the README links: ``results/<report>/<file>.png`` (an image or a plain link)
FIGURE_LINK = re.compile(r"\]\((?P<path>results/(?P<report>[^)/#]+)/(?P<file>[^)/#]+\.png))\)")


def test_every_figure_the_readme_links_is_a_file_its_report_wrote():
    """A figure's name changes when its report is written again (issue 22: names by problem, parameters and
    family): a README link to a figure the committed report no longer writes fails here, naming it."""
    import json

    links = list(FIGURE_LINK.finditer(README.read_text(encoding="utf-8")))
    for link in links:
        record = ROOT / "results" / link["report"] / "report.json"
        assert record.exists(), f"the README links {link['path']}, but results/{link['report']} holds no report.json"
        files = json.loads(record.read_text(encoding="utf-8"))["files"]
        assert link["file"] in files and (ROOT / link["path"]).is_file(), (
            f"the README links {link['path']}, which results/{link['report']}/report.json does not list (it lists "
            f"{', '.join(f for f in files if f.endswith('.png'))})")

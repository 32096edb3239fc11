"""The README, checked as a new user would use it.

Its plugin package (the blocks marked ``<!-- plugin: PATH -->``) is written to a folder, installed the way the
README says (``pip install -e`` into an environment where gear-harness is installed, offline with
``--no-build-isolation``, the dependency on gear-harness resolved against the installed one) and its commands
are run as written: listed, checked with the conformance kit, run into a database, reported. And every
subcommand and option of ``gear-harness`` that the README names must exist, so the README cannot drift.
"""

import re
import shlex
import subprocess
import sys
import sysconfig
from functools import cache
from pathlib import Path

import numpy as np
import pytest

import gear_harness

README = Path(__file__).parents[1] / "README.md"
#: a file of the example plugin: the marker, then the fenced block that is the file's whole text
PLUGIN_BLOCK = re.compile(r"^<!-- plugin: (?P<path>[\w./-]+) -->\n```\w*\n(?P<body>.*?)^```$", re.S | re.M)
FENCE = re.compile(r"^```(?P<lang>\w*)\n(?P<body>.*?)^```$", re.S | re.M)
CODE_SPAN = re.compile(r"`([^`\n]+)`")
#: a command of ours inside a line of code: what follows ``gear-harness`` or ``python -m gear_harness``
COMMAND = re.compile(r"(?:^|[\s(/])(?:gear-harness|python -m gear_harness)\s+(?P<args>[^#|&;]*)")
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z-]*")
TIMEOUT = 300


def readme_text() -> str:
    return README.read_text(encoding="utf-8")


def section(title: str) -> str:
    """The text under the heading ``title`` (any level), up to the next heading of the same or a higher level."""
    text = readme_text()
    # headings are looked for outside code blocks, whose comment lines also start with "#"
    outside = FENCE.sub(lambda block: re.sub(r"[^\n]", " ", block[0]), text)
    match = re.search(rf"^(#+) {re.escape(title)}\n", outside, re.M)
    assert match, f"the README has no section {title!r}"
    level = len(match.group(1))
    end = re.compile(rf"^#{{1,{level}}} ", re.M).search(outside, match.end())
    return text[match.end(): end.start() if end else len(text)]


def plugin_files() -> dict[str, str]:
    return {m["path"]: m["body"] for m in PLUGIN_BLOCK.finditer(readme_text())}


def shell_lines(text: str) -> list[str]:
    """The command lines of the ``sh`` blocks in ``text``."""
    return [line for m in FENCE.finditer(text) if m["lang"] == "sh"
            for line in m["body"].splitlines() if line.strip() and not line.lstrip().startswith("#")]


def _argv(line: str, python: str) -> list[str]:
    """A README command line as argv: ``gear-harness`` is ``python -m gear_harness`` (what the README says it
    is), ``python`` the Python of the environment the plugin is installed in."""
    words = shlex.split(line, comments=True)
    if words[0] == "gear-harness":
        return [python, "-m", "gear_harness", *words[1:]]
    if words[0] == "python":
        return [python, *words[1:]]
    raise AssertionError(f"unexpected command in the README's plugin section: {line}")


# ---------------------------------------------------------------------------------------------
# The plugin package, as the README gives it
# ---------------------------------------------------------------------------------------------


def test_the_plugin_blocks_make_a_whole_package():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    files = plugin_files()
    assert {"my-plugin/pyproject.toml", "my-plugin/my_plugin/__init__.py"} <= set(files)
    pyproject = tomllib.loads(files["my-plugin/pyproject.toml"])
    assert pyproject["build-system"] == {"requires": ["setuptools>=68"], "build-backend": "setuptools.build_meta"}
    groups = pyproject["project"]["entry-points"]
    assert set(groups) == {"gear_harness.methods", "gear_harness.problems"}
    assert pyproject["project"]["dependencies"] == ["gear-harness"]
    install = shell_lines(section("Installing it"))
    assert ".venv/bin/pip install -e ../my-plugin" in " ".join(install)
    assert "--no-build-isolation" in section("Installing it")  # what the fixture below adds, being offline


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory):
    """The README's plugin installed with ``pip install -e`` into an environment of its own that sees this
    gear-harness (its site folder added, as a venv of the checkout would have it), offline."""
    root = tmp_path_factory.mktemp("readme")
    for path, body in plugin_files().items():
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text(body, encoding="utf-8")
    env_dir = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True, timeout=TIMEOUT)
    python = str(env_dir / "bin" / "python")
    site_dir = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                              capture_output=True, text=True, check=True).stdout.strip()
    ours = sysconfig.get_paths()["purelib"]
    Path(site_dir, "gear_harness_env.pth").write_text(f"import site; site.addsitedir({ours!r})\n")
    # the README's `pip install -e ../my-plugin`, offline: no --no-deps, so gear-harness must be found installed
    subprocess.run([python, "-m", "pip", "install", "--quiet", "--no-index", "--no-build-isolation", "-e",
                    str(root / "my-plugin")], check=True, timeout=TIMEOUT, cwd=root)
    return root, python


@pytest.fixture(scope="module")
def plugin_commands(plugin_env):
    """Every command of the README's "Checking and running it", run in order in the plugin's environment;
    keyed by the command line."""
    root, python = plugin_env
    done = {}
    for line in shell_lines(section("Checking and running it")):
        done[line] = subprocess.run(_argv(line, python), capture_output=True, text=True, cwd=root, timeout=TIMEOUT)
    return done


def _result(plugin_commands, start: str) -> subprocess.CompletedProcess:
    (line,) = [line for line in plugin_commands if line.startswith(start)]
    result = plugin_commands[line]
    assert result.returncode == 0, f"{line}\n{result.stdout}\n{result.stderr}"
    return result


def test_the_plugin_is_listed(plugin_commands):
    methods = {line.split()[0]: line for line in _result(plugin_commands, "gear-harness list methods").stdout
               .splitlines() if line.strip()}
    assert "available" in methods["my-heun"].split()
    problems = _result(plugin_commands, "gear-harness list problems").stdout
    assert "my-logistic" in problems and "rate=1" in problems


def test_the_plugin_passes_the_conformance_kit(plugin_commands):
    _result(plugin_commands, "python -c")


def test_the_plugin_runs_and_reports(plugin_env, plugin_commands):
    root, _ = plugin_env
    out = _result(plugin_commands, "gear-harness run").stdout
    assert "2 run (2 ok)" in out
    rows = gear_harness.load(db=str(root / "results" / "my-plugin.sqlite"))
    assert set(rows["status"]) == {"ok"} and len(rows) == 2
    assert rows["err_final"].max() < 1e-4 and rows["err_traj"].max() < 1e-3
    _result(plugin_commands, "gear-harness report")
    assert "my-heun" in (root / "results" / "my-plugin" / "report.md").read_text(encoding="utf-8")


def test_the_plugin_tests_pass(plugin_env):
    root, python = plugin_env
    out = subprocess.run([python, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"], capture_output=True,
                         text=True, cwd=root / "my-plugin", timeout=TIMEOUT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 passed" in out.stdout


# ---------------------------------------------------------------------------------------------
# The command line the README names
# ---------------------------------------------------------------------------------------------


@cache
def help_text(*subcommand: str) -> str:
    out = subprocess.run([sys.executable, "-m", "gear_harness", *subcommand, "--help"], capture_output=True,
                         text=True, timeout=TIMEOUT)
    assert out.returncode == 0, out.stderr
    return out.stdout


def subcommands() -> set[str]:
    usage = re.search(r"\{([a-z,]+)\}", help_text())
    return set(usage.group(1).split(","))


def readme_commands() -> list[list[str]]:
    """Every ``gear-harness …`` / ``python -m gear_harness …`` in the README (``sh`` blocks and code spans), as
    words; a placeholder (``<command>``, ``…``) ends the words."""
    text = readme_text()
    code = [re.sub(r"\s#.*", "", line) for line in shell_lines(text)]
    code += CODE_SPAN.findall(FENCE.sub("", text))
    commands = []
    for piece in code:
        for match in COMMAND.finditer(piece):
            words = []
            for word in match["args"].split():
                if word.startswith(("<", "…")) or "…" in word:
                    break
                words.append(word)
            if words:
                commands.append(words)
    return commands


def test_the_readme_names_commands():
    named = {words[0] for words in readme_commands()}
    assert {"list", "run", "report", "reproduce", "export"} <= named


@pytest.mark.parametrize("words", readme_commands(), ids=" ".join)
def test_every_command_of_the_readme_exists(words):
    if words[0].startswith("-"):
        assert set(OPTION.findall(" ".join(words))) <= set(OPTION.findall(help_text()))
        return
    assert words[0] in subcommands(), f"the README names `gear-harness {words[0]}`, which does not exist"
    helped = help_text(words[0])
    for option in OPTION.findall(" ".join(words[1:])):
        assert re.search(rf"(?<![\w-]){option}(?![\w-])", helped), f"`gear-harness {words[0]}` has no option {option}"
    if words[0] == "list" and len(words) > 1:
        assert words[1] in {"methods", "problems"}


def test_every_option_the_command_line_section_names_exists():
    every_help = "\n".join([help_text(), *(help_text(s) for s in sorted(subcommands()))])
    known = set(OPTION.findall(every_help))
    named = {span for span in CODE_SPAN.findall(section("Command line")) if OPTION.fullmatch(span)}
    assert named, "the Command line section names no option"
    assert named <= known, f"options the README names but the command line lacks: {sorted(named - known)}"


def test_the_console_script_is_beside_the_python():
    """What `source .venv/bin/activate` puts on PATH: `gear-harness` beside the venv's python."""
    script = Path(sys.executable).parent / "gear-harness"
    if sys.prefix == sys.base_prefix:
        pytest.skip("not running in a venv")
    assert script.exists()
    out = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=TIMEOUT)
    assert out.returncode == 0 and "list" in out.stdout


def test_the_readme_uses_the_import_name_gear_harness():
    text = readme_text()
    for old in ("python -m harness", "import harness", "harness.run(", "harness.load(", "harness.write_report("):
        assert not re.search(rf"(?<![\w.]){re.escape(old)}", text), f"the README still says {old!r}"


#: a Python example of the README run as it is: the marker, then the fenced block
EXAMPLE_BLOCK = re.compile(r"^<!-- example: (?P<path>[\w./-]+) -->\n```python\n(?P<body>.*?)^```$", re.S | re.M)


def test_the_solver_examples_pass_the_conformance_kit_and_reach_the_tolerance():
    from gear_harness.core import Request, Status
    from gear_harness.registry import get_problem
    from gear_harness.testing import check_method

    (body,) = [m["body"] for m in EXAMPLE_BLOCK.finditer(readme_text()) if m["path"] == "solvers.py"]
    namespace: dict = {}
    exec(compile(body, "README.md:solvers.py", "exec"), namespace)
    pendulum = get_problem("pendulum")
    exact = pendulum.reference.final()
    for method, rtol, bound in ((namespace["heun_euler"], 1e-6, 1e-4), (namespace["bs32"], 1e-8, 1e-6)):
        check_method(method)
        solution = method.solve(pendulum, Request(rtol=rtol, atol=rtol * 1e-3, t_eval=np.linspace(0.0, 10.0, 11)))
        assert solution.status is Status.OK, solution.message
        assert np.max(np.abs(solution.y_final - exact)) < bound * np.max(np.abs(exact))
        # the dense output is the Hermite cubic, not a constant: the grid values follow the exact solution
        assert np.max(np.abs(solution.y_eval - pendulum.reference.values(np.linspace(0.0, 10.0, 11)))) < 10 * bound

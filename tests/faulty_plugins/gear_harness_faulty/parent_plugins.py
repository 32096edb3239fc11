"""Plugins that misbehave in the harness's own process (issue 20, items 1, 2, 3, 6, 15a), for
``tests/test_parent_isolation.py``, and :func:`install`, which writes a distribution holding the entry points of
the named plugins only (these and those of :mod:`gear_harness_faulty.third_round`), so that each test sees exactly
the ones it tests.

Environment variables read here (optional): ``FAULTY_PIDFILE``: ``parent-session-fork`` appends the pid of the
``sleep 600`` it starts in a session of its own.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

from gear_harness.core import Capabilities, Method, Problem, ProblemFactory, Request, Solution

from . import PLUGIN_ROOT, honest, third_round

DIST_NAME = "gear_harness_faulty_parent"
DIST_VERSION = "0.1"
CITATION = "gear-harness test suite, issue 20 (plugin code in the parent); not a numerical method"


class ParentFaulty(Method):
    """An honest solver (SciPy's RK45) with one side effect, ``how``."""

    capabilities = Capabilities(adaptive=True)
    citation = CITATION

    def __init__(self, how: str, description: str):
        self.how = how
        self.name = f"parent-{how}"
        self.description = description

    def solve(self, problem: Problem, request: Request) -> Solution:
        if self.how == "close-fds":
            os.closerange(3, 4096)  # every inherited descriptor, the pipe to the harness among them
        elif self.how == "session-fork":
            child = subprocess.Popen(["sleep", "600"], stdin=subprocess.DEVNULL, start_new_session=True)
            pidfile = os.environ.get("FAULTY_PIDFILE")
            if pidfile:
                with open(pidfile, "a") as handle:
                    handle.write(f"{child.pid}\n")
        return honest(problem, request)


def _interrupting_build(**_: Any) -> Problem:
    raise KeyboardInterrupt


METHODS: dict[str, Method] = {
    "parent-close-fds": ParentFaulty("close-fds", "closes every inherited file descriptor, then solves (tests)"),
    "parent-session-fork": ParentFaulty("session-fork", "starts `sleep 600` in a session of its own (tests)"),
}
PROBLEMS: dict[str, ProblemFactory] = {
    "parent-factory-interrupt": ProblemFactory(name="parent-factory-interrupt", build=_interrupting_build,
                                               summary="a factory whose build raises KeyboardInterrupt (tests)"),
}
parent_close_fds = METHODS["parent-close-fds"]
parent_session_fork = METHODS["parent-session-fork"]
parent_factory_interrupt = PROBLEMS["parent-factory-interrupt"]


def entry_point(name: str) -> tuple[str, str]:
    """``(group, "module:attr")`` of the plugin ``name``, of this module or of :mod:`.third_round`."""
    if name in METHODS:
        return "gear_harness.methods", f"{__name__}:{name.replace('-', '_')}"
    if name in PROBLEMS:
        return "gear_harness.problems", f"{__name__}:{name.replace('-', '_')}"
    return third_round.entry_point(name)


def install(target_dir: str | os.PathLike, selected: list[str] | tuple[str, ...],
            env: dict[str, str] | None = None) -> dict[str, str]:
    """Write ``gear_harness_faulty_parent-0.1.dist-info`` into ``target_dir`` with the entry points of ``selected``
    only; return a copy of ``env`` (default ``os.environ``) under which ``gear-harness`` sees them."""
    groups: dict[str, list[str]] = {}
    for name in selected:
        group, value = entry_point(name)
        groups.setdefault(group, []).append(f"{name} = {value}")
    target = Path(target_dir)
    info = target / f"{DIST_NAME}-{DIST_VERSION}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {DIST_NAME}\nVersion: {DIST_VERSION}\n"
                                   "Summary: gear-harness plugins that misbehave in the parent (tests)\n")
    (info / "entry_points.txt").write_text("".join(f"[{group}]\n" + "\n".join(lines) + "\n\n"
                                                   for group, lines in groups.items()))
    out = dict(os.environ if env is None else env)
    parts = [str(target.resolve()), str(PLUGIN_ROOT)] + ([out["PYTHONPATH"]] if out.get("PYTHONPATH") else [])
    out["PYTHONPATH"] = os.pathsep.join(parts)
    return out

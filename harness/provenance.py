"""Where a result comes from: versions of the harness and of every library that computes, and the CPU."""

from __future__ import annotations

import importlib.util
import os
import platform
import re
import subprocess
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any


def _version(dist: str) -> str | None:
    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def _git_commit(root: Path = Path(__file__).resolve().parent.parent) -> str | None:
    """The commit of the work tree at ``root``, with ``+dirty`` when tracked code (anything outside results/)
    differs from it."""
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5, check=True).stdout.strip()
        # generated reports under results/ do not make the code dirty: `make reports` rewrites them as it goes
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":(exclude)results"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def sundials_version() -> str | None:
    """The version of the installed SUNDIALS headers (what scikits.odes builds against), if any."""
    for path in ("/usr/include/sundials/sundials_config.h", "/usr/local/include/sundials/sundials_config.h"):
        try:
            with open(path) as fh:
                for line in fh:
                    if line.startswith("#define SUNDIALS_VERSION "):
                        return line.split()[2].strip('"')
        except OSError:
            continue
    return None


@lru_cache(maxsize=1)
def scikits_odes_realtype() -> str | None:
    """The C type the installed scikits.odes declares for SUNDIALS' ``sunrealtype`` ("double" for the build
    that scripts/bootstrap.sh makes, "float" for PyPI's 2.7.0, which rounds to single precision), read from its
    ``c_sundials.pxd``; None when scikits.odes is not installed or the declaration is not found."""
    try:
        spec = importlib.util.find_spec("scikits.odes.sundials")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        try:
            text = (Path(folder) / "c_sundials.pxd").read_text()
        except OSError:
            continue
        found = re.search(r"^\s*ctypedef\s+(.+?)\s+sunrealtype\s*$", text, re.MULTILINE)
        if found:
            return found.group(1)
    return None


def scikits_odes_build() -> str | None:
    """scikits.odes' version with the precision it was built for, for instance ``2.7.0 (sunrealtype double)``."""
    installed = _version("scikits.odes")
    if installed is None:
        return None
    realtype = scikits_odes_realtype()
    return f"{installed} (sunrealtype {realtype})" if realtype else installed


@lru_cache(maxsize=1)
def provenance() -> dict[str, Any]:
    """A dict of versions and machine facts, recorded with every run."""
    return {
        "harness_version": _version("gear-harness"),
        "git_commit": _git_commit(),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "pandas": _version("pandas"),
        "scikits_odes": scikits_odes_build(),
        "sundials": sundials_version(),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
    }

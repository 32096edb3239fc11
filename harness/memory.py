"""The peak memory of one solve, measured in a fresh interpreter.

:func:`peak_memory` starts ``python -m gear_harness.memory`` with a cell (problem spec, method, rtol or h):
the child builds the problem, solves it over a sliver of its span (to load what the method imports on
first use), reads its resident-memory high-water mark (Linux's ``VmHWM``: the *baseline*, the interpreter
with NumPy, SciPy, the registry, the problem and the method's libraries), solves once without an output
grid, as the timing runs do, and reads the mark again (the *peak*). ``added_mb`` = peak − baseline
is what the solve itself needed at its worst (Jacobian, factorizations, the method's history).

``VmHWM`` and not ``ru_maxrss``: Linux carries ``ru_maxrss`` over from the parent through fork and exec,
so a child of a large parent would report the parent's peak. Where ``/proc`` is missing (not Linux) the
reading is ``ru_maxrss`` and the report says so through ``source``.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import subprocess
import sys
import time
from typing import Any

#: seconds a measurement may take before it is given up
DEFAULT_TIMEOUT = 120.0
#: the share of the span the warm-up solve covers
WARM_UP_SHARE = 1e-6


def high_water_mb() -> tuple[float, str]:
    """This process's peak resident memory in MB and where it was read (``VmHWM`` or ``ru_maxrss``)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0, "VmHWM"
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "ru_maxrss"


def _measure(cell: dict[str, Any]) -> dict[str, Any]:
    """In the child: build, read the baseline, solve once, read the peak."""
    from .core import Request
    from .registry import get_method, get_problem

    problem = get_problem(cell["problem"])
    method = get_method(cell["method"])
    rtol, h = cell.get("rtol"), cell.get("h")
    request = Request(rtol=rtol, atol=problem.atol_for(rtol) if rtol is not None else None, h=h)
    # a warm-up over a sliver of the span loads what the method imports on first use (a sparse LU, a C
    # library), so that the baseline holds it and "added" is the solve's own memory
    t0, t1 = problem.t_span
    sliver = dataclasses.replace(problem, t_span=(t0, t0 + WARM_UP_SHARE * (t1 - t0)))
    if h is not None:
        request_warm = dataclasses.replace(request, h=min(h, WARM_UP_SHARE * (t1 - t0)))
    else:
        request_warm = request
    method.solve(sliver, request_warm)
    baseline, source = high_water_mb()
    started = time.perf_counter()
    solution = method.solve(problem, request)
    seconds = time.perf_counter() - started
    peak, _ = high_water_mb()
    return {"baseline_mb": baseline, "peak_mb": peak, "added_mb": peak - baseline, "seconds": seconds,
            "status": str(getattr(solution.status, "value", solution.status)), "source": source, "n": problem.n}


def peak_memory(problem: str, method: str, *, rtol: float | None = None, h: float | None = None,
                timeout: float = DEFAULT_TIMEOUT) -> dict[str, Any]:
    """The memory of one solve of ``method`` on the problem spec ``problem`` at ``rtol`` (or step ``h``),
    in a fresh interpreter: ``baseline_mb``, ``peak_mb``, ``added_mb``, ``seconds`` (that one solve),
    ``status`` (the solve's), ``source``, ``n``; on a failure of the child, ``{"error": message}``."""
    cell = {"problem": problem, "method": method, "rtol": rtol, "h": h}
    try:
        done = subprocess.run([sys.executable, "-m", "gear_harness.memory", json.dumps(cell)], capture_output=True,
                              text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"error": f"no reading within {timeout:g} s"}
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        return {"error": lines[-1] if lines else f"exit code {done.returncode}"}
    lines = done.stdout.strip().splitlines()
    if not lines:
        return {"error": "the measuring process printed nothing"}
    try:
        return json.loads(lines[-1])
    except ValueError:
        return {"error": f"unreadable reading: {lines[-1][:200]}"}


if __name__ == "__main__":  # pragma: no cover - the child of peak_memory
    print(json.dumps(_measure(json.loads(sys.argv[1]))))

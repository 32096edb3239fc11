"""The compiled Gear kernel, ``gear_harness.methods.gear_kernel`` (methods/gear_kernel.pyx), as an optional
extension; everything else is declared in pyproject.toml.

Optional: where Cython, NumPy's headers, SciPy's ``cython_lapack`` or a C compiler is missing, or the build fails,
the install goes on without it and ``gear`` runs the Python kernel, saying so (``gear-harness list methods``;
``gear_harness.methods.gear.compiled_kernel_status()``). scripts/bootstrap.sh makes it an error in CI. The sha256
of the .pyx is compiled in (GEAR_KERNEL_SOURCE_SHA256), so that a build older than its source is refused at run
time rather than trusted. ``-ffp-contract=off``: no fused multiply-adds, so that the C loop rounds as NumPy's
elementwise operations do (the two kernels take the same steps, bit for bit; tests/test_gear_kernel.py).
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

from setuptools import setup

SOURCE = Path("methods") / "gear_kernel.pyx"


def kernel_extensions() -> list:
    try:
        import numpy
        import scipy.linalg  # noqa: F401 - cython_lapack's .pxd ships with SciPy
        from Cython.Build import cythonize
        from setuptools import Extension
    except ImportError as exc:
        print(f"setup.py: the compiled Gear kernel is not built ({exc}); gear runs the Python kernel",
              file=sys.stderr)
        return []
    digest = hashlib.sha256(SOURCE.read_bytes()).hexdigest()
    extension = Extension(
        "gear_harness.methods.gear_kernel",
        [str(SOURCE)],
        include_dirs=[numpy.get_include()],
        define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION"),
                       ("GEAR_KERNEL_SOURCE_SHA256", f'"{digest}"')],
        extra_compile_args=["-O2", "-ffp-contract=off"],
        optional=True,
    )
    return cythonize([extension], compiler_directives={"language_level": 3}, quiet=True)


setup(ext_modules=kernel_extensions())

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
from setuptools.command.build_ext import build_ext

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
    try:
        return cythonize([extension], compiler_directives={"language_level": 3}, quiet=True)
    except Exception as exc:  # noqa: BLE001 - a .pyx Cython cannot translate: the install goes on without it
        print(f"setup.py: the compiled Gear kernel is not built (Cython: {exc}); gear runs the Python kernel",
              file=sys.stderr)
        return []


class OptionalBuildExt(build_ext):
    """build_ext that says so and goes on when the kernel does not compile (no C compiler, missing headers):
    setuptools' ``optional=True`` lets some of those failures through."""

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except Exception as exc:  # noqa: BLE001 - any failure of the optional build: the install goes on
            print(f"setup.py: the compiled Gear kernel failed to build ({exc}); gear runs the Python kernel",
                  file=sys.stderr)
            # nothing to copy or to list for it (a new list: build_extensions is iterating over the old one)
            self.extensions = [other for other in self.extensions if other is not ext]


setup(ext_modules=kernel_extensions(), cmdclass={"build_ext": OptionalBuildExt})

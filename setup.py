"""Build of the C extension rcmarm._core (everything else is in pyproject.toml)."""

from pathlib import Path

import numpy
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# Optimisation flags per compiler family (``self.compiler.compiler_type``); the extension builds
# with none of them, only slower, so an unknown compiler gets none.
#
# unix (gcc, clang): portable, no -march=native. The batch kernels carry an AVX2+FMA clone chosen
# at run time (docs/performance.md); -ffp-contract=fast lets that clone fuse multiply-adds (ISO C
# mode would turn contraction off). -fno-math-errno lets sqrt inline. No -ffast-math: the kernels
# rely on IEEE rounding.
# msvc: /O2 (speed), /fp:precise (IEEE semantics, its default, stated; no /fp:fast for the same
# reason as above).
COMPILE_ARGS = {
    "unix": ["-O3", "-std=c99", "-fno-math-errno", "-ffp-contract=fast"],
    "mingw32": ["-O3", "-std=c99", "-fno-math-errno", "-ffp-contract=fast"],
    "cygwin": ["-O3", "-std=c99", "-fno-math-errno", "-ffp-contract=fast"],
    "msvc": ["/O2", "/fp:precise"],
}


class BuildExt(build_ext):
    """build_ext that adds the flags of the compiler it is about to use."""

    def build_extensions(self):
        flags = COMPILE_ARGS.get(self.compiler.compiler_type, [])
        for ext in self.extensions:
            ext.extra_compile_args = [*flags, *ext.extra_compile_args]
        super().build_extensions()


# The units of the compiled core, one per concern (docs/architecture.md, "The compiled core"):
# every .c of src/rcmarm/_core/, in a fixed order; their shared headers are in the same folder
# (MANIFEST.in ships them in the sdist).
CORE = "src/rcmarm/_core"
SOURCES = sorted(p.as_posix() for p in Path(CORE).glob("*.c"))
HEADERS = sorted(p.as_posix() for p in Path(CORE).glob("*.h"))

setup(
    ext_modules=[
        Extension("rcmarm._core", SOURCES, depends=HEADERS,
                  include_dirs=[numpy.get_include(), CORE])
    ],
    cmdclass={"build_ext": BuildExt},
)

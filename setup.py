"""Build of the C extension rcmarm._core (everything else is in pyproject.toml)."""

import numpy
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "rcmarm._core",
            ["src/rcmarm/_core.c"],
            include_dirs=[numpy.get_include()],
            # Portable: no -march=native. The batch kernels carry an AVX2+FMA clone chosen at
            # run time (docs/performance.md); -ffp-contract=fast lets that clone fuse
            # multiply-adds (ISO C mode would turn contraction off). -fno-math-errno lets sqrt
            # inline. No -ffast-math: the kernels rely on IEEE rounding.
            extra_compile_args=["-O3", "-std=c99", "-fno-math-errno", "-ffp-contract=fast"],
        )
    ]
)

"""The compiled paths against their numpy references with every SIMD build forced (issue 22.1).

A result that depends on the CPU must fail on any machine, not only on the one whose rounding
goes the other way. Three layers pick a build from the running CPU, and each changes the last bits
of a result: rcmarm's own batch kernels (baseline or the AVX2+FMA clone; ``RCMARM_SIMD``), numpy's
ufuncs (x86-64-v2, -v3 or -v4 loops: ``NPY_DISABLE_CPU_FEATURES``) and glibc's libm (``sin``,
``cos``, ``exp``, ... with or without FMA: ``GLIBC_TUNABLES=glibc.cpu.hwcaps``). Each profile below
runs the tests that compare a compiled path with its reference in a fresh interpreter, with the
three layers forced down to what a CPU of that level would use:

- ``x86-64-v2``: no AVX2, no FMA, no AVX-512 anywhere (an older or a virtualized CPU);
- ``x86-64-v3``: AVX2+FMA, no AVX-512 (most AMD Zen 2/3 and Intel client CPUs).

The machine's own level (AVX-512 here, where the CPU has it) is the ordinary test run. A profile
the CPU cannot provide (AVX2 on a CPU without it) is skipped, saying so.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from rcmarm import _core

ROOT = Path(__file__).resolve().parent.parent

#: The tests that compare a compiled path with its numpy reference.
COMPILED_VS_REFERENCE = [
    "tests/control/test_limit_decisions.py",
    "tests/control/test_fast_task_priority.py",
    "tests/control/test_compiled_stack.py",
    "tests/control/test_compiled_safety.py",
    "tests/control/test_fast_step.py",
    "tests/kinematics/test_fast.py",
    "tests/model/test_general_coupling.py",
    "tests/study/test_fold.py",
    "tests/study/test_dexterity_units.py",
]

_NUMPY_ABOVE_V2 = "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"
_NUMPY_ABOVE_V3 = "X86_V4 AVX512_ICL AVX512_SPR"
PROFILES = {
    "x86-64-v2": {"RCMARM_SIMD": "baseline", "NPY_DISABLE_CPU_FEATURES": _NUMPY_ABOVE_V2,
                  "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"},
    "x86-64-v3": {"RCMARM_SIMD": "avx2", "NPY_DISABLE_CPU_FEATURES": _NUMPY_ABOVE_V3,
                  "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX512F"},
}
#: What rcmarm's batch kernels must report under each profile.
EXPECTED_KERNELS = {"x86-64-v2": "baseline", "x86-64-v3": "avx2+fma"}

_PROBE = ("import numpy as np, rcmarm; from rcmarm import _core; "
          "from numpy._core._multiarray_umath import __cpu_features__ as f; "
          "x = np.linspace(-10, 10, 4097); "
          "print(_core.simd(), hash(np.sin(x).tobytes()), int(f.get('AVX512_SKX', 0)))")


def _env(profile: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTEST_ADDOPTS",)}
    env.update(PROFILES[profile])
    return env


def _probe(env: dict[str, str]) -> tuple[str, str, bool]:
    """(rcmarm's batch kernels, a hash of numpy's sin on 4097 points, whether the CPU has
    AVX-512 (numpy's x86-64-v4 loops))."""
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    return out[0], out[1], out[2] == "1"


def _x86() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64")


@pytest.mark.skipif(not _x86(), reason="the SIMD profiles are x86-64 levels")
@pytest.mark.parametrize("profile", list(PROFILES))
def test_compiled_paths_with_simd_build_forced(profile):
    env = _env(profile)
    kernels = _probe(env)[0]
    if kernels != EXPECTED_KERNELS[profile]:
        assert profile != "x86-64-v2", "RCMARM_SIMD=baseline did not force the baseline kernels"
        pytest.skip(f"{profile}: this CPU has no AVX2+FMA (kernels: {kernels})")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "-x", *COMPILED_VS_REFERENCE], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=1800)
    tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-25:])
    assert r.returncode == 0, f"{profile}: the compiled paths differ from the references:\n{tail}"
    assert " passed" in tail and " failed" not in tail, tail


@pytest.mark.skipif(not _x86(), reason="the SIMD profiles are x86-64 levels")
def test_profiles_force_what_they_say():
    """Each profile changes what it claims to: rcmarm's kernels, and (where the CPU has more
    than x86-64-v2) numpy's rounding. A profile that forced nothing would test nothing."""
    native = _probe(dict(os.environ))
    v2 = _probe(_env("x86-64-v2"))
    assert v2[0] == "baseline"
    if native[2]:
        # numpy's v2 sin differs from its AVX-512 loop in the last bits somewhere on 4097 points
        assert v2[1] != native[1], "NPY_DISABLE_CPU_FEATURES changed nothing"


def test_bad_rcmarm_simd_is_a_clear_error():
    env = dict(os.environ, RCMARM_SIMD="avx9")
    r = subprocess.run([sys.executable, "-c", "import rcmarm"], env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode != 0
    assert "RCMARM_SIMD must be 'baseline' or 'avx2'" in r.stderr


def test_rcmarm_simd_baseline_caps_set_simd():
    """Under RCMARM_SIMD=baseline a test's ``_set_simd(True)`` (restoring the best kernels)
    keeps the baseline: the profile holds for the whole run."""
    env = dict(os.environ, RCMARM_SIMD="baseline")
    code = "from rcmarm import _core; print(_core._set_simd(True), _core.simd())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert out == ["False", "baseline"]
    assert _core.simd() in ("baseline", "avx2+fma")

"""What a stored result records about how it was made, besides its parameters: the code version and the
numerical environment.

The same code and parameters store the same outcomes push for push on one machine, but not always on
another: numpy picks its SIMD kernels for the CPU at import (AVX2 on one machine, AVX-512 on the next), and
kernels that round differently end a push near the edge of a fall otherwise (docs/results/README.md). So
every campaign, trial and recording stores ``environment()`` next to ``code_version()``.
"""

from __future__ import annotations

import os
import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

#: the packages whose versions decide the numbers: physics (dartpy), numerics (numpy, scipy), the learner's
#: compiled kernels (numba, llvmlite) and the codec (msgspec)
NUMERIC_PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "dartpy", "msgspec")


def code_version() -> str:
    """``git describe --always --dirty`` of the code; outside a checkout BIPED_CODE_VERSION (set in the docker
    image at build time), else the package version."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            return out.stdout.strip()
    except OSError:
        pass
    if os.environ.get("BIPED_CODE_VERSION", "unknown") != "unknown":
        return os.environ["BIPED_CODE_VERSION"]
    return version("biped")


def numpy_simd() -> list[str]:
    """The SIMD targets numpy dispatches to in this process (e.g. ["X86_V3"] for AVX2): those it was built
    for that the CPU has and NPY_DISABLE_CPU_FEATURES does not turn off; [] if numpy does not say."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:
        return []
    return [target for target in __cpu_dispatch__ if __cpu_features__.get(target)]


def environment() -> dict:
    """This process's numerical environment: Python, the machine, the versions of ``NUMERIC_PACKAGES``
    (None if one is not installed) and numpy's SIMD targets."""
    packages = {}
    for name in NUMERIC_PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    return {"python": platform.python_version(), "machine": platform.machine(), "packages": packages,
            "numpy_simd": numpy_simd()}


def environment_label(env: dict) -> str:
    """``environment()`` in one line: "Python 3.11.7 x86_64, numpy 2.4.6 (SIMD X86_V3), scipy 1.17.1, ..."."""
    packages = [f"{name} {v}" + (f" (SIMD {'+'.join(env['numpy_simd']) or 'baseline'})" if name == "numpy" else "")
                for name, v in env["packages"].items() if v is not None]
    return ", ".join([f"Python {env['python']} {env['machine']}", *packages])

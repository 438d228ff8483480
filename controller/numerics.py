"""The floating-point environment of every jetcub process: one home for what makes the same
configuration and seed give the same numbers, bit for bit, on every x86-64 machine (ours).

numpy and scipy ship OpenBLAS built for many CPUs at once and pick the kernels at load time by
the CPU they find (Haswell, SkylakeX, Zen, ...); numpy also dispatches its own loops (exp, log1p,
arctan2, ...) to AVX-512 where the CPU has it. Each choice is exact, but they round differently:
a matrix product on an AVX-512 machine differs in the last bits from the same product on an AVX2
one, and a closed loop run for seconds turns those bits into different figures (measured: the
thrust margins of Tasks 2-3 moved by 0.04-0.15 N between two machines of the same kind of cloud
host). So every jetcub process pins both choices to what every x86-64 CPU with AVX2 and FMA
runs — OpenBLAS's Haswell kernels, numpy's AVX2 loops — before numpy is first imported:
:func:`pin` (called by the packages' ``__init__`` and by the test suite's conftest). A process
that imported numpy first keeps the CPU's own choice; :func:`fingerprint` says which choice a
process runs, it is written to the provenance of every verdicts.json and checked on every
worker of a distributed campaign. The pin is the default only: a variable already set in the
environment is kept (so a user can ask for another kernel, and the fingerprint shows it).

Pure standard library: imported before numpy, and by the FMUs' embedded interpreters.
"""

from __future__ import annotations

import ctypes
import os
import platform
import sys
from collections.abc import MutableMapping

#: the environment pinned on x86-64 (ours): OpenBLAS's kernels for Haswell (AVX2 + FMA) with the
#: L2 cache size its blocking assumes [KiB] (else read off the CPU), and numpy without its AVX-512
#: loops (names of numpy 2.4's dispatch targets; a name the machine does not have is ignored)
X86_64_ENV = {
    "OPENBLAS_CORETYPE": "Haswell",
    "OPENBLAS_L2_SIZE": "512",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}


def pinned_env() -> dict[str, str]:
    """The variables :func:`pin` sets on this machine's architecture (none off x86-64)."""
    return dict(X86_64_ENV) if platform.machine().lower() in ("x86_64", "amd64") else {}


def pin(environ: MutableMapping[str, str] | None = None) -> bool:
    """Set the pinned variables in ``environ`` (default ``os.environ``) where they are unset, if
    numpy is not yet imported in this process; True if so. Otherwise nothing is set (False): the
    process keeps its CPU's choice and the processes it starts inherit the same environment, so
    a campaign never mixes two roundings."""
    if "numpy" in sys.modules:
        return False
    env = os.environ if environ is None else environ
    for name, value in pinned_env().items():
        env.setdefault(name, value)
    return True


def fingerprint() -> dict[str, str | list[str] | None]:
    """What decides the rounding of this process: the architecture, the OpenBLAS kernels numpy's
    and scipy's libraries picked, numpy's active dispatch targets, and the two variables."""
    out: dict[str, str | list[str] | None] = {"machine": platform.machine()}
    try:
        import numpy
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__  # type: ignore[import-not-found]
    except ImportError:  # a numpy without these internals: say so rather than guess
        out["numpy_dispatch"] = None
    else:
        out["numpy_dispatch"] = [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]
        libs = []
        for libdir in ("numpy.libs", "scipy.libs"):
            core = _openblas_core_in(os.path.dirname(os.path.dirname(numpy.__file__)), libdir)
            if core:
                libs.append(core)
        out["openblas"] = libs or None
    for name in X86_64_ENV:
        out[name] = os.environ.get(name)
    return out


def _openblas_core_in(site: str, libdir: str) -> str | None:
    """``libdir:Kernel`` for the scipy-openblas library in ``site/libdir`` (None if absent)."""
    from pathlib import Path

    d = Path(site) / libdir
    for lib in sorted(d.glob("libscipy_openblas*.so*")) if d.is_dir() else ():
        try:
            so = ctypes.CDLL(str(lib))
        except OSError:
            continue
        for sym in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            fn = getattr(so, sym, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return f"{libdir}:{fn().decode()}"
    return None

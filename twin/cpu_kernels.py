"""The AVX2 kernels the goldens and the selection records were made with (numpy, OpenBLAS, torch), asked for by
environment variables before those libraries are imported. This module imports nothing but the standard library,
so ``tests/conftest.py`` and ``scripts/select_checkpoint.py`` can call it first.

On AVX-512 machines the libraries' own kernels differ from the AVX2 ones in the last bits, and a contact episode
carries such a bit on (``tests/conftest.py``; docs/twin.md, "Determinism"). The twin itself keeps the libraries'
choice; the tests and the checkpoint selection ask for these.
"""

from __future__ import annotations

import os
import platform

AVX2_KERNELS = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "DNNL_MAX_CPU_ISA": "AVX2",
}


def kernels(env=None) -> dict[str, str | None]:
    """The kernel settings in effect (``AVX2_KERNELS``' variables as ``env``, default ``os.environ``, has them;
    None: unset)."""
    env = os.environ if env is None else env
    return {name: env.get(name) for name in AVX2_KERNELS}


def unset_avx2(env=None) -> list[str]:
    """The ``AVX2_KERNELS`` variables ``env`` lacks on an x86-64 machine (none elsewhere: no such kernels)."""
    env = os.environ if env is None else env
    if platform.machine() not in ("x86_64", "AMD64"):
        return []
    return [name for name in AVX2_KERNELS if name not in env]


def ask_avx2(env=None) -> list[str]:
    """Sets the ``AVX2_KERNELS`` variables ``env`` lacks on x86-64 (a variable already set wins); returns them."""
    env = os.environ if env is None else env
    missing = unset_avx2(env)
    for name in missing:
        env[name] = AVX2_KERNELS[name]
    return missing

"""Test-session setup that must run before numpy and torch are imported.

The numerical libraries pick their kernels by CPU: OpenBLAS its SkylakeX kernels, numpy its AVX-512 loops, and torch
(ATen, oneDNN) its AVX-512 code on AVX-512 machines. Those differ from the AVX2 kernels in the last bits (measured
2026-12-21 on an AMD EPYC with AVX-512: the golden tick sequence's joint angles by up to 3.6e-15 rad, the episodes'
joint-speed peaks, the VLA episode's series), and a contact episode carries such a bit on. The golden trajectories
(``tests/twin/data``, ``tests/scenarios/data``) were recorded with the AVX2 kernels, so the tests ask for them on
every x86-64 machine. The twin itself keeps the libraries' own choice: on the same machine the same seed gives the
same episode bit for bit; across machines only with the same kernels (``docs/twin.md``, "Determinism"). A variable
already set in the environment wins.
"""

import importlib.util
import os
import platform
from pathlib import Path

import pytest

AVX2_KERNELS = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "DNNL_MAX_CPU_ISA": "AVX2",
}

if platform.machine() in ("x86_64", "AMD64"):
    for name, value in AVX2_KERNELS.items():
        os.environ.setdefault(name, value)


SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def load_script():
    """Import ``scripts/NAME.py`` as a module (scripts/ is no package): ``load_script("safety_press")``."""
    return _load_script

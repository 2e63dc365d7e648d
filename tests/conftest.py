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
from pathlib import Path

import pytest

from twin.cpu_kernels import ask_avx2  # noqa: E402 (the standard library only: numpy is not imported yet)

ask_avx2()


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

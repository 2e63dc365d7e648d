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


def _tiny_train_roots(tmp: Path, task: int):
    """Two tiny synthetic datasets of ``task`` under ``tmp`` (demonstrations: subject 0, two episodes of 20-30
    frames; a round: subject 1, one of 12-14) and encoders pretrained one step on the first: (demos, round_1, enc)."""
    from scenarios.dataset.collect import CollectConfig, collect
    from vla.config import get_config
    from vla.pretrain import load_frames, pretrain_encoders

    demos, round_1, enc = tmp / "demos", tmp / "round-1", tmp / "enc"
    collect(CollectConfig(out=demos, source="synthetic:frames=20-30", subjects=(0,), tasks=(task,), repetitions=2,
                          workers=1, progress=False))
    collect(CollectConfig(out=round_1, source="synthetic:frames=12-14", subjects=(1,), tasks=(task,), repetitions=1,
                          workers=1, progress=False))
    enc.mkdir()
    pretrain_encoders(get_config("forceu-vla-tiny"), load_frames([demos], 10, progress=False), enc, steps=1,
                      batch_size=4, progress=False)
    return demos, round_1, enc


@pytest.fixture(scope="session")
def tiny_train_roots():
    """Make two tiny training roots and their encoders: ``tiny_train_roots(tmp_path, task=1)``."""
    return _tiny_train_roots

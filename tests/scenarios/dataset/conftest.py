"""Shared fixtures: small datasets collected from the synthetic episode source (no physics, seconds)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from scenarios.dataset.collect import CollectConfig, collect

# Short episodes, some failures (to exercise discards), deterministic by seed.
SYNTHETIC = "synthetic:frames=12-24,fail_rate=0.5"


def _collect_synthetic(out: Path, episodes: int = 6, fmt: str = "v3", **kwargs):
    """Collect a small synthetic dataset in-process."""
    config = CollectConfig(out=out, episodes=episodes, fmt=fmt, source=kwargs.pop("source", SYNTHETIC), workers=1,
                           progress=False, **kwargs)
    return collect(config)


@pytest.fixture(scope="session")
def collect_synthetic():
    """``collect_synthetic(out, episodes=6, fmt="v3", **CollectConfig fields)`` -> CollectSummary."""
    return _collect_synthetic


@pytest.fixture(scope="session")
def synthetic_name() -> str:
    return SYNTHETIC


@pytest.fixture(scope="session")
def v3_dataset(tmp_path_factory) -> tuple[Path, object]:
    root = tmp_path_factory.mktemp("v3") / "ds"
    return root, _collect_synthetic(root, episodes=6, fmt="v3")


@pytest.fixture(scope="session")
def v21_dataset(tmp_path_factory) -> tuple[Path, object]:
    root = tmp_path_factory.mktemp("v21") / "ds"
    return root, _collect_synthetic(root, episodes=6, fmt="v2.1")


@pytest.fixture
def v3_copy(v3_dataset, tmp_path) -> Path:
    """A private copy of the v3 dataset that a test may damage."""
    target = tmp_path / "copy"
    shutil.copytree(v3_dataset[0], target)
    return target


@pytest.fixture
def tiny_dagger_inputs(tmp_path, tiny_checkpoint):
    """What ``forceu dagger`` starts from, in ``tmp_path``: a synthetic demonstration set (``demos``), a run whose one
    checkpoint is the tiny learner (``run``) and encoders pretrained one step (``enc``). Returns those three paths."""
    from vla.config import get_config
    from vla.pretrain import load_frames, pretrain_encoders

    demos, run, enc = tmp_path / "demos", tmp_path / "run", tmp_path / "enc"
    collect(CollectConfig(out=demos, source="synthetic:frames=20-30", subjects=(0,), tasks=(1,), repetitions=2,
                          workers=1, progress=False))
    (run / "checkpoints").mkdir(parents=True)
    shutil.copytree(tiny_checkpoint, run / "checkpoints" / "00000001")
    enc.mkdir()
    pretrain_encoders(get_config("forceu-vla-tiny"), load_frames([demos], 10, progress=False), enc, steps=1,
                      batch_size=4, progress=False)
    return demos, run, enc

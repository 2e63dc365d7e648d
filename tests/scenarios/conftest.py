"""Fixtures shared by the scenario tests' folders (dataset, runner, sweep, ...)."""

import pytest


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """An untrained ``forceu-vla-tiny`` checkpoint (seed 0): a learner for the DAgger, lockstep and sweep tests (one per module: a test may rewrite it)."""
    import torch

    from vla.checkpoint import save_checkpoint
    from vla.config import get_config
    from vla.model import VLAModel

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    save_checkpoint(path, VLAModel(get_config("forceu-vla-tiny")))
    return path

"""Shared fixtures of the vla tests: one thread (fast and deterministic on the shared CPU), small batches."""

import pytest
import torch

from vla.data import collate
from vla.synthetic import SyntheticScans


@pytest.fixture(autouse=True)
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="session")
def synthetic():
    return SyntheticScans(32, horizon=10, seed=0)


@pytest.fixture(scope="session")
def batch(synthetic):
    return collate([synthetic[i] for i in range(4)])

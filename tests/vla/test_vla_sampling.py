"""Source-weighted batches: every batch holds each source's share, each source walks its own permutations, the
batches are a function of (seed, step) so a resumed run continues them, and bad shares are refused."""

import collections

import numpy as np
import pytest
import torch

from vla.sampling import SharedStepBatchSampler, check_shares, normalised
from vla.train import TrainConfig, TrainError, train


def _batches(sampler):
    return [list(b) for b in sampler]


def test_every_batch_holds_each_source_s_share_and_each_frame_comes_once_a_pass():
    sampler = SharedStepBatchSampler([30, 10], [0.5, 0.5], batch_size=8, seed=0, start=0, end=10)
    batches = _batches(sampler)
    assert len(batches) == 10 and all(len(b) == 8 for b in batches)
    assert all(sum(i >= 30 for i in b) == 4 for b in batches)  # half of every batch from the 10-frame source
    small = collections.Counter(i for b in batches for i in b if i >= 30)
    assert sorted(small) == list(range(30, 40)) and set(small.values()) == {4}  # 40 draws: four passes of 10
    first_pass = [i for b in batches for i in b if i < 30][:30]  # the first 30 of the large source's 40 draws
    assert sorted(first_pass) == list(range(30))  # a permutation: no frame twice before every frame once


def test_uneven_shares_round_each_batch_and_add_up_exactly():
    sampler = SharedStepBatchSampler([50, 50, 50], [3, 1, 0], batch_size=6, seed=1, start=0, end=40)
    counts = np.array([[sum(lo <= i < lo + 50 for i in b) for lo in (0, 50, 100)] for b in _batches(sampler)])
    assert (counts.sum(axis=1) == 6).all() and (counts[:, 2] == 0).all()  # a zero share is never drawn
    assert set(counts[:, 0]) <= {4, 5} and set(counts[:, 1]) <= {1, 2}  # 4.5 and 1.5 rows, rounded per batch
    assert counts[:, 0].sum() == 180 and counts[:, 1].sum() == 60  # 3/4 and 1/4 of 240 rows exactly
    assert normalised([3, 1, 0]) == [0.75, 0.25, 0.0]


def test_batches_are_a_function_of_seed_and_step_so_a_resume_continues_them():
    whole = _batches(SharedStepBatchSampler([7, 13], [0.3, 0.7], 5, seed=3, start=0, end=12))
    parts = _batches(SharedStepBatchSampler([7, 13], [0.3, 0.7], 5, seed=3, start=0, end=5)) \
        + _batches(SharedStepBatchSampler([7, 13], [0.3, 0.7], 5, seed=3, start=5, end=12))
    assert parts == whole
    assert _batches(SharedStepBatchSampler([7, 13], [0.3, 0.7], 5, seed=4, start=0, end=12)) != whole


@pytest.mark.parametrize("weights, match", [([1, -1], "finite number >= 0"), ([float("nan"), 1], "finite number"),
                                            ([0, 0], "all zero"), ([], "all zero"), ([True, 1], "not a share"),
                                            ([float("inf"), 1], "finite")])
def test_bad_shares_are_refused(weights, match):
    with pytest.raises(ValueError, match=match):
        check_shares(weights)
    with pytest.raises(TrainError, match=match):
        TrainConfig(data_shares=weights)


def test_a_share_count_unlike_the_sources_or_a_shared_empty_source_is_refused():
    with pytest.raises(ValueError, match="one share per data source \\(3 sources\\)"):
        SharedStepBatchSampler([5, 5, 5], [1, 1], 4, 0, 0, 1)
    with pytest.raises(ValueError, match="sources \\[1\\] have a share but no frames"):
        SharedStepBatchSampler([5, 0], [1, 1], 4, 0, 0, 1)


def test_training_with_shares_resumes_exactly_and_needs_the_sources(tmp_path, synthetic):
    from vla.config import get_config
    from vla.checkpoint import load_model

    cfg = get_config("forceu-vla-tiny")
    settings = dict(batch_size=4, warmup_steps=2, save_every=100, device="cpu", data_shares=(0.5, 0.5))
    sizes = [24, 8]
    train(cfg, TrainConfig(steps=2, **settings), synthetic, tmp_path / "a", progress=False, source_sizes=sizes)
    resumed = train(None, TrainConfig(steps=4, **{**settings, "data_shares": None}), synthetic, tmp_path / "a",
                    resume=True, progress=False, source_sizes=sizes)  # the stored shares, not the new config's
    straight = train(cfg, TrainConfig(steps=4, **settings), synthetic, tmp_path / "b", progress=False,
                     source_sizes=sizes)
    assert resumed.losses == straight.losses[2:]
    a, b = load_model(resumed.checkpoint).state_dict(), load_model(straight.checkpoint).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    uniform = train(cfg, TrainConfig(steps=4, **{**settings, "data_shares": None}), synthetic, tmp_path / "c",
                    progress=False)
    assert uniform.losses != straight.losses  # the shares changed the batches
    with pytest.raises(TrainError, match="need the frames of each of their 2 data sources"):
        train(cfg, TrainConfig(steps=1, **settings), synthetic, tmp_path / "d", progress=False)
    with pytest.raises(TrainError, match="adding up to the dataset's 32"):
        train(cfg, TrainConfig(steps=1, **settings), synthetic, tmp_path / "e", progress=False, source_sizes=[24, 9])

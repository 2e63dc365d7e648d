"""Temporal ensembling of overlapping chunks (``VLAPolicy(ensemble=m)``, ACT's weighting)."""

import math

import numpy as np
import pytest
import torch

from scenarios.policies.registry import make_policy
from twin import spec
from vla.bench import _observation
from vla.config import get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy


def _model(seed: int = 0) -> VLAModel:
    torch.manual_seed(seed)
    return VLAModel(get_config("forceu-vla", size="tiny")).eval()


def test_ensembled_chunks_are_act_weighted_means_of_the_overlapping_samples():
    model = _model()
    obs = _observation(model.config, 0)
    plain, ens = VLAPolicy(model, seed=5), VLAPolicy(model, seed=5, ensemble=0.5)
    r, H = model.config.replan_steps, model.config.horizon
    raw = [plain.infer(obs)["actions"] for _ in range(3)]  # the same noise draws as the ensembled policy's
    out = [ens.infer(obs)["actions"] for _ in range(3)]
    assert np.array_equal(out[0], raw[0])  # nothing to average with yet
    w = [math.exp(-0.5 * k) for k in range(3)]  # oldest first
    # the third call starts at step 2r: every earlier chunk still covers its first H - 2r steps
    want = (w[0] * raw[0][2 * r:] + w[1] * raw[1][r:H - r] + w[2] * raw[2][:H - 2 * r]) / sum(w)
    assert np.allclose(out[2][:H - 2 * r], want, atol=1e-6)
    tail = (w[1] * raw[1][H - r:] + w[2] * raw[2][H - 2 * r:H - r]) / (w[1] + w[2])  # the oldest has ended
    assert np.allclose(out[2][H - 2 * r:H - r], tail, atol=1e-6)
    assert np.allclose(out[2][H - r:], raw[2][H - r:], atol=1e-6)  # only the newest reaches these
    assert not np.array_equal(out[2], raw[2])
    ens.reset()
    assert np.array_equal(ens.infer(obs)["actions"], raw[0])  # reset forgets the chunks and the noise


def test_no_ensembling_by_default_and_bad_weights_are_refused(tmp_path):
    model = _model()
    assert VLAPolicy(model).ensemble is None and VLAPolicy(model).metadata["ensemble"] is None
    for bad in (-1.0, float("nan"), "fast", True):
        with pytest.raises(ValueError, match="ensemble="):
            VLAPolicy(model, ensemble=bad)


def test_the_option_reaches_the_policy_through_its_name(tmp_path):
    from vla.checkpoint import save_checkpoint

    model = _model()
    save_checkpoint(tmp_path / "ck", model)
    policy = make_policy(f"vla:{tmp_path / 'ck'}?ensemble=0.01")
    assert policy.ensemble == 0.01 and policy.metadata["ensemble"] == 0.01


def test_replan_steps_can_be_overridden_and_the_runner_follows_it():
    from scenarios.runner.loop import ChunkSchedule

    model = _model()
    assert VLAPolicy(model).replan_steps == model.config.replan_steps
    policy = VLAPolicy(model, replan_steps=1)
    assert policy.replan_steps == 1 and policy.metadata["replan_steps"] == 1
    schedule = ChunkSchedule(policy.replan_steps)
    schedule.chunk, schedule.length, schedule.step = np.zeros((model.config.horizon, 6)), model.config.horizon, 1
    assert schedule.due  # one executed step, and the next chunk is asked for
    for bad in (0, model.config.horizon + 1, 1.5, True):
        with pytest.raises(ValueError, match="replan_steps="):
            VLAPolicy(model, replan_steps=bad)


def test_noise_scale_scales_the_initial_noise_and_zero_makes_the_chunk_deterministic(tmp_path):
    from vla.checkpoint import save_checkpoint

    model = _model()
    obs = _observation(model.config, 0)
    plain = VLAPolicy(model, seed=5)
    assert plain.noise_scale == 1.0 and plain.metadata["noise_scale"] == 1.0
    same = VLAPolicy(model, seed=5, noise_scale=1.0)
    assert np.array_equal(plain.infer(obs)["actions"], same.infer(obs)["actions"])  # the default, bit for bit
    # 0: the chunk no longer depends on the seed or on how many chunks came before
    a, b = VLAPolicy(model, seed=5, noise_scale=0), VLAPolicy(model, seed=6, noise_scale=0.0)
    first = a.infer(obs)["actions"]
    assert np.array_equal(first, b.infer(obs)["actions"]) and np.array_equal(first, a.infer(obs)["actions"])
    # in between: the same draws, scaled (the chunk from half the noise is neither the plain nor the zero one)
    half = VLAPolicy(model, seed=5, noise_scale=0.5)
    noise = torch.randn(1, model.config.horizon, model.config.action_dim, generator=torch.Generator().manual_seed(5))
    want = half._sample(spec.public_observation(obs), noise * 0.5)
    assert np.array_equal(half.infer(obs)["actions"], want)
    plain.reset()
    assert not np.array_equal(want, plain.infer(obs)["actions"]) and not np.array_equal(want, first)
    for bad in (-0.1, float("inf"), float("nan"), "low", True):
        with pytest.raises(ValueError, match="noise_scale="):
            VLAPolicy(model, noise_scale=bad)
    save_checkpoint(tmp_path / "ck", model)
    policy = make_policy(f"vla:{tmp_path / 'ck'}?noise_scale=0")
    assert policy.noise_scale == 0.0 and policy.metadata["noise_scale"] == 0.0

"""The traced step's kept time condition (vla.traced.TracedVelocity.time_condition, issue 33): computed once per
flow time, the same chunks bit for bit as the eager step, and computed afresh when the time layers' weights change."""

import pytest
import torch

from vla.bench import _observation
from vla.config import get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy
from vla.traced import TracedVelocity


def _model(name: str, seed: int = 0) -> VLAModel:
    torch.manual_seed(seed)
    model = VLAModel(get_config(name, size="tiny")).eval()
    with torch.no_grad():  # away from the zero-initialised adaRMS linear, so that the condition matters
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model


@pytest.mark.parametrize("name", ["forceu-vla", "pi0.5", "pi0"])
def test_the_time_condition_is_kept_per_step_and_gives_the_eager_chunks(name):
    model = _model(name)
    obs = _observation(model.config, 0)
    eager, traced = VLAPolicy(model, seed=5, trace=False), VLAPolicy(model, seed=5)
    kept = dict(traced._velocity._conditions)
    assert len(kept) == model.config.num_steps  # the warm-up's chunks: one per denoising step
    for _ in range(3):
        assert (eager.infer(obs)["actions"] == traced.infer(obs)["actions"]).all()
    conditions = traced._velocity._conditions  # the same tensors, not computed again
    assert conditions.keys() == kept.keys() and all(conditions[k] is v for k, v in kept.items())


def test_a_changed_time_layer_computes_the_condition_afresh(batch):
    model = _model("forceu-vla")
    step = TracedVelocity(model)
    with torch.inference_mode():
        cache = model.encode_prefix(batch)
        x, t = torch.randn(4, model.config.horizon, model.config.action_dim), torch.full((4,), 0.7)
        before = step(cache, x, t)
        assert torch.equal(before, model.velocity(cache, x, t))
    with torch.no_grad():
        model.adarms.linear.bias.add_(0.3)  # as an optimiser step would
        model.time_mlp_in.weight.mul_(1.1)
    with torch.inference_mode():
        after = step(cache, x, t)
        assert torch.equal(after, model.velocity(cache, x, t)) and not torch.equal(after, before)
    assert len(step._conditions) == 2


def test_the_step_with_a_given_condition_equals_the_step_from_the_time(batch):
    model = _model("pi0.5")
    with torch.inference_mode():
        cache = model.encode_prefix(batch)
        x, t = torch.randn(4, model.config.horizon, model.config.action_dim), torch.rand(4)
        cond = model.time_condition(t, x.dtype)
        assert torch.equal(model.velocity(cache, x, None, time_cond=cond), model.velocity(cache, x, t))

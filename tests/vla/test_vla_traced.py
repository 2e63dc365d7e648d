"""The traced denoising step (vla.traced) gives the eager step's result bit for bit, for every preset's layout."""

import numpy as np
import pytest
import torch

from vla.bench import _observation
from vla.config import PRESET_NAMES, get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy
from vla.traced import TracedVelocity


def _model(name: str, seed: int = 0) -> VLAModel:
    torch.manual_seed(seed)
    model = VLAModel(get_config(name, size="tiny")).eval()
    with torch.no_grad():  # away from the zero-initialised gates, so that every branch contributes
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_traced_chunks_equal_eager_ones(name):
    model = _model(name)
    obs = _observation(model.config, 0)
    eager, traced = VLAPolicy(model, seed=3, trace=False), VLAPolicy(model, seed=3)
    for _ in range(2):  # the second call runs the trace built by the first
        a, b = eager.infer(obs)["actions"], traced.infer(obs)["actions"]
        assert np.array_equal(a, b)
    assert traced._velocity.failed is None and len(traced._velocity._traces) == 1


def test_the_trace_follows_later_weight_changes_and_new_shapes(batch):
    model = _model("forceu-vla")
    step = TracedVelocity(model)
    with torch.inference_mode():
        cache = model.encode_prefix(batch)
        x, t = torch.randn(4, model.config.horizon, model.config.action_dim), torch.rand(4)
        assert torch.equal(step(cache, x, t), model.velocity(cache, x, t))
    with torch.no_grad():
        model.action_out_proj.bias.add_(1.0)  # as training would, after the trace was built
    with torch.inference_mode():
        assert torch.equal(step(cache, x, t), model.velocity(cache, x, t))
        one = type(cache)(kv=[(k[:1], v[:1]) for k, v in cache.kv], mask=cache.mask[:1], state_token=None,
                          fused=cache.fused[:1], alpha=None)
        assert torch.equal(step(one, x[:1], t[:1]), model.velocity(one, x[:1], t[:1]))
    assert len(step._traces) == 2  # a batch of one is a new layout: traced again, not run on the first trace


def test_a_failing_trace_falls_back_to_the_eager_step(batch, monkeypatch):
    model = _model("pi0.5")
    step = TracedVelocity(model)

    def broken(*args, **kwargs):
        raise RuntimeError("no tracer here")

    monkeypatch.setattr(torch.jit, "trace", broken)
    with torch.inference_mode():
        cache = model.encode_prefix(batch)
        x, t = torch.randn(4, model.config.horizon, model.config.action_dim), torch.rand(4)
        with pytest.warns(RuntimeWarning, match="could not be traced"):
            out = step(cache, x, t)
        assert torch.equal(out, model.velocity(cache, x, t))
    assert "no tracer here" in step.failed

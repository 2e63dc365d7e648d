"""The traced denoising step (vla.traced) gives the eager step's result bit for bit, for every preset's layout."""

import numpy as np
import pytest
import torch

from vla.bench import _observation
from vla.config import PRESET_NAMES, get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy
from vla.traced import TracedPrefix, TracedVelocity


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
    # built at construction (a blank observation), so that no episode's first chunk pays for them
    assert len(traced._velocity._traces) == 1 and len(traced._prefix._traces) == 1
    for _ in range(2):  # the second call runs the trace built by the first
        a, b = eager.infer(obs)["actions"], traced.infer(obs)["actions"]
        assert np.array_equal(a, b)
    assert traced._velocity.failed is None and len(traced._velocity._traces) == 1
    assert traced._prefix.failed is None and len(traced._prefix._traces) == 1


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


def _same_cache(a, b) -> bool:
    pairs = [(a.mask, b.mask)] + [(x, y) for p, q in zip(a.kv, b.kv) for x, y in zip(p, q)]
    pairs += [(x, y) for x, y in ((a.state_token, b.state_token), (a.fused, b.fused), (a.alpha, b.alpha))]
    return len(a.kv) == len(b.kv) and all(
        (x is None and y is None) or (x is not None and y is not None and torch.equal(x, y)) for x, y in pairs)


@pytest.mark.parametrize("name", ["forceu-vla", "pi0", "forcevla"])
def test_the_traced_prefix_takes_any_prompt_and_follows_weight_changes(batch, name):
    model = _model(name)
    prefix = TracedPrefix(model)
    with torch.inference_mode():
        assert _same_cache(prefix(batch), model.encode_prefix(batch))
        other = {**batch, "prompt": ["scan the left kidney in its long axis"] * 4}  # new words, same trace
        assert _same_cache(prefix(other), model.encode_prefix(other))
        assert not _same_cache(prefix(other), prefix(batch))
    with torch.no_grad():
        model.prefix_pos.add_(0.5)
    with torch.inference_mode():
        assert _same_cache(prefix(batch), model.encode_prefix(batch))
    assert prefix.failed is None and len(prefix._traces) == 1


def test_a_failing_prefix_trace_falls_back_to_the_eager_prefix(batch, monkeypatch):
    model = _model("pi0.5+us+f")
    prefix = TracedPrefix(model)
    monkeypatch.setattr(torch.jit, "trace", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("no tracer")))
    with torch.inference_mode(), pytest.warns(RuntimeWarning, match="the prefix could not be traced"):
        assert _same_cache(prefix(batch), model.encode_prefix(batch))
    assert "no tracer" in prefix.failed


def test_a_trace_that_froze_a_value_dependent_step_is_not_used(batch, monkeypatch):
    import warnings

    model = _model("forceu-vla")
    prefix = TracedPrefix(model)
    real_trace = torch.jit.trace

    def tracer_warning(*args, **kwargs):  # as a backbone with `if mask.any():` would make the tracer say
        warnings.warn("Converting a tensor to a Python boolean might cause the trace to be incorrect",
                      torch.jit.TracerWarning)
        return real_trace(*args, **kwargs)

    monkeypatch.setattr(torch.jit, "trace", tracer_warning)
    with torch.inference_mode(), pytest.warns(RuntimeWarning, match="froze a value-dependent step"):
        assert _same_cache(prefix(batch), model.encode_prefix(batch))
    assert "Python boolean" in prefix.failed and not prefix._traces

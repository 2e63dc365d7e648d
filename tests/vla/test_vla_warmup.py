"""No one-time work inside an episode's first chunk: the traces are built and optimised at construction.

The runner times every policy call against the supervisor's deadline (1 s). A trace built in the first call, or
optimised by TorchScript's profiling executor at its second run, made that call several times a later one (the
``forcevla`` preset's first chunk: docs/control.md, "The safety supervisor"), so whether the chunk met the deadline
depended on the host's speed. The checks here count that work (traces built, graphs not yet optimised), not time.
"""

import numpy as np
import pytest
import torch

from vla.bench import _observation
from vla.config import PRESET_NAMES, get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy
from vla.traced import READY_RUNS, TracedPrefix


def _model(name: str) -> VLAModel:
    torch.manual_seed(0)
    model = VLAModel(get_config(name, size="tiny")).eval()
    with torch.no_grad():  # away from the zero-initialised gates, so that every branch contributes
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model


def _optimised(trace) -> bool:
    """Whether TorchScript's executor holds an optimised plan for ``trace`` (it asserts when it has none yet)."""
    try:
        return len(trace.get_debug_state().execution_plans) > 0
    except RuntimeError:
        return False


def _traces(policy: VLAPolicy) -> dict:
    return {(part.what, key): fn for part in (policy._prefix, policy._velocity) for key, fn in part._traces.items()}


def _count_traces_built(monkeypatch) -> list:
    built, real_trace = [], torch.jit.trace

    def counting_trace(*args, **kwargs):
        built.append(args[0])
        return real_trace(*args, **kwargs)

    monkeypatch.setattr(torch.jit, "trace", counting_trace)
    return built


def test_a_trace_run_once_is_not_optimised_yet(batch):
    # the probe of the tests below can tell: one run leaves the graph to optimise at the next
    model = _model("forcevla")
    prefix = TracedPrefix(model)
    with torch.inference_mode():
        prefix(batch)
    (key, trace), = prefix._traces.items()
    assert not _optimised(trace) and prefix.cold() == [key]
    with torch.inference_mode():
        for _ in range(READY_RUNS - 1):
            prefix(batch)
    assert _optimised(trace) and prefix.cold() == []


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_the_first_chunk_builds_and_optimises_no_trace(monkeypatch, name):
    policy = VLAPolicy(_model(name), seed=3)
    before = _traces(policy)
    assert len(before) == 2 and all(_optimised(fn) for fn in before.values())
    assert policy._prefix.cold() == [] and policy._velocity.cold() == []
    built = _count_traces_built(monkeypatch)
    policy.infer(_observation(policy.config, 0))
    assert built == [] and _traces(policy) == before


def test_a_lockstep_batch_size_is_warmed_as_far(monkeypatch):
    policy = VLAPolicy(_model("forcevla"), seed=3)
    policy.warmup(batch_size=3)  # what the lockstep runner does for its N
    traces = _traces(policy)
    assert len(traces) == 4 and all(_optimised(fn) for fn in traces.values())
    built = _count_traces_built(monkeypatch)
    forks = [policy.fork() for _ in range(3)]
    policy.infer_batch(forks, [_observation(policy.config, i) for i in range(3)])
    assert built == [] and _traces(policy) == traces


def test_the_warmup_leaves_an_episode_unchanged():
    model = _model("forcevla")
    obs = [_observation(model.config, i) for i in range(3)]
    eager, fresh, rewarmed = VLAPolicy(model, seed=7, trace=False), VLAPolicy(model, seed=7), VLAPolicy(model, seed=7)
    rewarmed.warmup()  # more warm-up chunks draw no noise and change no later bit
    rewarmed.warmup(batch_size=2)
    for o in obs:
        a = eager.infer(o)["actions"]
        assert np.array_equal(a, fresh.infer(o)["actions"]) and np.array_equal(a, rewarmed.infer(o)["actions"])

"""Batched policy calls: ``VLAPolicy.fork`` and ``infer_batch`` give each episode the actions of its single calls."""

import numpy as np
import pytest
import torch

from twin import spec
from vla.bench import _observation
from vla.config import get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy

N = 4
TOLERANCE = 1e-5  # of an action [m, rad]: the batched kernels change the last bits only (about 1e-9 measured)


def _policy(**overrides) -> VLAPolicy:
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla", size="tiny", **overrides)).eval()
    return VLAPolicy(model, seed=3)


def _observations(config, n=N):
    observations = [_observation(config, seed) for seed in range(n)]
    if n > 1:  # prompts of other lengths in one batch
        observations[1] = {**observations[1], spec.PROMPT: "find the long axis of the left kidney, gently"}
    return observations


def _calls(members, observations, rounds, batched, policy):
    """``rounds`` chunks per member, asked one by one or in one batch per round."""
    out = [[] for _ in members]
    for _ in range(rounds):
        replies = policy.infer_batch(members, observations) if batched else \
            [m.infer(o) for m, o in zip(members, observations)]
        for chunks, reply in zip(out, replies):
            chunks.append(reply["actions"])
    return out


@pytest.mark.parametrize("overrides", [{}, {"us_history": True}])
def test_batched_calls_give_each_member_the_actions_of_its_single_calls(overrides):
    policy = _policy(**overrides)
    observations = _observations(policy.config)
    single = _calls([policy.fork() for _ in range(N)], observations, 3, False, policy)
    batch = _calls([policy.fork() for _ in range(N)], observations, 3, True, policy)
    for s, b in zip(single, batch):
        for cs, cb in zip(s, b):
            assert cs.shape == cb.shape == (policy.config.horizon, spec.ACTION_DIM) and cb.dtype == np.float32
            assert np.max(np.abs(cs - cb)) <= TOLERANCE
    assert not np.allclose(batch[0][0], batch[0][1])  # each round drew new noise from the member's generator
    # the same seed in every fork: the members' first chunks differ only by their observations
    assert not np.allclose(batch[0][0], batch[2][0])


def test_a_batch_of_one_is_the_single_call_bit_for_bit():
    policy = _policy()
    obs = _observations(policy.config, 1)
    single = _calls([policy.fork()], obs, 2, False, policy)
    batch = _calls([policy.fork()], obs, 2, True, policy)
    assert all(np.array_equal(a, b) for a, b in zip(single[0], batch[0]))


def test_a_row_does_not_depend_on_its_neighbours_or_its_position_in_a_batch_of_one_size():
    """What the lockstep runner's determinism rests on (scenarios.runner.lockstep): at one batch size, a row's
    actions are the same bits whatever shares the batch and wherever it sits."""
    policy = _policy()
    observations = _observations(policy.config, 2 * N)
    first = policy.infer_batch([policy.fork() for _ in range(N)], observations[:N])
    reversed_ = policy.infer_batch([policy.fork() for _ in range(N)], observations[:N][::-1])
    others = policy.infer_batch([policy.fork() for _ in range(N)], observations[N - 1:2 * N - 1])
    for i in range(N):
        assert np.array_equal(first[i]["actions"], reversed_[N - 1 - i]["actions"])
    assert np.array_equal(first[N - 1]["actions"], others[0]["actions"])


def test_bit_identity_between_batched_and_single_is_reported_not_assumed():
    """The batched forward may change the last bits (CPU kernels block by batch size): within tolerance always;
    whether bit-identical is machine-dependent, which is why lockstep is opt-in (docs/twin.md)."""
    policy = _policy()
    observations = _observations(policy.config)
    single = [policy.fork().infer(o)["actions"] for o in observations]
    batch = [r["actions"] for r in policy.infer_batch([policy.fork() for _ in observations], observations)]
    worst = max(float(np.max(np.abs(s - b))) for s, b in zip(single, batch))
    assert worst <= TOLERANCE


def test_forks_share_the_model_and_keep_their_own_episode_state():
    policy = _policy(us_history=True)
    a, b = policy.fork(), policy.fork()
    assert a.model is b.model is policy.model and a._prefix is policy._prefix
    obs = _observations(policy.config, 1)[0]
    first = a.infer(obs)["actions"]
    assert np.array_equal(b.infer(obs)["actions"], first)  # b's generator did not move with a's
    assert len(a._us_frames) == len(b._us_frames) == 1 and len(policy._us_frames) == 0
    a.reset()
    assert np.array_equal(a.infer(obs)["actions"], first)


def test_infer_batch_refuses_strangers_mismatched_counts_and_bad_observations_before_drawing():
    policy = _policy()
    other = _policy()  # the same architecture, another model object
    observations = _observations(policy.config, 2)
    members = [policy.fork(), policy.fork()]
    with pytest.raises(ValueError, match="not forks of this policy"):
        policy.infer_batch([members[0], other], observations)
    with pytest.raises(ValueError, match="2 members for 1 observations"):
        policy.infer_batch(members, observations[:1])
    bad = {**observations[1], spec.STATE: np.zeros(3, np.float32)}
    with pytest.raises(spec.SpecError):
        policy.infer_batch(members, [observations[0], bad])
    fresh = policy.fork()  # the refused call left members[0]'s generator where it was
    assert np.array_equal(policy.infer_batch(members, observations)[0]["actions"],
                          policy.infer_batch([fresh, policy.fork()], observations)[0]["actions"])


def test_the_vla_policy_declares_batch_support():
    policy = _policy()
    assert spec.supports_batch(policy) and not spec.supports_batch(object())

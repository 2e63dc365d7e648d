"""Episodes in lockstep (scenarios.runner.lockstep): N episodes, one policy call per round, each episode as alone."""

import numpy as np
import pytest

from scenarios.policies.examples import PressAlongProbeZ, PressAlongProbeZBatch
from scenarios.policies.registry import make_policy
from scenarios.runner.episode import EpisodeSpec, run_episode
from scenarios.runner.lockstep import LockstepError, check_lockstep, iter_lockstep, run_lockstep
from twin import spec

# three episodes of different lengths and conditions, so slots end at different rounds and are refilled
EPISODES = [EpisodeSpec(task=1, subject=0, seed=0, max_duration_s=1.2),
            EpisodeSpec(task=2, subject=1, seed=4, max_duration_s=0.8, start_direction=3),
            EpisodeSpec(task=1, subject=2, seed=9, max_duration_s=1.6, breathing="deep")]


def _same(result):
    """An episode's metrics less the wall-clock ones (policy latency, wall time: they differ run to run)."""
    return {k: v for k, v in result.metrics.items() if "latency" not in k and "wall" not in k}


class CountingBatch(PressAlongProbeZBatch):
    """Counts the batched calls and their sizes (one class-wide list: the forks share it)."""

    batches: list = []

    def infer_batch(self, members, observations):
        CountingBatch.batches.append(len(members))
        return super().infer_batch(members, observations)


def test_lockstep_episodes_equal_separate_runs_bit_for_bit():
    separate = [run_episode(PressAlongProbeZ(step_m=0.003), e, controller="hybrid") for e in EPISODES]
    CountingBatch.batches = []
    together = run_lockstep(CountingBatch(step_m=0.003), EPISODES, controller="hybrid", lockstep=2)
    for alone, batched in zip(separate, together):
        assert batched.spec == alone.spec
        assert _same(batched) == _same(alone)
        for key in ("normal_force", "t", "plane_ok"):
            assert np.array_equal(batched.series[key], alone.series[key])
    assert set(CountingBatch.batches) == {2}  # every round two rows, the idle slot padded at the tail
    calls = sum(r.metrics["policy_calls"] for r in together)
    assert len(CountingBatch.batches) < calls  # fewer calls than the episodes' chunks: they were shared


def test_the_latency_of_a_batched_call_is_the_call_not_its_neighbours_simulation():
    together = run_lockstep(PressAlongProbeZBatch(step_m=0.003), EPISODES, controller="hybrid", lockstep=3)
    for r in together:  # a three-row numpy call takes well under a millisecond; a neighbour's 2 steps ~10 ms+
        assert r.metrics["policy_latency_ms"]["max"] < 5.0


def test_a_policy_without_batch_support_runs_its_episodes_one_by_one():
    policy = PressAlongProbeZ(step_m=0.003)
    assert not spec.supports_batch(policy)
    together = run_lockstep(policy, EPISODES[:2], controller="hybrid", lockstep=4)
    separate = [run_episode(PressAlongProbeZ(step_m=0.003), e, controller="hybrid") for e in EPISODES[:2]]
    assert [_same(r) for r in together] == [_same(r) for r in separate]


def test_a_plugin_with_batch_support_keeps_it_through_the_registry_and_is_spec_checked():
    policy = make_policy("scenarios.policies.examples:PressAlongProbeZBatch?step_m=0.003")
    plain = make_policy("scenarios.policies.examples:PressAlongProbeZ?step_m=0.003")
    assert spec.supports_batch(policy) and not spec.supports_batch(plain)
    fork = policy.fork()
    assert type(fork) is type(policy) and fork.inner is not policy.inner and not fork.privileged
    together = run_lockstep(policy, EPISODES[:2], controller="hybrid", lockstep=2)
    separate = [run_episode(plain, e, controller="hybrid") for e in EPISODES[:2]]
    assert [_same(r) for r in together] == [_same(r) for r in separate]


def test_an_episode_that_fails_is_reported_with_its_index_and_the_others_run():
    unreachable = EpisodeSpec(task=1, subject=0, lying_position="sideways", max_duration_s=0.5)
    outcomes = dict(iter_lockstep(PressAlongProbeZBatch(), [EPISODES[1], unreachable, EPISODES[0]],
                                  controller="hybrid", lockstep=2))
    assert sorted(outcomes) == [0, 1, 2]
    assert isinstance(outcomes[1], Exception) and "sideways" in str(outcomes[1])
    assert outcomes[0].spec == EPISODES[1] and outcomes[2].spec == EPISODES[0]
    with pytest.raises(Exception, match="sideways"):
        run_lockstep(PressAlongProbeZBatch(), [EPISODES[1], unreachable], controller="hybrid", lockstep=2)


@pytest.mark.parametrize("bad", [0, -1, 2.5, "2.5", "two", True, None, 65, ""])
def test_bad_lockstep_sizes_are_refused_naming_the_valid_range(bad):
    with pytest.raises(LockstepError, match=r"1\.\.64"):
        check_lockstep(bad)


def test_good_lockstep_sizes_are_whole_numbers():
    assert check_lockstep(1) == 1 and check_lockstep("8") == 8 and check_lockstep(" 3 ") == 3
    with pytest.raises(LockstepError):
        run_lockstep(PressAlongProbeZBatch(), EPISODES[:1], lockstep=0)

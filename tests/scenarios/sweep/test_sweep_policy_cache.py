"""A sweep worker keeps its vla: checkpoints: the same records as a policy built per episode, and a re-written
checkpoint is built again."""

import os

import pytest

torch = pytest.importorskip("torch")

from scenarios.policies.registry import resolve  # noqa: E402
from scenarios.protocol import get_scenario  # noqa: E402
from scenarios.sweep import policy_cache  # noqa: E402
from scenarios.sweep.engine import Arm, EpisodeJob, execute  # noqa: E402
from scenarios.sweep.lockstep import execute_unit  # noqa: E402

TIMES = ("wall_s", "policy_latency_ms")


def _jobs(tiny_checkpoint):
    scenario = get_scenario("quick", tasks=[2, 4], subjects={"slim": [101], "obese": [103]},
                            trials_per_body_type=1, max_duration_s=1.0)
    arm = Arm(f"vla:{tiny_checkpoint}", "position")
    return [EpisodeJob(arm, plan) for plan in scenario.expand()]


def _physics(record):
    assert "error" not in record, record.get("traceback")
    return {**{k: v for k, v in record.items() if k not in TIMES},
            "metrics": {k: v for k, v in record["metrics"].items() if k not in TIMES}}


def test_kept_policy_gives_the_records_of_a_fresh_one(tiny_checkpoint):
    jobs = _jobs(tiny_checkpoint)
    fresh = []
    for job in jobs:  # a policy built for every episode: what a worker did before the cache
        policy_cache.forget()
        fresh.append(_physics(execute(job, "scenarios.sweep:run_twin_episode")))
    policy_cache.forget()
    kept = [_physics(execute(job, "scenarios.sweep:run_twin_episode")) for job in jobs[::-1]][::-1]
    assert len(policy_cache._KEPT) == 1 and kept == fresh
    # in lockstep the unit's policy is the kept one too; a unit of the same episodes gives the same bits again
    first = [_physics(r) for r in sorted(execute_unit(jobs, "scenarios.sweep:run_twin_episode", 2),
                                         key=lambda r: r["key"])]
    again = [_physics(r) for r in sorted(execute_unit(jobs, "scenarios.sweep:run_twin_episode", 2),
                                         key=lambda r: r["key"])]
    assert len(policy_cache._KEPT) == 1 and first == again and all(r["lockstep"] == 2 for r in first)
    policy_cache.forget()


def test_a_rewritten_checkpoint_or_other_arguments_build_again(tiny_checkpoint):
    policy_cache.forget()
    name = resolve(f"vla:{tiny_checkpoint}")
    a, kept = policy_cache.episode_policy(name, {})
    assert kept and policy_cache.episode_policy(name, {})[0] is a
    assert policy_cache.episode_policy(resolve(f"vla:{tiny_checkpoint}?noise_scale=0.5"), {})[0] is not a
    weights = tiny_checkpoint / "model.safetensors"
    st = weights.stat()
    os.utime(weights, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # re-written in place
    assert policy_cache.episode_policy(name, {})[0] is not a
    # a wrapper with an episode's own state is built for every episode, and never kept
    retry = resolve(f"vla:{tiny_checkpoint}?retry=3")
    one, kept = policy_cache.episode_policy(retry, {})
    assert not kept and policy_cache.episode_policy(retry, {})[0] is not one
    policy_cache.forget()


def test_at_most_max_policies_are_kept(tiny_checkpoint, monkeypatch):
    policy_cache.forget()
    monkeypatch.setattr(policy_cache, "MAX_POLICIES", 2)
    for scale in (0.1, 0.2, 0.3):
        policy_cache.episode_policy(resolve(f"vla:{tiny_checkpoint}?noise_scale={scale}"), {})
    assert len(policy_cache._KEPT) == 2
    policy_cache.forget()

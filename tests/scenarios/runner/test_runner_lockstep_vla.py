"""A VLA checkpoint in lockstep: episodes as alone to float tolerance, and bit for bit whatever runs beside them."""

import pytest

torch = pytest.importorskip("torch")

from scenarios.policies.registry import make_policy  # noqa: E402
from scenarios.runner import lockstep_bench  # noqa: E402
from scenarios.runner.episode import EpisodeSpec, run_episode  # noqa: E402
from scenarios.runner.lockstep import run_lockstep  # noqa: E402

EPISODES = [EpisodeSpec(task=2, subject=101, seed=1, max_duration_s=0.8),
            EpisodeSpec(task=2, subject=102, seed=2, max_duration_s=1.2, start_direction=5),
            EpisodeSpec(task=4, subject=103, seed=3, max_duration_s=0.6)]


def _same(result):
    return {k: v for k, v in result.metrics.items() if "latency" not in k and "wall" not in k}


def test_vla_lockstep_episodes_match_separate_runs_and_do_not_depend_on_their_neighbours(tiny_checkpoint):
    policy = make_policy(f"vla:{tiny_checkpoint}")
    separate = [run_episode(policy, e) for e in EPISODES]
    together = run_lockstep(policy, EPISODES, lockstep=3)
    for alone, batched in zip(separate, together):
        assert batched.spec == alone.spec and batched.success == alone.success
        assert batched.metrics["timesteps_run"] == alone.metrics["timesteps_run"]
        assert batched.metrics["policy_calls"] == alone.metrics["policy_calls"]
        for key in ("force_mean_n", "force_max_n"):  # the batched forward's last bits only
            a, b = alone.metrics.get(key), batched.metrics.get(key)
            assert (a is None and b is None) or abs(a - b) <= 1e-3
    # the first episode again, beside another and in another slot: the same bits (every batch has 3 rows)
    again = run_lockstep(policy, [EPISODES[2], EPISODES[0]], lockstep=3)
    assert _same(again[1]) == _same(together[0]) and _same(again[0]) == _same(together[2])
    # lockstep 1 is the single run
    assert [_same(r) for r in run_lockstep(policy, EPISODES[:2], lockstep=1)] == [_same(r) for r in separate[:2]]


def test_the_bench_section_runs_both_ways_and_reports_the_gain(tiny_checkpoint, monkeypatch):
    monkeypatch.setattr(lockstep_bench, "EPISODE", dict(task=2, seed=7, max_duration_s=0.5))
    out = lockstep_bench.bench_lockstep(vla=str(tiny_checkpoint), sizes=(2,), rounds=2)
    detail = out["n2_detail"]
    assert detail["episodes"] == 2 and detail["same_success"] and detail["sim_s_single"] > 0
    assert detail["batched_calls"] < detail["policy_calls_single"]
    assert out["n2_speedup"] == detail["lockstep_speedup"] > 0
    assert detail["policy_cpu_s_lockstep"] > 0 and detail["rest_cpu_s_single"] > 0

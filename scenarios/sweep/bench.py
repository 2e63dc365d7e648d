"""``forceu bench --only sweep``: a sweep worker's VLA episodes with its kept checkpoint
(``scenarios.sweep.policy_cache``) beside the same episodes with a policy built for each, side by side in one
process.

Both ways run :data:`EPISODES` of the quick protocol through ``scenarios.sweep.engine.execute`` (what a pool worker
runs: the globals seeded, the policy, the episode on the worker's world, the record), in ``ROUNDS`` rounds whose order
alternates; "built" empties the cache before every episode, as a worker did before it. Reported: thread CPU time
each way, their ratio, the records' equality but for their times (the cache must not change an episode), and the CPU
of one build and of one kept fetch with its reset.
"""

from __future__ import annotations

import time
from typing import Any

VLA_CHECKPOINT = "checkpoints/forceu-vla+pool-dagger"
EPISODES = ("t2-slim-000", "t3-normal-000", "t1-obese-001", "t4-slim-001")  # quick-protocol ids; ~4-8 s each
ROUNDS = 2
TIMES = ("wall_s", "policy_latency_ms")


def _physics(record: dict[str, Any]) -> dict[str, Any]:
    """A record without its wall-clock figures (what must be equal both ways)."""
    return {**{k: v for k, v in record.items() if k not in TIMES},
            "metrics": {k: v for k, v in (record.get("metrics") or {}).items() if k not in TIMES}}


def _run(jobs: list, kept: bool) -> tuple[list[dict], float]:
    """(records without their times, thread CPU s) of ``jobs``, the policy kept or built per episode."""
    from scenarios.sweep.engine import DEFAULT_EPISODE_FN, execute
    from scenarios.sweep.policy_cache import forget

    cpu0, records = time.thread_time(), []
    for job in jobs:
        if not kept:
            forget()
        records.append(_physics(execute(job, DEFAULT_EPISODE_FN)))
    return records, time.thread_time() - cpu0


def _one_off_ms(policy: str) -> tuple[float, float]:
    """(CPU ms of building the policy, of fetching the kept one and resetting it)."""
    from scenarios.policies.registry import resolve
    from scenarios.sweep.policy_cache import episode_policy, forget

    name = resolve(policy)
    forget()
    cpu0 = time.thread_time()
    episode_policy(name, {})
    build = time.thread_time() - cpu0
    cpu0 = time.thread_time()
    for _ in range(10):
        episode_policy(name, {})[0].reset()
    return 1e3 * build, 1e3 * (time.thread_time() - cpu0) / 10


def bench_sweep(vla: str = VLA_CHECKPOINT, episodes: tuple[str, ...] = EPISODES, rounds: int = ROUNDS
                ) -> dict[str, Any]:
    """The ``sweep`` section (see the module docstring)."""
    import importlib.util
    from pathlib import Path

    if not importlib.util.find_spec("torch") or not Path(vla).is_dir():
        return {"skipped": f"needs torch and the checkpoint {vla}"}
    from scenarios.protocol import get_scenario
    from scenarios.sweep.engine import Arm, EpisodeJob, natural_controller

    plans = {p.episode_id: p for p in get_scenario("quick").expand()}
    policy = f"vla:{vla}"
    arm = Arm(policy, natural_controller(policy))
    jobs = [EpisodeJob(arm, plans[i]) for i in episodes]
    _run(jobs[:1], kept=True)  # imports, kernels and the first build out of the figures
    build_ms, kept_ms = _one_off_ms(policy)
    cpu = {True: 0.0, False: 0.0}
    records: dict[bool, list] = {}
    for round_ in range(rounds):  # the order alternates, so both see the machine's load alike
        for kept in ((False, True) if round_ % 2 == 0 else (True, False)):
            records[kept], spent = _run(jobs, kept)
            cpu[kept] += spent
    sim_s = rounds * sum(r["metrics"]["duration_s"] for r in records[True])
    return {"checkpoint": vla, "episodes": len(jobs), "rounds": rounds, "sim_s": round(sim_s, 2),
            "cpu_s_built": round(cpu[False], 2), "cpu_s_kept": round(cpu[True], 2),
            "kept_speedup": round(cpu[False] / max(cpu[True], 1e-9), 3),
            "real_time_factor_built": round(sim_s / cpu[False], 2),
            "real_time_factor_kept": round(sim_s / cpu[True], 2),
            "records_equal": records[True] == records[False],
            "policy_build_cpu_ms": round(build_ms, 1), "policy_kept_cpu_ms": round(kept_ms, 3)}

"""``forceu bench --only lockstep``: N VLA episodes one at a time and N in lockstep (one forward for all N), side by
side in one process, for N in ``SIZES``.

Both ways play the same N held-out episodes (task 2, subjects 101-103 in turn, set-up included) with one policy
built once, on worlds reused as a pool worker reuses its own (``scenarios.runner.lockstep.slot_worlds``), in
``ROUNDS`` rounds whose order alternates (single first, then lockstep first). Reported per N, summed over rounds:
CPU time of this thread each way, their ratio (the gain), the real-time factors, the CPU time inside the policy
(``infer`` calls against ``infer_batch`` calls) and the rest (physics, control, rendering: the same work both ways),
whether the two ways' episodes agree (success, timesteps; the batched forward differs in the last bits, so mean
forces agree to a tolerance, reported), and the one-off costs lockstep adds per worker: building the N - 1 extra
worlds and the batch-size traces (``VLAPolicy.warmup``), with the memory the worlds take. Besides: the CPU time of
building the policy (load, traces), which a sweep worker pays once per checkpoint (``scenarios.sweep.policy_cache``;
before it, once per episode; ``forceu bench --only sweep`` times a sweep's episodes both ways).
"""

from __future__ import annotations

import resource
import time
from typing import Any

SIZES = (4, 8)
ROUNDS = 2
VLA_CHECKPOINT = "checkpoints/forceu-vla+pool-dagger"
EPISODE = dict(task=2, seed=7, max_duration_s=8.0)
SUBJECTS = (101, 102, 103)


def _episodes(n: int) -> list:
    from scenarios.runner.episode import EpisodeSpec

    return [EpisodeSpec(subject=SUBJECTS[i % len(SUBJECTS)], start_direction=i % 8, **EPISODE) for i in range(n)]


class _Timed:
    """Adds up the thread CPU time spent inside one callable."""

    def __init__(self, fn):
        self.fn, self.cpu_s, self.calls = fn, 0.0, 0

    def __call__(self, *args, **kwargs):
        t = time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.cpu_s += time.thread_time() - t
            self.calls += 1


def _single(policy, episodes, controller, world) -> tuple[list, float, float]:
    """(results, CPU s, policy CPU s) of the episodes one after another."""
    from scenarios.runner.bench import timed_episode

    infer = policy.infer
    timed = _Timed(infer)
    policy.infer = timed
    try:
        cpu0 = time.thread_time()
        results = [timed_episode(policy, e, controller, world)[0] for e in episodes]
        return results, time.thread_time() - cpu0, timed.cpu_s
    finally:
        del policy.infer  # back to the class's method


def _lockstep(policy, episodes, controller, worlds) -> tuple[list, float, float, int]:
    """(results, CPU s, policy CPU s, batched calls) of the episodes in lockstep."""
    from scenarios.runner.lockstep import run_lockstep

    timed = _Timed(policy.infer_batch)
    policy.infer_batch = timed  # the runner calls the instance's attribute; supports_batch asks the class
    try:
        cpu0 = time.thread_time()
        results = run_lockstep(policy, episodes, controller, len(episodes), worlds=worlds)
        return results, time.thread_time() - cpu0, timed.cpu_s, timed.calls
    finally:
        del policy.infer_batch


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _size(policy, controller: str, n: int, rounds: int) -> dict[str, Any]:
    from scenarios.runner.lockstep import slot_worlds

    rss0, cpu0 = _rss_mb(), time.thread_time()
    worlds = slot_worlds(n)
    worlds_ms, rss_per_world = 1e3 * (time.thread_time() - cpu0), (_rss_mb() - rss0) / max(n - 1, 1)
    cpu0 = time.thread_time()
    policy.warmup(batch_size=n)
    warmup_ms = 1e3 * (time.thread_time() - cpu0)
    episodes = _episodes(n)
    single_cpu = single_policy = lock_cpu = lock_policy = 0.0
    for round_ in range(rounds):  # the order alternates, so both see the machine's load alike
        for mode in (("single", "lockstep") if round_ % 2 == 0 else ("lockstep", "single")):
            if mode == "single":
                single, cpu, policy_s = _single(policy, episodes, controller, worlds[0])
                single_cpu, single_policy = single_cpu + cpu, single_policy + policy_s
            else:
                batched, cpu, policy_s, batches = _lockstep(policy, episodes, controller, worlds)
                lock_cpu, lock_policy = lock_cpu + cpu, lock_policy + policy_s
    sim_s, sim_lock = (rounds * sum(r.metrics["duration_s"] for r in rs) for rs in (single, batched))
    forces = [abs((a.metrics.get("force_mean_n") or 0.0) - (b.metrics.get("force_mean_n") or 0.0))
              for a, b in zip(single, batched)]
    return {"episodes": n, "rounds": rounds, "sim_s_single": round(sim_s, 2), "sim_s_lockstep": round(sim_lock, 2),
            "cpu_s_single": round(single_cpu, 2), "cpu_s_lockstep": round(lock_cpu, 2),
            "lockstep_speedup": round(single_cpu / max(lock_cpu, 1e-9), 2),
            "real_time_factor_single": round(sim_s / single_cpu, 2),
            "real_time_factor_lockstep": round(sim_lock / lock_cpu, 2),
            "policy_cpu_s_single": round(single_policy, 2), "policy_cpu_s_lockstep": round(lock_policy, 2),
            "policy_speedup": round(single_policy / max(lock_policy, 1e-9), 2),
            "rest_cpu_s_single": round(single_cpu - single_policy, 2),
            "rest_cpu_s_lockstep": round(lock_cpu - lock_policy, 2),
            "policy_calls_single": sum(r.metrics["policy_calls"] for r in single), "batched_calls": batches,
            "same_success": [a.success for a in single] == [b.success for b in batched],
            "same_timesteps": [a.metrics.get("timesteps") for a in single] ==
                              [b.metrics.get("timesteps") for b in batched],
            "max_force_mean_diff_n": float(f"{max(forces):.3g}"),
            "extra_worlds_cpu_ms": round(worlds_ms, 1), "rss_mb_per_extra_world": round(rss_per_world, 1),
            "batch_warmup_cpu_ms": round(warmup_ms, 1)}


def bench_lockstep(vla: str = VLA_CHECKPOINT, sizes: tuple[int, ...] = SIZES, rounds: int = ROUNDS) -> dict[str, Any]:
    """The ``lockstep`` section: per N in ``sizes``, N episodes of a VLA checkpoint single and in lockstep, in
    ``rounds`` rounds of alternating order (CPU times summed over the rounds)."""
    import importlib.util
    from pathlib import Path

    if not importlib.util.find_spec("torch") or not Path(vla).is_dir():
        return {"skipped": f"needs torch and the checkpoint {vla}"}
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode
    from twin.world import process_world

    make_policy(f"vla:{vla}")  # the first build imports torch and the model code: once per worker
    cpu0 = time.thread_time()
    policy = make_policy(f"vla:{vla}")  # what a one-at-a-time sweep pays per episode, a lockstep unit once
    build_ms = 1e3 * (time.thread_time() - cpu0)
    controller = default_controller(policy)
    run_episode(policy, EpisodeSpec(task=2, subject=101, max_duration_s=0.2), controller=controller,
                world=process_world())  # first-call costs out of the figures
    out: dict[str, Any] = {"checkpoint": vla, "controller": controller, "policy_build_cpu_ms": round(build_ms, 1)}
    for n in sizes:
        r = _size(policy, controller, n, rounds)
        out[f"n{n}_speedup"] = r["lockstep_speedup"]
        out[f"n{n}_policy_speedup"] = r["policy_speedup"]
        out[f"n{n}_detail"] = r
    return out

"""The first chunk of a freshly built VLA policy against its later chunks, in CPU time of the calling thread.

A sweep builds a fresh policy for every episode (``scenarios.sweep.engine``), and the runner times each policy call
against the supervisor's 1 s deadline (docs/control.md, "The safety supervisor"): work done once per policy inside
its first call (a trace built, a graph optimised) makes that call's time depend on the host. This prints, for each
checkpoint, the construction time and the calls of two policies built one after the other in one process (the
first pays the process's own first-time costs too), as thread CPU milliseconds (torch on one thread: the call's
own compute, whatever the machine's load) and wall-clock milliseconds.

    .venv/bin/python scripts/vla_first_chunk.py checkpoints/presets/forcevla checkpoints/presets/pi0 --calls 6

With ``--episode-s S`` it runs instead, per checkpoint, two episodes of at most S seconds (task 1 subject 102 and
task 5 subject 103, a fresh policy each, as a sweep builds them) and prints each one's policy calls as the runner
times them (``CallTimer``: wall time less the run-queue wait) and the full (generation 2) garbage collections that
fell inside a call.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from twin import spec


def _observation(config, seed: int) -> dict:
    """A spec observation of the checkpoint's sizes (random images, state and force; a task prompt)."""
    rng = np.random.default_rng(seed)
    return {spec.WRIST_IMAGE: rng.integers(0, 256, (*config.camera_size, 3), dtype=np.uint8),
            spec.SIDE_IMAGE: rng.integers(0, 256, (*config.camera_size, 3), dtype=np.uint8),
            spec.ULTRASOUND: rng.integers(0, 256, tuple(config.us_size), dtype=np.uint8),
            spec.STATE: rng.standard_normal(spec.STATE_DIM).astype(np.float32),
            spec.FORCE: rng.standard_normal(spec.FORCE_DIM).astype(np.float32),
            spec.PROMPT: "scan the abdominal aorta in its long axis"}


def _timed(fn) -> tuple[float, float]:
    """(thread CPU ms, wall ms) of ``fn()``."""
    cpu, wall = time.thread_time(), time.perf_counter()
    fn()
    return 1e3 * (time.thread_time() - cpu), 1e3 * (time.perf_counter() - wall)


def measure(path: str, calls: int, policies: int = 2) -> list[dict]:
    """One row per policy built: construction and per-call CPU / wall milliseconds."""
    from vla.policy import VLAPolicy

    rows = []
    for i in range(policies):
        box = []
        build_cpu, build_wall = _timed(lambda: box.append(VLAPolicy.from_checkpoint(path)))
        policy = box[0]
        obs = [_observation(policy.config, k) for k in range(calls)]
        times = [_timed(lambda o=o: policy.infer(o)) for o in obs]
        cpu = [c for c, _ in times]
        later = statistics.median(cpu[1:])
        rows.append({"checkpoint": path, "policy": i, "build_cpu_ms": round(build_cpu, 1),
                     "build_wall_ms": round(build_wall, 1), "first_cpu_ms": round(cpu[0], 1),
                     "later_median_cpu_ms": round(later, 1), "first_over_later": round(cpu[0] / later, 2),
                     "calls_cpu_ms": [round(c, 1) for c in cpu], "calls_wall_ms": [round(w, 1) for _, w in times]})
    return rows


EPISODES = (dict(task=1, subject=102, seed=11000, body_type="normal", start_direction=7),
            dict(task=5, subject=103, seed=15001, body_type="obese", start_direction=2))


class _Calls:
    """Runner subscriber: each policy call's latency [ms] and the full collections during calls."""

    def __init__(self, policy):
        import gc

        self.latencies_ms: list[float] = []
        self.collections_inside = 0
        self._inside = False
        real = policy.infer

        def infer(obs):
            self._inside = True
            try:
                return real(obs)
            finally:
                self._inside = False

        policy.infer = infer
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start" and info["generation"] == 2 and self._inside:
            self.collections_inside += 1

    def on_chunk(self, latency_s: float, accepted: bool) -> None:
        self.latencies_ms.append(1e3 * latency_s)

    def close(self) -> None:
        import gc

        gc.callbacks.remove(self._on_gc)


def measure_episodes(path: str, max_duration_s: float) -> list[dict]:
    """One row per episode: the runner's policy latencies (first, median, max, where the max fell)."""
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode
    from twin.world import process_world

    rows = []
    for fields in EPISODES:
        policy = make_policy(f"vla:{path}")
        calls = _Calls(policy)
        try:
            run_episode(policy, EpisodeSpec(**fields, max_duration_s=max_duration_s),
                        controller=default_controller(policy), world=process_world(), subscribers=[calls])
        finally:
            calls.close()
        lat = calls.latencies_ms
        rows.append({"checkpoint": path, "task": fields["task"], "subject": fields["subject"], "calls": len(lat),
                     "first_ms": round(lat[0], 1), "median_ms": round(statistics.median(lat), 1),
                     "max_ms": round(max(lat), 1), "max_at_call": lat.index(max(lat)),
                     "full_collections_inside_calls": calls.collections_inside})
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", help="checkpoint folders (vla: paths without the prefix)")
    parser.add_argument("--calls", type=int, default=6, help="calls per policy (>= 2: the first and later ones)")
    parser.add_argument("--episode-s", type=float, default=None,
                        help="run two episodes of at most this many seconds per checkpoint instead (runner timing)")
    parser.add_argument("--json", action="store_true", help="one JSON object per row instead of a table")
    args = parser.parse_args(argv)
    if args.calls < 2:
        parser.error(f"--calls {args.calls}: give at least 2 (the first call and a later one to compare it with)")
    if args.episode_s is not None and not args.episode_s > 0:
        parser.error(f"--episode-s {args.episode_s}: give a positive episode limit in seconds")
    for path in args.checkpoints:
        if args.episode_s is not None:
            for row in measure_episodes(path, args.episode_s):
                print(json.dumps(row), flush=True)
            continue
        for row in measure(path, args.calls):
            if args.json:
                print(json.dumps(row), flush=True)
            else:
                print(f"{path:42s} policy {row['policy']}: build {row['build_cpu_ms']:7.1f} ms CPU, first call "
                      f"{row['first_cpu_ms']:6.1f} ms CPU, later median {row['later_median_cpu_ms']:5.1f} "
                      f"(x{row['first_over_later']:.2f}); wall {row['calls_wall_ms']}", flush=True)


if __name__ == "__main__":
    main()

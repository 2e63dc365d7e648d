"""The CPU cost of task-5 episodes, and whether the segmentation's thread count changes them.

    python scripts/task5_cost.py "hybrid?perception=learned" 60 "[[12, 3, 0, -1], [16, 5, 2, -1]]" --threads 2 1

Each spec is as in ``scripts/task5_episodes.py`` (``[subject, start direction, lying, body]``, seed ``1000 + 10 *
subject + direction``). Every episode runs once per ``--threads`` value (the segmentation's intra-op threads,
``controllers.perception.segmenter.THREADS``; ``0``: torch's default of one per core, what the scanner used before
it was pinned), and a JSON line gives its success, steps, this process's CPU seconds and a digest of the episode's
15 Hz series and 500 Hz force trace, so two settings with the same digest ran the same episode bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time

import numpy as np

from controllers.perception import segmenter
from scenarios.policies.registry import default_controller, make_policy
from scenarios.runner.episode import EpisodeSpec, run_episode
from twin.world import process_world

LYING = ("nominal", "higher", "lower")
BODIES = ("slim", "normal", "obese")


def digest(series: dict) -> str:
    """sha256 (first 12 hex digits) of an episode's series, in key order."""
    h = hashlib.sha256()
    for key in sorted(series):
        h.update(key.encode())
        h.update(np.ascontiguousarray(np.asarray(series[key], dtype=np.float64)).tobytes())
    return h.hexdigest()[:12]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("limit_s", type=float)
    parser.add_argument("specs", help="JSON list of [subject, direction, lying, body]")
    parser.add_argument("--threads", type=int, nargs="+", default=[1])
    args = parser.parse_args()
    policy = make_policy(args.policy)
    controller = default_controller(policy)
    for subject, direction, lying, body in json.loads(args.specs):
        spec = EpisodeSpec(task=5, subject=subject, seed=1000 + subject * 10 + direction, start_direction=direction,
                           lying_position=LYING[lying], max_duration_s=args.limit_s,
                           body_type=BODIES[body] if body >= 0 else None)
        for threads in args.threads:
            segmenter.THREADS = threads or os.cpu_count() or 1
            cpu, wall = time.process_time(), time.perf_counter()
            r = run_episode(policy, spec, controller=controller, world=process_world())
            print(json.dumps({"policy": args.policy, "s": subject, "d": direction, "ly": lying, "bt": body,
                              "threads": threads, "succ": bool(r.success), "steps": r.metrics.get("timesteps"),
                              "cpu_s": round(time.process_time() - cpu, 1), "wall_s": round(time.perf_counter() - wall, 1),
                              "digest": digest(r.series)}), flush=True)


if __name__ == "__main__":
    main()

"""One episode per (subject, start direction, lying position, body type) of a policy on a task: a JSON line each.

The before/after figures of the classical scanners' task-5 window survey (docs/control.md, "Scanners"):

    python scripts/task5_episodes.py hybrid 5 "$(cat docs/results/classical-task5/heldout_specs.json)" 90

Each spec is ``[subject, start direction 0-7, lying 0-2 (nominal, higher, lower), body 0-2 (slim, normal, obese)
or -1 (the subject's own)]``; the seed is ``1000 + 10 * subject + direction``. A line gives the success, the step
of success, the last frame's visible share, angle [deg] and offset [mm], the scanner's phases and, for the learned
task-5 scanner, the windows its survey swept and the hilum points its sweeps counted (``hilum_points``; null
without a hilum estimate, ``hilum=atlas``).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from scenarios.policies.registry import default_controller, make_policy
from scenarios.runner.episode import EpisodeSpec, run_episode
from twin.world import process_world

LYING = ("nominal", "higher", "lower")
BODIES = ("slim", "normal", "obese")


def main(argv: list[str]) -> None:
    name, task, specs, limit_s = argv[0], int(argv[1]), json.loads(argv[2]), float(argv[3])
    policy = make_policy(name)
    controller = default_controller(policy)
    for subject, direction, lying, body in specs:
        t0 = time.perf_counter()
        spec = EpisodeSpec(task=task, subject=subject, seed=1000 + subject * 10 + direction,
                           start_direction=direction, lying_position=LYING[lying], max_duration_s=limit_s,
                           body_type=BODIES[body] if body >= 0 else None)
        r = run_episode(policy, spec, controller=controller, world=process_world())
        series = r.series
        print(json.dumps({
            "name": name, "s": subject, "d": direction, "ly": lying, "bt": body, "succ": bool(r.success),
            "steps": r.metrics.get("timesteps"), "wall": round(time.perf_counter() - t0, 1),
            "vis_end": round(float(series["visible_frac"][-1]), 2),
            "ang_end": round(float(np.degrees(series["angle_err_rad"][-1])), 1),
            "off_end": round(float(1e3 * series["offset_err_m"][-1]), 1),
            "hist": getattr(policy, "history", None), "windows_swept": len(getattr(policy, "swept", ())),
            "hilum_points": getattr(getattr(policy, "hilum", None), "n_points", None)}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

"""Tasks 1-4 under task-5 options: the stratified validation layout's first episode of each task, per arm (JSON lines).

    PYTHONPATH=. python scripts/task5_tasks14_sanity.py "hybrid?perception=learned" \
        "hybrid?perception=learned&share=own_stop" --out tasks1-4-sanity.jsonl

A line: the arm, the task, the subject, success, the step of success, the number of steps and the sums of the
visible-share and scanner-score series (NaN-free), so two arms that run the same episode give equal lines but the arm.
Validation-pool subjects only (scenarios.dataset.validation refuses protocol subjects).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from scenarios.dataset.validation import validation_episodes
from scenarios.policies.registry import default_controller, make_policy
from scenarios.runner.episode import run_episode
from twin.world import process_world


def first_of_each_task(tasks=(1, 2, 3, 4), layout_size: int = 30) -> list:
    """The stratified layout's first episode of each of ``tasks``."""
    specs = validation_episodes(layout_size, "stratified")
    return [next(s for s in specs if s.task == t) for t in tasks]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("arms", nargs="+", help="policy names")
    ap.add_argument("--out", type=Path, required=True, help="JSON lines (overwritten)")
    args = ap.parse_args()
    with args.out.open("w") as f:
        for arm in args.arms:
            policy = make_policy(arm)
            for spec in first_of_each_task():
                result = run_episode(policy, spec, controller=default_controller(policy), world=process_world())
                series = result.series
                score = np.nan_to_num(np.asarray(series.get("scanner_score", [np.nan]), float))
                line = {"arm": arm, "task": spec.task, "subject": spec.subject, "succ": bool(result.success),
                        "steps": result.metrics.get("timesteps"), "n": len(series["visible_frac"]),
                        "vis_sum": round(float(np.sum(series["visible_frac"])), 6),
                        "score_sum": round(float(np.sum(score)), 6)}
                f.write(json.dumps(line) + "\n")
                print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()

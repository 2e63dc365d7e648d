"""Paired arms on the stratified validation layout's task-5 episodes: a JSON line per (episode, arm), resumable.

The stratified layout (scenarios.dataset.validation, validation-pool subjects only; protocol subjects are refused)
puts task 5 at episodes 0, 3, 6, 9, ...; this runs ``--episodes`` of them from the first (or after the first ``--skip``:
fresh episodes for a choice made on the earlier ones), every arm on an episode before the next episode, so a run
stopped part way is still paired. Lines already in ``--out`` are skipped.

    python scripts/task5_validation_pair.py "hybrid?perception=learned&hilum=plane" \
        "hybrid?perception=learned&hilum=atlas" \
        --episodes 16 --out docs/results/task5-learned-validation/stratified-hybrid.jsonl

A line: the arm, the layout index, the episode (subject, body, lying, start direction, seed), success, the step of
success, the failure class (scenarios.report.failures), the CPU seconds, the last frame's visible share, angle
[deg] and offset [mm], the best offset in contact [mm], and for the learned task-5 scanner the windows swept and
the hilum points.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from result_lines import ResultLines
from scenarios.dataset.validation import validation_episodes
from scenarios.policies.registry import default_controller, make_policy
from scenarios.report.failures import classify_failure, view_summary
from scenarios.runner.episode import run_episode
from scenarios.sweep.engine import BELIEF_KEYS
from twin.world import process_world


def task5_episodes(n: int, skip: int = 0) -> list[tuple[int, object]]:
    """``n`` task-5 episodes of the stratified layout after its first ``skip``, with their layout index."""
    if n < 0 or skip < 0:
        raise ValueError(f"episodes and skip must be >= 0, got {n} and {skip}")
    specs = validation_episodes(3 * (n + skip), "stratified")  # task 5 is two episodes in six, from index 0
    return [(i, s) for i, s in enumerate(specs) if s.task == 5][skip:skip + n]


def _line(arm: str, i: int, spec, policy, result, cpu_s: float) -> dict:
    series = result.series
    record = {"success": result.success, "metrics": result.metrics, "series": series, "plan": {"task": spec.task}}
    view = view_summary(series) or {}
    best = view.get("offset_err_min_m")
    return {"arm": arm, "i": i, "s": spec.subject, "body": spec.body_type, "lying": spec.lying_position,
            "d": spec.start_direction, "seed": spec.seed, "held_force": spec.held_force, "succ": bool(result.success),
            "steps": result.metrics.get("timesteps"), "failure": classify_failure(record), "cpu_s": round(cpu_s, 1),
            "vis_end": round(float(series["visible_frac"][-1]), 2),
            "ang_end_deg": round(float(np.degrees(series["angle_err_rad"][-1])), 1),
            "off_end_mm": round(float(1e3 * series["offset_err_m"][-1]), 1),
            "off_best_mm": None if best is None else round(1e3 * best, 1),
            "acceptable_steps": view.get("acceptable_steps"),
            "windows_swept": len(getattr(policy, "swept", ())),
            "hilum_points": getattr(getattr(policy, "hilum", None), "n_points", None),
            "phases": list(getattr(policy, "history", ())), **_hilum_error(policy, spec)}


def _hilum_error(policy, spec) -> dict:
    """Where the learned scanner located the hilum against the subject's own, breath-averaged (truth: a diagnosis
    only): the distance [mm] and its part along the last scored frame's plane normal (the elevation the plane term
    steers) [mm]; empty without an estimate."""
    hilum = getattr(policy, "hilum", None)
    point = hilum.point() if hilum is not None else None
    E = getattr(policy, "_registration_error", None)
    if point is None or getattr(policy, "frame", None) is None:
        return {}
    from twin.anatomy.organs import group_offsets
    from twin.anatomy.subjects import make_subject
    from twin.breathing import Breathing
    from twin.views.planes import standard_plane

    E = np.eye(4) if E is None else E
    plane = standard_plane(make_subject(spec.subject, body_type=spec.body_type), 5)
    breath = Breathing(spec.breathing)
    ts = np.linspace(0.0, 1.0 / breath.rate_hz, 64, endpoint=False)
    mean_shift = np.mean([group_offsets(breath, t)[plane.target_group] for t in ts], axis=0)
    true = plane.target_point + mean_shift
    located = E[:3, :3] @ point + E[:3, 3]
    normal = E[:3, :3] @ policy.frame[1][:3, 1]
    return {"hilum_err_mm": round(1e3 * float(np.linalg.norm(located - true)), 1),
            "hilum_err_normal_mm": round(1e3 * float(normal @ (located - true)), 1)}


def _save_series(folder: Path, arm: str, i: int, result) -> None:
    """The episode's 15 Hz view and force terms, for a failure's diagnosis (``--series``)."""
    folder.mkdir(parents=True, exist_ok=True)
    keys = ("visible_frac", "angle_err_rad", "offset_err_m", "plane_ok", "stage", "in_band") + BELIEF_KEYS
    name = "".join(c if c.isalnum() else "-" for c in arm)
    np.savez_compressed(folder / f"{i:03d}-{name}.npz",
                        **{k: np.asarray(result.series[k]) for k in keys if k in result.series})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("arms", nargs="+", help="policy names, run in turn on every episode")
    ap.add_argument("--episodes", type=int, default=16, help="task-5 episodes of the layout (from its first, or "
                    "after --skip)")
    ap.add_argument("--skip", type=int, default=0, help="leave out the layout's first SKIP task-5 episodes")
    ap.add_argument("--out", type=Path, required=True, help="JSON lines; lines already there are skipped")
    ap.add_argument("--indices", type=lambda v: {int(x) for x in v.split(",")}, default=None,
                    help="only these layout indices (comma-separated), of those --episodes and --skip pick")
    ap.add_argument("--series", type=Path, default=None, help="a folder for each episode's 15 Hz view terms "
                    "(and the learned scanner's own score of each view, scenarios.runner.belief)")
    ap.add_argument("--held-force", choices=("on", "off"), default=None,
                    help="the supervisor's held-force governor (default: the runner's)")
    args = ap.parse_args()
    held = None if args.held_force is None else args.held_force == "on"
    lines = ResultLines(args.out, key=lambda r: (r["arm"], r["i"]))
    policies = {arm: make_policy(arm) for arm in args.arms}
    for i, spec in task5_episodes(args.episodes, args.skip):
        spec = dataclasses.replace(spec, held_force=held)
        for arm, policy in policies.items():
            if (arm, i) in lines.done or (args.indices is not None and i not in args.indices):
                continue
            c0 = time.process_time()
            result = run_episode(policy, spec, controller=default_controller(policy), world=process_world())
            line = _line(arm, i, spec, policy, result, time.process_time() - c0)
            if args.series is not None:
                _save_series(args.series, arm, i, result)
            lines.append(line)
            print(json.dumps({k: line[k] for k in ("arm", "i", "s", "succ", "steps", "failure", "cpu_s")}),
                  flush=True)


if __name__ == "__main__":
    main()

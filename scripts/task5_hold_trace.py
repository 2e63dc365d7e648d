"""Diagnostic (issue 31): how the probe pose moves while a task-5 view is acceptable, per step, under each scanner arm.

Runs named arms on validation task-5 episodes (the stratified layout's, ``--stratified N``, or a protocol file's,
``--protocol FILE``; protocol subjects are refused by the layout and never named here) and writes, per (arm, episode),
a JSON line (success, step, the acceptable runs and what ended each one) and an ``.npz`` of the 15 Hz trace:

* the runner's view terms (visible share, angle [rad], plane distance [m], acceptable, force in band);
* the scanner's phase and the goal it steers to (search and dwell: ``goal_pose(base, candidate)`` in its estimated
  torso frame), a counter that steps each time the goal changes;
* the measured probe pose against that goal: rotation [deg], across-axis translation [mm];
* the goal's own angle to the standard plane [deg] (truth, for the diagnosis only), the F/T wrench.

    PYTHONPATH=.:scripts python scripts/task5_hold_trace.py "hybrid?perception=learned" \
        "admittance?perception=learned" --stratified 40 --out logs/b31/strat40
    PYTHONPATH=.:scripts python scripts/task5_hold_trace.py "admittance?perception=learned" \
        --protocol scripts/task5_failure_validation.json --out logs/b31/ft

A run's lines go to ``OUT.jsonl`` (resumable), its traces to ``OUT/``. ``summarise`` (``--summary``) tabulates the
acceptable runs shorter than the hold by what ended them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from result_lines import ResultLines

PHASES = ("approach", "contact", "settle", "sweep", "search", "dwell", "slides")
HOLD_STEPS = 15


def _rotation_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))))


class HoldTrace:
    """A runner subscriber: per 15 Hz step the view terms, the scanner's phase and goal, and the pose against it."""

    def __init__(self, policy, subject) -> None:
        self.policy, self.subject, self.rows = policy, subject, []
        self._goal_key, self.goal_count = None, 0

    def on_step(self, step) -> None:
        from controllers.scanners import keys as K
        from controllers.scanners.base import probe_pose
        from controllers.scanners.sweeps import goal_pose
        from twin.views.planes import plane_error

        p, q, obs = self.policy, step.quality, step.obs
        ev = step.evaluation
        row = [float(q["visible_frac"]), float(q["angle_err_rad"]), float(q["offset_err_m"]),
               float(bool(ev.plane_ok)) if ev is not None else math.nan,
               float(bool(ev.force_in_band and ev.contact)) if ev is not None else math.nan,
               float(PHASES.index(p.phase)), math.nan, math.nan, math.nan, math.nan,
               *np.asarray(step.state.wrench, float).tolist()]
        if p.phase in ("search", "dwell"):
            key = (id(p.base), tuple(np.round(p.candidate, 9)))
            if key != self._goal_key:
                self._goal_key, self.goal_count = key, self.goal_count + 1
            T_base_goal = p.torso_frame(obs) @ goal_pose(p.base_pose(obs), p.candidate)
            T_base_torso = np.asarray(obs[K.T_BASE_TORSO], float)
            dev = np.linalg.inv(T_base_goal) @ probe_pose(obs)
            angle_goal, _ = plane_error(self.subject, 5, np.linalg.inv(T_base_torso) @ T_base_goal)
            row[6:10] = [float(self.goal_count), _rotation_deg(dev[:3, :3]), 1e3 * float(np.hypot(*dev[:2, 3])),
                         math.degrees(angle_goal)]
        self.rows.append(row)

    def arrays(self) -> dict[str, np.ndarray]:
        a = np.asarray(self.rows, float)
        names = ("visible", "angle_rad", "offset_m", "ok", "in_band", "phase", "goal", "dev_rot_deg", "dev_lat_mm",
                 "goal_angle_deg", "fx", "fy", "fz", "tx", "ty", "tz")
        return {n: a[:, i] for i, n in enumerate(names)}


def acceptable_runs(tr: dict[str, np.ndarray]) -> list[dict]:
    """Each run of steps with the view acceptable and the force in band: its length, the phases it spans, whether
    the scanner's goal changed inside it, and at the step that ended it which view term failed and the pose then."""
    ok = (tr["ok"] > 0.5) & (tr["in_band"] > 0.5)
    out, n, a = [], ok.size, None
    for i in range(n + 1):
        if i < n and ok[i] and a is None:
            a = i
        elif (i == n or not ok[i]) and a is not None:
            b = i
            goals = tr["goal"][a:b + 1] if b < n else tr["goal"][a:b]
            goals = goals[~np.isnan(goals)]
            run = {"start": a, "steps": b - a, "held": b - a >= HOLD_STEPS, "ended": b < n,
                   "phases": sorted({PHASES[int(x)] for x in tr["phase"][a:b]}),
                   "goal_changes": int(np.count_nonzero(np.diff(goals))) if goals.size else None,
                   "angle_span_deg": round(float(np.ptp(np.degrees(tr["angle_rad"][a:b]))), 2)}
            if b < n:
                fails = [name for name, bad in (("visible", tr["visible"][b] < 0.6),
                                                ("angle", tr["angle_rad"][b] > math.radians(10.0)),
                                                ("offset", tr["offset_m"][b] > 0.008),
                                                ("force", tr["in_band"][b] < 0.5)) if bad]
                run.update({"end_phase": PHASES[int(tr["phase"][b])], "end_fails": fails,
                            "end_dev_rot_deg": _r(tr["dev_rot_deg"][b]), "end_dev_lat_mm": _r(tr["dev_lat_mm"][b]),
                            "end_goal_angle_deg": _r(tr["goal_angle_deg"][b]),
                            "end_angle_deg": round(math.degrees(tr["angle_rad"][b]), 2),
                            "end_offset_mm": round(1e3 * tr["offset_m"][b], 2),
                            "end_visible": round(float(tr["visible"][b]), 3)})
            out.append(run)
            a = None
    return out


def _r(x: float) -> float | None:
    return None if not np.isfinite(x) else round(float(x), 2)


def at_goal_steadiness(tr: dict[str, np.ndarray], min_steps: int = 8) -> dict:
    """Over the stretches where the goal is unchanged for ``min_steps`` or more (search and dwell), once the probe is
    there (rotation off the goal under 1.15° and across-axis offset under 1.5 mm, as the scanner's ``at_goal``), the spread of the measured plane angle
    [deg] and of the pose's offset from the goal: what the controller lets the pose do at a fixed command."""
    goal, rot, lat = tr["goal"], tr["dev_rot_deg"], tr["dev_lat_mm"]
    spreads, rots, lats = [], [], []
    for g in np.unique(goal[~np.isnan(goal)]):
        idx = np.flatnonzero((goal == g) & (rot < math.degrees(0.02)) & (lat < 1.5))
        if idx.size >= min_steps:
            spreads.append(float(np.ptp(np.degrees(tr["angle_rad"][idx]))))
            rots.append(float(np.max(rot[idx])))
            lats.append(float(np.max(lat[idx])))
    if not spreads:
        return {}
    return {"stretches": len(spreads), "angle_spread_deg_median": round(float(np.median(spreads)), 3),
            "angle_spread_deg_max": round(float(np.max(spreads)), 3),
            "dev_rot_deg_median": round(float(np.median(rots)), 3), "dev_lat_mm_median": round(float(np.median(lats)), 3),
            "dev_lat_mm_max": round(float(np.max(lats)), 3)}


def episodes(args) -> list[tuple[str, object]]:
    """(label, EpisodeSpec) of the stratified layout's task-5 episodes or of a protocol file."""
    if args.stratified:
        from task5_validation_pair import task5_episodes

        return [(f"strat-{i:03d}", s) for i, s in task5_episodes(args.stratified)]
    from scenarios.protocol import resolve_scenario

    plans = [p for p in resolve_scenario(args.protocol).expand() if p.task == 5]
    return [(p.episode_id, p) for p in plans]


def run_one(arm: str, label: str, item, folder: Path) -> dict:
    """One episode of ``arm`` with the trace subscriber; its JSON line (the trace saved in ``folder``)."""
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import run_episode
    from scenarios.sweep.engine import episode_setup
    from twin.anatomy.subjects import make_subject
    from twin.world import process_world

    if hasattr(item, "to_episode_spec"):  # a protocol's plan: the sweep's own setup (policy and set-point)
        policy, _, spec = episode_setup(arm, item)
    else:
        policy, spec = make_policy(arm), item
    trace = HoldTrace(policy, make_subject(spec.subject, body_type=spec.body_type))
    c0 = time.process_time()
    result = run_episode(policy, spec, controller=default_controller(policy), world=process_world(),
                         subscribers=[trace])
    cpu = time.process_time() - c0
    tr = trace.arrays()
    folder.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(folder / f"{label}-{''.join(c if c.isalnum() else '-' for c in arm)}.npz", **tr)
    return {"arm": arm, "episode": label, "subject": spec.subject, "body": spec.body_type, "lying": spec.lying_position,
            "seed": spec.seed, "success": bool(result.success), "steps": result.metrics.get("timesteps"),
            "cpu_s": round(cpu, 1), "windows_swept": len(getattr(policy, "swept", ())),
            "runs": acceptable_runs(tr), "steady": at_goal_steadiness(tr)}


def summarise(rows: list[dict]) -> str:
    """Per arm: episodes, successes, acceptable runs shorter than the hold that ended, and what ended them."""
    out = []
    for arm in sorted({r["arm"] for r in rows}):
        mine = [r for r in rows if r["arm"] == arm]
        broken = [run for r in mine for run in r["runs"] if run["ended"] and not run["held"]]
        kinds: dict[str, int] = {}
        for run in broken:
            moved = "goal moved" if run["goal_changes"] else ("goal fixed" if run["goal_changes"] == 0 else "sweep")
            key = f"{run['end_phase']}, {moved}, {'+'.join(run['end_fails'])}"
            kinds[key] = kinds.get(key, 0) + 1
        out.append(f"{arm}: {sum(r['success'] for r in mine)}/{len(mine)}; broken runs {len(broken)}")
        out += [f"    {n:4d}  {k}" for k, n in sorted(kinds.items(), key=lambda kv: -kv[1])]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("arms", nargs="*")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--stratified", type=int, default=0, help="the stratified layout's first N task-5 episodes")
    src.add_argument("--protocol", help="a protocol JSON file (its task-5 plans)")
    ap.add_argument("--only", type=lambda v: set(v.split(",")), default=None, help="episode labels to run")
    ap.add_argument("--held-force", choices=("on", "off"), default=None)
    ap.add_argument("--out", type=Path, required=True, help="OUT.jsonl lines, OUT/ traces")
    ap.add_argument("--summary", action="store_true", help="print the summary of OUT.jsonl and stop")
    args = ap.parse_args()
    lines = ResultLines(args.out.with_suffix(".jsonl"), key=lambda r: (r["arm"], r["episode"]))
    if args.summary:
        print(summarise(lines.rows))
        return
    for label, item in episodes(args):
        if args.only is not None and label not in args.only:
            continue
        if args.held_force is not None and not hasattr(item, "to_episode_spec"):
            item = dataclasses.replace(item, held_force=args.held_force == "on")
        for arm in args.arms:
            if (arm, label) in lines.done:
                continue
            line = run_one(arm, label, item, args.out)
            lines.append(line)
            print(json.dumps({k: line[k] for k in ("arm", "episode", "subject", "success", "steps", "cpu_s")}),
                  flush=True)
    print(summarise(lines.rows))


if __name__ == "__main__":
    main()

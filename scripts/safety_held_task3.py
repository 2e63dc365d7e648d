"""One scanner episode with the held-force governor on or off: the hold's probe-axis force and contact-force magnitude
(the FT 300-S's), how often the governor acted, and the 15 Hz plane/force-band pattern (docs/control.md, "The
held-force governor": why a 5 N probe-axis hold on task 3's oblique window and a 7 N cap on |F| disagree).

    python scripts/safety_held_task3.py --policy hybrid --subject 101 --seed 5 --max-duration 10 --held-force on off
    python scripts/safety_held_task3.py --policy hybrid --subject 5 --start-direction 3 --max-duration 40 --held-force on

The hold is the metrics' (from the first in-contact tick at 90 % of the set-point, ``scenarios.runner.log``).
"""

from __future__ import annotations

import argparse

import numpy as np


def episode(policy_name: str, task: int, subject: int, seed: int, direction: int, duration_s: float,
            held: bool) -> dict:
    """Run one episode; returns its figures (forces [N], the plane/in-band pattern as strings)."""
    from controllers import safety
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    ticks: list[tuple[float, float, bool]] = []
    compute = safety.SafetySupervisor.compute

    def recorded(sup, state, ref):  # the reading the supervisor acted on, and whether the governor acted
        cmd, status = compute(sup, state, ref)
        ticks.append((state.normal_force_n, float(np.linalg.norm(state.wrench[:3])), "held_force" in status.code))
        return cmd, status

    safety.SafetySupervisor.compute = recorded
    try:
        policy = make_policy(policy_name)
        r = run_episode(policy, EpisodeSpec(task=task, subject=subject, seed=seed, start_direction=direction,
                                            max_duration_s=duration_s, held_force=held), controller=policy.controller)
    finally:
        safety.SafetySupervisor.compute = compute
    m, s = r.metrics, r.series
    a = np.array(ticks, dtype=float)
    force, stage = s["tick_normal_force"], s["tick_stage"].astype(bool)
    reached = np.nonzero(stage & (force >= 0.9 * r.spec.force_setpoint_n))[0]
    hold = a[reached[0]:] if reached.size else a[:0]
    return {"success": m["success"], "timesteps": m["timesteps"], "hold_rmse_n": m["force_hold_rmse_n"],
            "axis_mean_n": float(hold[:, 0].mean()) if len(hold) else None,
            "magnitude_mean_n": float(hold[:, 1].mean()) if len(hold) else None,
            "magnitude_max_n": float(hold[:, 1].max()) if len(hold) else None,
            "governed_frac": float(hold[:, 2].mean()) if len(hold) else None,
            "plane_ok": "".join("1" if x else "." for x in s["plane_ok"]),
            "in_band": "".join("1" if x else "." for x in s["in_band"])}


def main(argv: list[str] | None = None) -> None:
    """Print one block per governor setting."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="hybrid")
    ap.add_argument("--task", type=int, default=3)
    ap.add_argument("--subject", type=int, default=101)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--start-direction", type=int, default=0)
    ap.add_argument("--max-duration", type=float, default=10.0)
    ap.add_argument("--held-force", nargs="+", choices=("on", "off"), default=["off", "on"])
    args = ap.parse_args(argv)
    for setting in args.held_force:
        out = episode(args.policy, args.task, args.subject, args.seed, args.start_direction, args.max_duration,
                      setting == "on")
        print(f"{args.policy} task {args.task} subject {args.subject} governor {setting}: success {out['success']} "
              f"at step {out['timesteps']}, hold RMSE {out['hold_rmse_n']}; over the hold probe axis "
              f"{out['axis_mean_n']} N, |F| mean {out['magnitude_mean_n']} max {out['magnitude_max_n']} N, governor "
              f"acting {out['governed_frac']}")
        print("  plane ok ", out["plane_ok"])
        print("  in band  ", out["in_band"])


if __name__ == "__main__":
    main()

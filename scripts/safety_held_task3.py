"""One scanner episode with the held-force governor on or off: the hold's probe-axis force and contact-force magnitude
(the FT 300-S's), how often the governor acted, and the 15 Hz plane/force-band pattern (docs/control.md, "The
held-force governor": why a 5 N probe-axis hold on task 3's oblique window and a 7 N cap on |F| disagree).

    python scripts/safety_held_task3.py --policy hybrid --subject 101 --seed 5 --max-duration 10 --held-force on off
    python scripts/safety_held_task3.py --policy hybrid --subject 5 --start-direction 3 --max-duration 40 \
        --held-force on
    python scripts/safety_held_task3.py --policy hybrid --subject 0 1 2 3 4 5 6 7 8 9 --held-force on

The hold is the metrics' (from the first in-contact tick at 90 % of the set-point the loop regulated,
``scenarios.runner.log``); "settled" is the hold from 1 s after its start (the contact's onset left out).
"""

from __future__ import annotations

import argparse

import numpy as np


def episode(policy_name: str, task: int, subject: int, seed: int, direction: int, duration_s: float,
            held: bool) -> dict:
    """Run one episode; returns its figures (forces [N], the plane/in-band pattern as strings). The hold starts at
    the first in-contact tick at 90 % of the set-point the loop regulated (the effective one, ``scenarios.runner.
    log``); "settled" is the hold from 1 s after its start."""
    from controllers import safety
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    ticks: list[tuple[float, float, float, bool]] = []
    compute = safety.SafetySupervisor.compute

    def recorded(sup, state, ref):  # the reading the supervisor acted on, and whether the governor acted
        cmd, status = compute(sup, state, ref)
        ticks.append((state.t_s, state.normal_force_n, float(np.linalg.norm(state.wrench[:3])),
                      "held_force" in status.code))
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
    setpoint = s["tick_force_setpoint"][:len(a)]
    setpoint = np.where(np.isnan(setpoint), r.spec.force_setpoint_n, setpoint)
    reached = np.nonzero(s["tick_stage"][:len(a)].astype(bool) & (a[:, 1] >= 0.9 * setpoint))[0]
    hold = a[reached[0]:] if reached.size else a[:0]
    settled = hold[hold[:, 0] >= hold[0, 0] + 1.0] if len(hold) else hold
    out = {"success": m["success"], "timesteps": m["timesteps"], "hold_rmse_n": m["force_hold_rmse_n"],
           "hold_rmse_effective_n": m["force_hold_rmse_effective_n"],
           "setpoint_effective_n": m["force_setpoint_effective_mean_n"],
           "plane_ok": "".join("1" if x else "." for x in s["plane_ok"]),
           "in_band": "".join("1" if x else "." for x in s["in_band"])}
    for name, part in (("hold", hold), ("settled", settled)):
        f = part[:, 2] if len(part) else None
        out[name] = None if f is None else {
            "axis_mean_n": part[:, 1].mean(), "magnitude_mean_n": f.mean(), "magnitude_p99_n": np.percentile(f, 99),
            "magnitude_max_n": f.max(), "share": float(np.mean(part[:, 1] / np.maximum(f, 1e-9))),
            "governed_frac": part[:, 3].mean(), "s": part[-1, 0] - part[0, 0]}
    return out


def _figures(d: dict | None) -> str:
    if d is None:
        return "not reached"
    return (f"probe axis {d['axis_mean_n']:.2f} N, |F| mean {d['magnitude_mean_n']:.2f} p99 {d['magnitude_p99_n']:.2f} "
            f"max {d['magnitude_max_n']:.2f} N, share {d['share']:.3f}, governor acting {d['governed_frac']:.3f} "
            f"({d['s']:.1f} s)")


def main(argv: list[str] | None = None) -> None:
    """Print one block per governor setting."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="hybrid")
    ap.add_argument("--task", type=int, default=3)
    ap.add_argument("--subject", type=int, nargs="+", default=[101])
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--start-direction", type=int, default=0)
    ap.add_argument("--max-duration", type=float, default=10.0)
    ap.add_argument("--held-force", nargs="+", choices=("on", "off"), default=["off", "on"])
    args = ap.parse_args(argv)
    for subject, setting in ((subject, setting) for subject in args.subject for setting in args.held_force):
        out = episode(args.policy, args.task, subject, args.seed, args.start_direction, args.max_duration,
                      setting == "on")
        print(f"{args.policy} task {args.task} subject {subject} governor {setting}: success {out['success']} "
              f"at step {out['timesteps']}, hold RMSE {out['hold_rmse_n']} (to the asked set-point), "
              f"{out['hold_rmse_effective_n']} to the effective one, {out['setpoint_effective_n']} N on average")
        print("  hold    ", _figures(out["hold"]))
        print("  settled ", _figures(out["settled"]))
        print("  plane ok ", out["plane_ok"])
        print("  in band  ", out["in_band"])


if __name__ == "__main__":
    main()

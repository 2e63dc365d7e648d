"""Why a force loop's hold misses its effective set-point under the held-force governor (issue 35): one scanner
episode per subject with the governor on, per 500 Hz tick the loop's target, the force ceiling and its share, the
integrator's wait after a target move, and whether the governor acted; one JSON line per episode.

    python scripts/safety_held_hold.py --policy admittance --subjects 0-9,20-60 --out logs/held-hold.jsonl
    python scripts/safety_held_hold.py --policy admittance --subjects 10-19 --out logs/held-hold-val.jsonl
    python scripts/safety_held_hold.py --subjects 0-9 --held approach_m_s_per_n=0.003   # a governor gain tried

Figures over the metrics' hold (from the first in-contact tick at 90 % of the regulated set-point, ``scenarios.
runner.log``): the effective hold RMSE and its split into the first second (the contact's onset) and the rest,
the share of hold ticks with the integrator paused (``controllers.base.ForceIntegral``: 0.3 s after any target
move over 1 mN a tick), the ceiling's downward moves and span over the hold, the time |F| spent past the
governor's ramp (6.5 N), the governor's acting share, the 50 Hz alternation of |F| (``_period2``). Python tick
only (the compiled law keeps its integrator in an array).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from scenarios.protocol.collection import parse_index_list


def episode(policy_name: str, subject: int, seed: int, duration_s: float, breathing: str,
            held: dict | None = None) -> dict:
    """One task-3 episode with the governor on (``held``: ``HeldForceLimits`` fields other than the defaults);
    returns its hold's figures (forces [N], times [s])."""
    from controllers import safety
    from controllers.held_force import HeldForceLimits
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    rows: list[tuple] = []
    compute = safety.SafetySupervisor.compute

    def recorded(sup, state, ref):  # per tick: t, F axis, |F|, target regulated, ceiling, share, wait, governed
        cmd, status = compute(sup, state, ref)
        ctrl = sup.controller
        ceil = getattr(ctrl, "force_ceiling", None)
        rows.append((state.t_s, state.normal_force_n, float(np.linalg.norm(state.wrench[:3])),
                     ctrl.force_setpoint_n, math.nan if ceil is None else ceil.ceiling_n,
                     math.nan if ceil is None else ceil.share, min(ctrl.integrator._steady_s, 9.0),
                     "held_force" in status.code))
        return cmd, status

    safety.SafetySupervisor.compute = recorded
    try:
        policy = make_policy(policy_name)
        r = run_episode(policy, EpisodeSpec(task=3, subject=subject, seed=seed, breathing=breathing,
                                            max_duration_s=duration_s, held_force=True),
                        controller=policy.controller,
                        safety=safety.SafetyLimits(held=HeldForceLimits(**(held or {}))))
    finally:
        safety.SafetySupervisor.compute = compute
    return _figures(r, np.array(rows, dtype=float), subject)


def _figures(r, a: np.ndarray, subject: int) -> dict:
    """The hold's figures from the per-tick rows ``a`` (columns as in :func:`episode`)."""
    m, s = r.metrics, r.series
    stage = s["tick_stage"][:len(a)].astype(bool)
    target = np.where(np.isnan(a[:, 3]), r.spec.force_setpoint_n, a[:, 3])
    reached = np.nonzero(stage & (a[:, 1] >= 0.9 * target))[0]
    out = {"subject": subject, "success": m["success"], "timesteps": m["timesteps"],
           "rmse_effective_n": m["force_hold_rmse_effective_n"],
           "setpoint_effective_n": m["force_setpoint_effective_mean_n"]}
    if not reached.size:
        return out
    h = a[reached[0]:]
    err = h[:, 1] - np.where(np.isnan(h[:, 3]), r.spec.force_setpoint_n, h[:, 3])
    onset = h[:, 0] < h[0, 0] + 1.0
    ceil_steps = np.diff(h[:, 4])
    out.update({
        "hold_s": float(h[-1, 0] - h[0, 0]),
        "rmse_onset_1s_n": float(np.sqrt(np.mean(err[onset] ** 2))),
        "rmse_after_1s_n": float(np.sqrt(np.mean(err[~onset] ** 2))) if (~onset).any() else None,
        "mean_error_n": float(err.mean()),
        "paused_frac": float(np.mean(h[:, 6] < 0.3)),
        "ceiling_down_moves": int(np.sum(ceil_steps < -1e-3)),
        "ceiling_span_n": float(np.nanmax(h[:, 4]) - np.nanmin(h[:, 4])),
        "capped_frac": float(np.mean(h[:, 3] < r.spec.force_setpoint_n - 1e-9)),
        "share_range": [float(np.nanmin(h[:, 5])), float(np.nanmax(h[:, 5]))],
        "over_ramp_s": float(np.sum(h[:, 2] > 6.5) * (a[1, 0] - a[0, 0])),
        "magnitude_max_n": float(h[:, 2].max()),
        "governed_frac": float(h[:, 7].mean()),
        "period2_p95_n": _period2(h[:, 2]),
        "true_peak_n": m.get("contact_force_peak_n"),
    })
    return out


def _period2(magnitude: np.ndarray) -> float:
    """The p95 of |F|'s alternation at the FT 300-S's 100 Hz (one reading per 5 ticks, held between): |F_k -
    (F_k-1 + F_k+1) / 2| [N]. A ringing of the governor's sampled loop at 50 Hz shows here (1-2 N), noise at
    0.1 N per axis does not (~0.3 N)."""
    f = magnitude[::5]
    if len(f) < 3:
        return math.nan
    return float(np.percentile(np.abs(f[1:-1] - 0.5 * (f[:-2] + f[2:])), 95))


def main(argv: list[str] | None = None) -> None:
    """One JSON line per subject, appended to ``--out`` and printed."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="admittance")
    ap.add_argument("--subjects", default="0-9")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--breathing", default="normal")
    ap.add_argument("--max-duration", type=float, default=10.0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--held", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="HeldForceLimits fields other than the defaults (numbers)")
    args = ap.parse_args(argv)
    held = {k: float(v) for k, _, v in (item.partition("=") for item in args.held)}
    sink = open(args.out, "a") if args.out else None
    for subject in parse_index_list(args.subjects, what="subject"):
        line = json.dumps({**episode(args.policy, subject, args.seed, args.max_duration, args.breathing, held),
                           "held": held})
        print(line, flush=True)
        if sink:
            sink.write(line + "\n")
            sink.flush()
    if sink:
        sink.close()
    sys.exit(0)


if __name__ == "__main__":
    main()
